//! The engine's configuration: one typed struct per component, defaults
//! from Cartographer's `trajectory_builder_2d.lua` and `pose_graph.lua`,
//! any field overridable from a TOML file.

use crate::fusion::ukf::UkfConfig;
use crate::graph::pose_graph::PoseGraphConfig;
use crate::grid::submaps::SubmapsConfig;
use crate::logs::select::SelectOptions;
use crate::matching::correlative::CorrelativeConfig;
use crate::matching::least_squares::LeastSquaresConfig;
use crate::matching::weighted_voxel::WeightedVoxelConfig;
use crate::sensor::filters::{AdaptiveVoxelConfig, RangeFilterConfig};

/// Which pipeline variant runs: a preset of the motion model and the point
/// filter, either of which the config may override (the ablations).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Cartographer 2D as published: the pose extrapolator and the adaptive
    /// voxel filter.
    #[default]
    Baseline,
    /// The paper's: the adaptive UKF and the weighted voxel filter.
    Improved,
}

impl Mode {
    /// The mode's name, as the config and the CLI spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Baseline => "baseline",
            Self::Improved => "improved",
        }
    }
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "baseline" => Ok(Self::Baseline),
            "improved" => Ok(Self::Improved),
            other => Err(format!(
                "unknown mode '{other}' (modes: baseline, improved)"
            )),
        }
    }
}

/// How a scan's points are reduced for matching.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointFilterKind {
    /// Cartographer's adaptive voxel filter (the baseline).
    AdaptiveVoxel,
    /// The weighted voxel filter (paper §III.B).
    WeightedVoxel,
}

/// The motion model that predicts each scan's pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MotionModelKind {
    /// Cartographer's pose extrapolator (the baseline).
    #[default]
    Extrapolator,
    /// The unscented Kalman filter of IMU, odometry and matched poses.
    Ukf,
    /// The adaptive UKF (paper §III.A).
    Aukf,
}

/// Cartographer's motion filter: a scan becomes a node only after the robot
/// moved or turned enough, or enough time passed.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionFilterConfig {
    /// Seconds.
    pub max_time_seconds: f64,
    /// Metres.
    pub max_distance_meters: f64,
    /// Degrees.
    pub max_angle_degrees: f64,
}

impl Default for MotionFilterConfig {
    fn default() -> Self {
        Self {
            max_time_seconds: 5.0,
            max_distance_meters: 0.2,
            max_angle_degrees: 1.0,
        }
    }
}

/// Local SLAM parameters.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LocalSlamConfig {
    /// Range limits.
    pub range_filter: RangeFilterConfig,
    /// Voxel filter edge for the inserted scan, metres.
    pub voxel_filter_size: f64,
    /// How much later than it was taken a scan is stamped, seconds: a
    /// serial laser's transfer time (a 181-beam SICK LMS at 38.4 kbaud
    /// takes about 0.1 s), when the driver stamps on arrival. The scan is
    /// matched at the odometry's pose that much earlier. 0 takes the stamps
    /// as they are. Each run estimates the lag
    /// ([`crate::slam::latency`], `scan_latency` in a run's summary); with
    /// `estimate_scan_latency` this holds only until the estimate settles.
    pub scan_latency_s: f64,
    /// Match each scan at the run's own lag estimate once it has settled
    /// ([`crate::slam::latency::ScanLatencyEstimator::settled`];
    /// `scan_latency_s` until then). The lag is
    /// the robot's, so it is measured, not configured: aces' 0.06 s and
    /// mit-csail's 0.13 s applied took their errors down (aces 0.0380 →
    /// 0.0364 m over five translation weights), intel's is 0.
    pub estimate_scan_latency: bool,
    /// De-skew scans that time their beams (ROS `time_increment`): each
    /// beam is placed where the motion model's velocity puts the robot
    /// when it was taken. CARMEN logs do not time beams.
    pub deskew: bool,
    /// Which point filter feeds the matcher; unset, the mode's.
    pub point_filter: Option<PointFilterKind>,
    /// The adaptive voxel filter for matching.
    pub adaptive_voxel_filter: AdaptiveVoxelConfig,
    /// The weighted voxel filter for matching.
    pub weighted_voxel_filter: WeightedVoxelConfig,
    /// The adaptive voxel filter for the loop-closure point cloud.
    pub loop_closure_adaptive_voxel_filter: AdaptiveVoxelConfig,
    /// The real-time correlative search.
    pub real_time_correlative: CorrelativeConfig,
    /// The least-squares matcher.
    pub least_squares: LeastSquaresConfig,
    /// The motion filter.
    pub motion_filter: MotionFilterConfig,
    /// Submaps.
    pub submaps: SubmapsConfig,
}

impl Default for LocalSlamConfig {
    fn default() -> Self {
        Self {
            range_filter: RangeFilterConfig::default(),
            voxel_filter_size: 0.025,
            scan_latency_s: 0.0,
            estimate_scan_latency: true,
            deskew: true,
            point_filter: None,
            adaptive_voxel_filter: AdaptiveVoxelConfig::default(),
            weighted_voxel_filter: WeightedVoxelConfig::default(),
            loop_closure_adaptive_voxel_filter: AdaptiveVoxelConfig::loop_closure(),
            real_time_correlative: CorrelativeConfig::default(),
            least_squares: LeastSquaresConfig::default(),
            motion_filter: MotionFilterConfig::default(),
            submaps: SubmapsConfig::default(),
        }
    }
}

/// Everything the engine is configured by.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlamConfig {
    /// The pipeline variant.
    pub mode: Mode,
    /// The motion model: `extrapolator`, `ukf` or `aukf`; unset, the mode's.
    pub motion_model: Option<MotionModelKind>,
    /// Whether the `ukf` / `aukf` motion models fuse each matched pose as a
    /// measurement (true), or run on IMU and odometry alone as a fused
    /// odometry composed onto the last matched pose (false).
    pub matched_pose_feedback: bool,
    /// Stream selection and reordering.
    pub input: SelectOptions,
    /// Local SLAM.
    pub local: LocalSlamConfig,
    /// Global SLAM.
    pub pose_graph: PoseGraphConfig,
    /// The (adaptive) UKF of IMU and wheel odometry: used by the `ukf` and
    /// `aukf` motion models, `mapwright fuse` and `mapwright simulate`.
    pub fusion: UkfConfig,
}

impl Default for SlamConfig {
    fn default() -> Self {
        Self {
            mode: Mode::default(),
            motion_model: None,
            matched_pose_feedback: true,
            input: SelectOptions::default(),
            local: LocalSlamConfig::default(),
            pose_graph: PoseGraphConfig::default(),
            fusion: UkfConfig::default(),
        }
    }
}

impl SlamConfig {
    /// The defaults of a mode.
    pub fn for_mode(mode: Mode) -> Self {
        Self {
            mode,
            ..Self::default()
        }
    }

    /// The motion model that runs: the config's, else the mode's.
    pub fn motion_model(&self) -> MotionModelKind {
        self.motion_model.unwrap_or(match self.mode {
            Mode::Baseline => MotionModelKind::Extrapolator,
            Mode::Improved => MotionModelKind::Aukf,
        })
    }

    /// The point filter that runs: the config's, else the mode's.
    pub fn point_filter(&self) -> PointFilterKind {
        self.local.point_filter.unwrap_or(match self.mode {
            Mode::Baseline => PointFilterKind::AdaptiveVoxel,
            Mode::Improved => PointFilterKind::WeightedVoxel,
        })
    }

    /// Parses a TOML override on top of the defaults.
    ///
    /// ```
    /// use mapwright_engine::slam::SlamConfig;
    /// let c = SlamConfig::from_toml("[local.submaps]\nnum_range_data = 60\n").unwrap();
    /// assert_eq!(c.local.submaps.num_range_data, 60);
    /// assert_eq!(c.local.voxel_filter_size, 0.025);
    /// assert!(SlamConfig::from_toml("[local]\nbogus = 1\n").is_err());
    /// ```
    pub fn from_toml(text: &str) -> Result<Self, String> {
        let config: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        config.validate()?;
        Ok(config)
    }

    /// This config with one key, a dotted TOML path, set to `value` (TOML:
    /// a number, a boolean or a quoted string), validated as any config
    /// is; a whole number where the key holds a float counts as one.
    ///
    /// ```
    /// use mapwright_engine::slam::SlamConfig;
    /// let c = SlamConfig::default()
    ///     .with_value("local.least_squares.translation_weight", "3")
    ///     .unwrap();
    /// assert_eq!(c.local.least_squares.translation_weight, 3.0);
    /// assert!(SlamConfig::default().with_value("local.bogus", "1").is_err());
    /// ```
    pub fn with_value(&self, key: &str, value: &str) -> Result<Self, String> {
        let parsed: toml::Table = toml::from_str(&format!("v = {value}")).map_err(|_| {
            format!("{key} = {value}: not a TOML value (a number, true / false, a \"string\")")
        })?;
        let mut new = parsed.get("v").cloned().ok_or("no value")?;
        let mut root: toml::Table = toml::from_str(&self.to_toml()).map_err(|e| e.to_string())?;
        let (path, last) = match key.rsplit_once('.') {
            Some((path, last)) => (path.split('.').collect::<Vec<_>>(), last),
            None => (Vec::new(), key),
        };
        let mut table = &mut root;
        for part in path {
            table = table
                .entry(part)
                .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                .as_table_mut()
                .ok_or_else(|| format!("{key}: {part} is not a section"))?;
        }
        if let (Some(toml::Value::Float(_)), toml::Value::Integer(i)) = (table.get(last), &new) {
            new = toml::Value::Float(*i as f64);
        }
        table.insert(last.to_string(), new);
        let text = toml::to_string(&root).map_err(|e| e.to_string())?;
        Self::from_toml(&text).map_err(|e| format!("{key} = {value}: {e}"))
    }

    /// The effective configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Rejects values that would make the pipeline misbehave.
    pub fn validate(&self) -> Result<(), String> {
        let l = &self.local;
        let positive = [
            ("local.voxel_filter_size", l.voxel_filter_size),
            ("local.submaps.resolution", l.submaps.resolution),
            ("local.range_filter.max_range", l.range_filter.max_range),
            (
                "local.adaptive_voxel_filter.max_length",
                l.adaptive_voxel_filter.max_length,
            ),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive number, is {v}"));
            }
        }
        // Search windows size the matchers' work and buffers: a window of a
        // kilometre would ask for petabytes (the correlative search sums a
        // (2w/r + 1)² table per angle).
        let fast = &self.pose_graph.constraint_builder.fast_correlative;
        let rt = &l.real_time_correlative;
        let bounded = [
            (
                "local.real_time_correlative.linear_search_window",
                rt.linear_search_window,
                10.0,
            ),
            (
                "local.real_time_correlative.angular_search_window_deg",
                rt.angular_search_window_deg,
                180.0,
            ),
            (
                "pose_graph.constraint_builder.fast_correlative.linear_search_window",
                fast.linear_search_window,
                100.0,
            ),
            (
                "pose_graph.constraint_builder.fast_correlative.angular_search_window_deg",
                fast.angular_search_window_deg,
                180.0,
            ),
        ];
        for (name, v, max) in bounded {
            if !(0.0..=max).contains(&v) {
                return Err(format!("{name} must be in [0, {max}], is {v}"));
            }
        }
        if !(0.0..=1.0).contains(&l.scan_latency_s) {
            return Err(format!(
                "local.scan_latency_s must be in [0, 1] s, is {}",
                l.scan_latency_s
            ));
        }
        if l.submaps.resolution < 0.005 {
            return Err("local.submaps.resolution below 5 mm would need absurd memory".into());
        }
        if l.submaps.num_range_data == 0 {
            return Err("local.submaps.num_range_data must be at least 1".into());
        }
        let ins = &l.submaps.inserter;
        if !(0.5..1.0).contains(&ins.hit_probability)
            || !(0.0..=0.5).contains(&ins.miss_probability)
        {
            return Err(
                "hit_probability must be in [0.5, 1) and miss_probability in (0, 0.5]".into(),
            );
        }
        let g = &self.pose_graph;
        g.validate().map_err(|e| format!("pose_graph.{e}"))?;
        if !(1..=12).contains(&fast.branch_and_bound_depth) {
            return Err(format!(
                "branch_and_bound_depth must be 1..=12, is {}",
                fast.branch_and_bound_depth
            ));
        }
        if !(1..=fast.branch_and_bound_depth).contains(&fast.level_step) {
            return Err(format!(
                "level_step must be 1..=branch_and_bound_depth, is {}",
                fast.level_step
            ));
        }
        l.weighted_voxel_filter
            .validate()
            .map_err(|e| format!("local.weighted_voxel_filter: {e}"))?;
        self.fusion.validate().map_err(|e| format!("fusion: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_value_set_leaves_the_rest_as_it_was() {
        let base = SlamConfig::for_mode(Mode::Improved);
        let c = base
            .with_value("local.weighted_voxel_filter.voxel_size", "0.125")
            .unwrap();
        assert_eq!(c.local.weighted_voxel_filter.voxel_size, 0.125);
        let mut back = c.clone();
        back.local.weighted_voxel_filter.voxel_size = base.local.weighted_voxel_filter.voxel_size;
        assert_eq!(back, base);
        // A key the defaults leave unset, an enum by its name, a top-level key.
        let c = base.with_value("motion_model", "\"ukf\"").unwrap();
        assert_eq!(c.motion_model, Some(MotionModelKind::Ukf));
        assert_eq!(
            base.with_value("mode", "\"baseline\"").unwrap().mode,
            Mode::Baseline
        );
    }

    #[test]
    fn a_bad_key_or_value_is_an_error_naming_it() {
        let base = SlamConfig::default();
        for (key, value) in [
            ("local.least_squares.bogus", "1"),
            ("local.least_squares.translation_weight", "\"heavy\""),
            ("local.least_squares.translation_weight", "1 2"),
            ("local.least_squares.translation_weight.deeper", "1"),
            ("local.weighted_voxel_filter.min_points", "100000"),
            ("local.real_time_correlative.linear_search_window", "1e6"),
            (
                "local.real_time_correlative.angular_search_window_deg",
                "1e9",
            ),
            (
                "pose_graph.constraint_builder.fast_correlative.linear_search_window",
                "nan",
            ),
        ] {
            let e = base.with_value(key, value).unwrap_err();
            assert!(
                e.contains(key.rsplit('.').next().unwrap()),
                "{key} = {value}: {e}"
            );
        }
    }
}
