//! GNSS fixes as a reference track in a local metric frame.

use super::Trajectory;
use crate::geometry::rigid;
use crate::sensor::NavSatFix;

/// WGS 84 equatorial radius, m.
const EARTH_RADIUS_M: f64 = 6_378_137.0;

/// The fixes (those with a fix) as east/north positions in metres around
/// the first one. An equirectangular projection: its error is below a
/// millimetre per kilometre of track, far below GNSS noise. Headings are 0.
///
/// ```
/// use mapwright_engine::eval::gps::local_track;
/// use mapwright_engine::sensor::NavSatFix;
/// let fix = |lat, lon| NavSatFix { latitude: lat, longitude: lon, ..Default::default() };
/// let t = local_track(&[(0, fix(45.0, 7.0)), (1, fix(45.001, 7.0))]);
/// assert!((t[1].1.translation.y - 111.3).abs() < 0.5);
/// ```
pub fn local_track(fixes: &[(i64, NavSatFix)]) -> Trajectory {
    let mut fixed = fixes.iter().filter(|(_, f)| f.has_fix());
    let Some((_, origin)) = fixed.clone().next() else {
        return Vec::new();
    };
    let (lat0, lon0) = (origin.latitude.to_radians(), origin.longitude.to_radians());
    fixed
        .by_ref()
        .map(|(t, f)| {
            let east = (f.longitude.to_radians() - lon0) * lat0.cos() * EARTH_RADIUS_M;
            let north = (f.latitude.to_radians() - lat0) * EARTH_RADIUS_M;
            (*t, rigid(east, north, 0.0))
        })
        .collect()
}
