//! Where a world-space cache of the finished submaps lies, and when it must
//! be drawn again.
//!
//! Finished submaps move only when the graph is optimised, and a finished
//! session never. Composed once into a world-aligned texture at about the
//! view's resolution, they are one quad to draw while the view pans, where
//! drawing each of them again costs a frame its overdraw (intel: 77
//! overlapping submaps, 64 ms a frame at 1280×800 on a software
//! rasteriser). The cache covers the view, clipped to the map, and is
//! drawn again when the view leaves it (then with a margin past the view,
//! as a drag goes on) or its texels are off the screen's pixels by more
//! than a quarter (then tight, as a zoom goes on).

use egui::{Pos2, Rect, Vec2};

/// World (m) to screen (points): the view's centre, scale and rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// The world point at `origin`.
    pub center: [f64; 2],
    /// Screen points per metre.
    pub scale: f64,
    /// Rad, counter-clockwise.
    pub rotation: f64,
    /// The screen point of `center`.
    pub origin: Pos2,
}

impl Camera {
    /// A world point on the screen (y up in the world, down on screen).
    pub fn to_screen(&self, p: [f64; 2]) -> Pos2 {
        let (dx, dy) = (p[0] - self.center[0], p[1] - self.center[1]);
        let (s, c) = self.rotation.sin_cos();
        let (rx, ry) = (c * dx - s * dy, s * dx + c * dy);
        Pos2::new(
            self.origin.x + (rx * self.scale) as f32,
            self.origin.y - (ry * self.scale) as f32,
        )
    }

    /// The world point under a screen point.
    pub fn to_world(&self, q: Pos2) -> [f64; 2] {
        let d = self.world_delta(q - self.origin);
        [self.center[0] + d[0], self.center[1] + d[1]]
    }

    /// A screen displacement (points) as a world displacement (m).
    pub fn world_delta(&self, d: Vec2) -> [f64; 2] {
        let (x, y) = (f64::from(d.x) / self.scale, -f64::from(d.y) / self.scale);
        let (s, c) = self.rotation.sin_cos();
        [c * x + s * y, -s * x + c * y]
    }

    /// The world box around what `rect` shows.
    pub fn world_box(&self, rect: Rect) -> WorldBox {
        let mut b = WorldBox::EMPTY;
        for q in [
            rect.left_top(),
            rect.right_top(),
            rect.left_bottom(),
            rect.right_bottom(),
        ] {
            b.grow(self.to_world(q));
        }
        b
    }
}

/// An axis-aligned box of the world, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldBox {
    /// Lower-left corner.
    pub lo: [f64; 2],
    /// Upper-right corner.
    pub hi: [f64; 2],
}

impl WorldBox {
    /// Holds nothing; grows to what it is given.
    pub const EMPTY: Self = Self {
        lo: [f64::INFINITY; 2],
        hi: [f64::NEG_INFINITY; 2],
    };

    /// Grows to hold `p`.
    pub fn grow(&mut self, p: [f64; 2]) {
        self.lo = [self.lo[0].min(p[0]), self.lo[1].min(p[1])];
        self.hi = [self.hi[0].max(p[0]), self.hi[1].max(p[1])];
    }

    /// Holds no area.
    pub fn is_empty(&self) -> bool {
        !(self.lo[0] < self.hi[0] && self.lo[1] < self.hi[1])
    }

    fn intersect(&self, o: &Self) -> Self {
        Self {
            lo: [self.lo[0].max(o.lo[0]), self.lo[1].max(o.lo[1])],
            hi: [self.hi[0].min(o.hi[0]), self.hi[1].min(o.hi[1])],
        }
    }

    fn contains(&self, o: &Self) -> bool {
        (0..2).all(|k| self.lo[k] <= o.lo[k] && o.hi[k] <= self.hi[k])
    }

    fn len(&self, k: usize) -> f64 {
        self.hi[k] - self.lo[k]
    }
}

/// A world box drawn into `size` texels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// The world it covers.
    pub world: WorldBox,
    /// Its texture's width and height.
    pub size: [u32; 2],
}

impl Window {
    /// Metres per texel (the coarser axis).
    pub fn texel(&self) -> f64 {
        (self.world.len(0) / f64::from(self.size[0]))
            .max(self.world.len(1) / f64::from(self.size[1]))
    }
}

/// The window to cache of a map in `bounds`, for a view of `view` at
/// `texel` metres per pixel: the view grown by `margin` of its size on each
/// side, clipped to the map, at the view's resolution. At most `max_side`
/// texels a side: a window that would be larger is cut around the view,
/// and a view larger than that is cached coarser. `None` if the view shows
/// none of the map.
pub fn window(
    view: WorldBox,
    bounds: WorldBox,
    texel: f64,
    margin: f64,
    max_side: u32,
) -> Option<Window> {
    let tight = view.intersect(&bounds);
    if tight.is_empty() || texel.is_nan() || texel <= 0.0 || max_side == 0 {
        return None;
    }
    let max = f64::from(max_side);
    let texel = texel.max(tight.len(0) / max).max(tight.len(1) / max);
    let grown = WorldBox {
        lo: [
            view.lo[0] - margin * view.len(0),
            view.lo[1] - margin * view.len(1),
        ],
        hi: [
            view.hi[0] + margin * view.len(0),
            view.hi[1] + margin * view.len(1),
        ],
    };
    let mut world = grown.intersect(&bounds);
    let mut size = [0; 2];
    for (k, side) in size.iter_mut().enumerate() {
        let most = max * texel;
        if world.len(k) > most {
            // Cut around the view: `most` ≥ the view's own extent here.
            let centre = 0.5 * (tight.lo[k] + tight.hi[k]);
            let lo = (centre - 0.5 * most).clamp(world.lo[k], world.hi[k] - most);
            world.lo[k] = lo.min(tight.lo[k]);
            world.hi[k] = (lo + most).max(tight.hi[k]);
        }
        // Less a hair, so that a whole number of texels is not rounded up.
        *side = ((world.len(k) / texel - 1e-9).ceil() as u32).clamp(1, max_side);
        // A whole number of texels of the view's size: a texel per pixel.
        world.hi[k] = world.lo[k] + f64::from(*side) * texel;
    }
    Some(Window { world, size })
}

/// How a cache drawn as `cached` fits a view of `view` at `texel` metres
/// per pixel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fit {
    /// It holds what the view shows of the map, at texels of the pixels'
    /// size, within the tolerance.
    Serves,
    /// The view shows more than it holds: the view is moving, so draw the
    /// next one with a margin.
    Left,
    /// Its texels are too coarse or too fine: the view is zooming, so draw
    /// the next one tight, soon to be drawn again.
    Zoomed,
}

/// Texels may be this much off the pixels' size while the view moves
/// (nearest sampling then doubles or drops a row in every few); a still
/// view is drawn at its own.
pub const MOVING: f64 = 0.25;
/// The same for a still view: none but rounding.
pub const STILL: f64 = 1e-6;

/// How `cached` fits a view of `view` at `texel`, for a map in `bounds`,
/// its texels `tolerance` (a fraction) off the pixels' size at most.
pub fn fit(
    cached: &Window,
    view: WorldBox,
    bounds: WorldBox,
    texel: f64,
    max_side: u32,
    tolerance: f64,
) -> Fit {
    let Some(needed) = window(view, bounds, texel, 0.0, max_side) else {
        return Fit::Serves;
    };
    let ratio = cached.texel() / needed.texel();
    if !(1.0 / (1.0 + tolerance)..=1.0 + tolerance).contains(&ratio) {
        Fit::Zoomed
    } else if !cached.world.contains(&needed.world) {
        Fit::Left
    } else {
        Fit::Serves
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxed(lo: [f64; 2], hi: [f64; 2]) -> WorldBox {
        WorldBox { lo, hi }
    }

    #[test]
    fn the_camera_maps_screen_to_world_and_back() {
        let camera = Camera {
            center: [3.0, -2.0],
            scale: 17.0,
            rotation: 0.7,
            origin: Pos2::new(400.0, 300.0),
        };
        for p in [[0.0, 0.0], [10.0, 5.0], [-7.5, 12.25]] {
            let back = camera.to_world(camera.to_screen(p));
            assert!(
                (back[0] - p[0]).abs() < 1e-3 && (back[1] - p[1]).abs() < 1e-3,
                "{p:?} → {back:?}"
            );
        }
        // y up in the world is up on an unrotated screen.
        let flat = Camera {
            rotation: 0.0,
            ..camera
        };
        assert!(flat.to_screen([3.0, -1.0]).y < flat.to_screen([3.0, -2.0]).y);
    }

    #[test]
    fn a_window_holds_the_view_of_the_map_and_no_more_than_asked() {
        let bounds = boxed([0.0, 0.0], [100.0, 50.0]);
        let view = boxed([40.0, 20.0], [60.0, 30.0]);
        let w = window(view, bounds, 0.05, 0.25, 4096).expect("the view shows the map");
        // Grown by a quarter of the view each side.
        assert_eq!(w.size, [600, 300]);
        assert_eq!(w.world.lo, [35.0, 17.5]);
        for k in 0..2 {
            assert!((w.world.hi[k] - [65.0, 32.5][k]).abs() < 1e-9, "{w:?}");
        }
        assert_eq!(fit(&w, view, bounds, 0.05, 4096, MOVING), Fit::Serves);
        // Clipped to the map.
        let corner = boxed([-5.0, -5.0], [5.0, 5.0]);
        let w = window(corner, bounds, 0.05, 0.25, 4096).expect("the view shows the map");
        assert_eq!(w.world.lo, [0.0, 0.0]);
        assert!((w.world.hi[0] - 7.5).abs() < 1e-9 && (w.world.hi[1] - 7.5).abs() < 1e-9);
        // Texels of the view's pixels, exactly.
        assert!((w.texel() - 0.05).abs() < 1e-12, "{w:?}");
        let odd = window(corner, bounds, 0.07, 0.25, 4096).expect("in view");
        assert!((odd.texel() - 0.07).abs() < 1e-12, "{odd:?}");
        // Nothing of the map in view.
        assert_eq!(
            window(boxed([200.0, 0.0], [210.0, 10.0]), bounds, 0.05, 0.25, 4096),
            None
        );
    }

    #[test]
    fn a_window_is_drawn_again_when_the_view_leaves_it_or_zooms() {
        let bounds = boxed([0.0, 0.0], [100.0, 100.0]);
        let view = boxed([40.0, 40.0], [60.0, 60.0]);
        let w = window(view, bounds, 0.05, 0.25, 4096).expect("in view");
        let shifted = |d: f64| boxed([40.0 + d, 40.0], [60.0 + d, 60.0]);
        assert_eq!(
            fit(&w, shifted(4.9), bounds, 0.05, 4096, MOVING),
            Fit::Serves
        );
        assert_eq!(fit(&w, shifted(5.1), bounds, 0.05, 4096, MOVING), Fit::Left);
        assert_eq!(fit(&w, view, bounds, 0.06, 4096, MOVING), Fit::Serves);
        assert_eq!(fit(&w, view, bounds, 0.07, 4096, MOVING), Fit::Zoomed);
        assert_eq!(fit(&w, view, bounds, 0.035, 4096, MOVING), Fit::Zoomed);
        // Off the map, nothing to draw: any cache serves.
        let away = boxed([300.0, 300.0], [320.0, 320.0]);
        assert_eq!(fit(&w, away, bounds, 0.5, 4096, MOVING), Fit::Serves);
        // A still view wants its own resolution.
        assert_eq!(fit(&w, view, bounds, 0.05, 4096, STILL), Fit::Serves);
        assert_eq!(fit(&w, view, bounds, 0.0501, 4096, STILL), Fit::Zoomed);
    }

    #[test]
    fn a_window_over_its_size_limit_is_cut_around_the_view_and_still_serves_it() {
        let bounds = boxed([0.0, 0.0], [1000.0, 1000.0]);
        for view in [
            boxed([100.0, 100.0], [140.0, 120.0]),
            boxed([0.0, 0.0], [40.0, 20.0]),
            boxed([960.0, 980.0], [1000.0, 1000.0]),
        ] {
            // 0.05 m a texel: the grown view would be 1200 texels wide.
            let w = window(view, bounds, 0.05, 0.25, 1000).expect("in view");
            assert!(w.size[0] <= 1000 && w.size[1] <= 1000, "{w:?}");
            assert!(w.world.contains(&view), "{w:?} misses {view:?}");
            assert!((w.texel() - 0.05).abs() < 1e-9, "{w:?}");
            assert_eq!(fit(&w, view, bounds, 0.05, 1000, MOVING), Fit::Serves);
        }
        // A view wider than the limit at its resolution: cached coarser,
        // and that serves it (no redraw every frame).
        let wide = boxed([0.0, 0.0], [100.0, 50.0]);
        let w = window(wide, bounds, 0.05, 0.25, 1000).expect("in view");
        assert_eq!(w.size[0], 1000);
        assert_eq!(fit(&w, wide, bounds, 0.05, 1000, MOVING), Fit::Serves);
    }
}
