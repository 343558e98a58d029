//! The latest state of a running session, built from engine events: submap
//! snapshots, node poses, loop closures and the last optimisation. It lets
//! the REST API serve the map and trajectory of a session that is still
//! running, and turns engine events into live-view items
//! ([`mapwright_protocol`] frames, tiles kept raw so that each viewer's
//! connection can send deltas against what it already has).

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use mapwright_engine::eval::write_tum;
use mapwright_engine::fusion::ukf::UpdateDiagnostics;
use mapwright_engine::geometry::Rigid2;
use mapwright_engine::geometry::xyt;
use mapwright_engine::grid::ProbabilityGrid;
use mapwright_engine::grid::export::{OccupancyMap, merge};
use mapwright_engine::grid::submaps::Submap;
use mapwright_engine::slam::Event;
use mapwright_engine::slam::events::ScanPoints;
use mapwright_protocol::{
    FilterRecord, Frame, HISTORY_PER_FRAME, LOOP_CLOSURES_PER_FRAME, Pose, SCAN_INTERVAL_MS,
    ScanRecord, Thinned, encode,
};

/// Insertions between submap snapshots sent by the engine.
pub const SNAPSHOT_EVERY: usize = 10;

/// What a session looks like so far.
#[derive(Debug, Default)]
pub struct LiveMap {
    /// Submaps by id: local pose, grid snapshot, scans, finished.
    submaps: BTreeMap<usize, (Rigid2, Arc<ProbabilityGrid>, usize, bool)>,
    /// Node local poses by node index, with their scan times.
    local_nodes: Vec<(i64, Rigid2)>,
    /// The last optimisation: node and submap global poses.
    optimized_nodes: Vec<(i64, Rigid2)>,
    optimized_submaps: Vec<Rigid2>,
    /// The final optimisation has been applied (the run is over).
    final_graph: bool,
    /// Loop closures: (node, submap, score).
    loop_closures: Vec<(u32, u32, f32)>,
    /// The latest scan: time, local pose, matched points (tracking frame).
    last_scan: Option<(i64, Rigid2, ScanPoints)>,
    /// When a scan last went to live viewers.
    scan_sent: Option<Instant>,
    /// Every matched scan's diagnostics (thinned), for snapshots.
    scan_history: Thinned<ScanRecord>,
    /// The latest scan's, for its live frame.
    last_record: Option<ScanRecord>,
    /// When the first scan was matched: the run's wall clock starts there.
    started: Option<Instant>,
    /// Every filter update's diagnostics (thinned), for snapshots.
    filter_history: Thinned<FilterRecord>,
    /// The updates that flagged a wheel slip, apart: thinning the filter
    /// history must not drop one.
    slip_history: Thinned<FilterRecord>,
}

/// A submap grid as one byte per cell (see the protocol's cell encoding).
#[derive(Debug)]
pub struct TileData {
    /// Submap id.
    pub id: u32,
    /// Global submap pose.
    pub pose: Pose,
    /// Local submap pose.
    pub local_pose: Pose,
    /// Cell size, m.
    pub resolution: f64,
    /// Local coordinates of cell (0, 0)'s lower-left corner.
    pub origin: (f64, f64),
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// Finished.
    pub finished: bool,
    /// The cells.
    pub cells: Arc<Vec<u8>>,
    /// Frames already encoded for viewers, by the tile they had before
    /// (`None`: whole). Viewers that saw the same tiles share one encoding,
    /// so a hundred viewers cost one deflate, not a hundred.
    encoded: std::sync::Mutex<Vec<EncodedTile>>,
}

/// A tile's frame for viewers whose previous tile was the key (`None`: whole).
type EncodedTile = (Option<std::sync::Weak<TileData>>, Arc<Vec<u8>>);

/// One thing to send to live viewers.
#[derive(Debug, Clone)]
pub enum Item {
    /// An encoded frame, the same for every viewer.
    Frame(Arc<Vec<u8>>),
    /// A submap tile, encoded per viewer (whole or as a delta).
    Tile(Arc<TileData>),
}

impl Item {
    /// An item of an encoded frame.
    pub fn frame(f: &Frame) -> Self {
        Self::Frame(Arc::new(encode(f)))
    }
}

/// The protocol's pose of a rigid transform.
pub fn pose(r: &Rigid2) -> Pose {
    let (x, y, theta) = xyt(r);
    Pose { x, y, theta }
}

/// The live frame of a filter update.
fn filter_frame(time_ns: i64, update: &UpdateDiagnostics) -> Frame {
    Frame::Filter {
        time_ns,
        sensor: update.sensor.to_string(),
        innovation: update.innovation.clone(),
        nis: update.nis,
        nis_bound: update.nis_bound,
        gated: update.gated,
        rewound: u32::try_from(update.rewound).unwrap_or(u32::MAX),
        q_diag: update.q_diag.to_vec(),
        r_diag: update.r_diag.clone(),
        p_diag: update.p_diag.to_vec(),
    }
}

/// Cells a tile's window snaps to. A tile carries only the window of its
/// grid around the known cells: an active grid grows by doubling and may
/// be mostly unknown (intel's last one: 3 200 × 3 200 cells, 160 m, for a
/// corridor), which the viewer would upload and fit its view to. Snapped,
/// the window changes only when the known cells cross a block, so the
/// tiles in between still go as deltas (which need the same geometry).
const TILE_BLOCK: i32 = 64;

/// A tile's window of `grid`: first cell and size, in cells.
fn tile_window(grid: &ProbabilityGrid) -> ((i32, i32), (i32, i32)) {
    let l = grid.limits();
    let Some((lo, hi)) = grid.known_bounds() else {
        return ((0, 0), (l.width, l.height));
    };
    // Known cells lie in the grid (indices from 0): the blocks holding
    // `lo` to `hi`, cut at the grid's edge.
    let snap = |lo: i32, hi: i32, size: i32| {
        (
            lo / TILE_BLOCK * TILE_BLOCK,
            ((hi / TILE_BLOCK + 1) * TILE_BLOCK).min(size),
        )
    };
    let (x0, x1) = snap(lo.0, hi.0, l.width);
    let (y0, y1) = snap(lo.1, hi.1, l.height);
    ((x0, y0), (x1 - x0, y1 - y0))
}

/// The cells of a window as bytes, row-major: 0 unknown, else
/// 1 + round(254 p).
fn tile_cells(grid: &ProbabilityGrid, (x0, y0): (i32, i32), (w, h): (i32, i32)) -> Vec<u8> {
    let mut out = Vec::with_capacity((w.max(0) * h.max(0)) as usize);
    for y in y0..y0 + h {
        for x in x0..x0 + w {
            out.push(
                grid.probability((x, y))
                    .map_or(0, |p| 1 + (p.clamp(0.0, 1.0) * 254.0).round() as u8),
            );
        }
    }
    out
}

impl LiveMap {
    /// Takes in one engine event.
    pub fn apply(&mut self, e: &Event) {
        match e {
            Event::SubmapUpdated {
                id,
                local_pose,
                num_range_data,
                finished,
                grid,
            } => {
                self.submaps
                    .insert(*id, (*local_pose, grid.clone(), *num_range_data, *finished));
            }
            Event::Pose {
                time_ns,
                local_pose,
                node,
                scan,
                score,
                points,
            } => {
                if *node == Some(self.local_nodes.len()) {
                    self.local_nodes.push((*time_ns, *local_pose));
                }
                self.last_scan = Some((*time_ns, *local_pose, scan.clone()));
                let record = ScanRecord {
                    time_ns: *time_ns,
                    wall_ms: self.wall_ms(),
                    score: *score as f32,
                    points: points.matched as u32,
                    points_in: points.returns as u32,
                    points_voxel: points.voxel as u32,
                };
                self.scan_history.push(record);
                self.last_record = Some(record);
            }
            Event::FilterUpdate { time_ns, update } => {
                self.record_filter(&filter_frame(*time_ns, update));
            }
            Event::GraphOptimized {
                nodes,
                submaps,
                is_final,
                ..
            } => {
                self.optimized_nodes.clone_from(nodes);
                self.optimized_submaps.clone_from(submaps);
                self.final_graph |= *is_final;
            }
            Event::LoopClosure {
                node,
                submap,
                score,
            } => self
                .loop_closures
                .push((*node as u32, *submap as u32, *score as f32)),
            _ => {}
        }
    }

    /// Wall-clock milliseconds since the run's first scan.
    fn wall_ms(&mut self) -> u32 {
        let started = *self.started.get_or_insert_with(Instant::now);
        u32::try_from(started.elapsed().as_millis()).unwrap_or(u32::MAX)
    }

    fn record_filter(&mut self, frame: &Frame) {
        if let Some(r) = FilterRecord::of(frame) {
            self.filter_history.push(r);
            if r.rewound > 0 {
                self.slip_history.push(r);
            }
        }
    }

    /// Takes in an event and returns what live viewers should get for it.
    pub fn apply_live(&mut self, e: &Event) -> Vec<Item> {
        // A filter update's frame is both the record and the item: built once.
        if let Event::FilterUpdate { time_ns, update } = e {
            let frame = filter_frame(*time_ns, update);
            self.record_filter(&frame);
            return vec![Item::frame(&frame)];
        }
        self.apply(e);
        match e {
            Event::Pose {
                local_pose, node, ..
            } => {
                let Some(scan) = self.last_record else {
                    return Vec::new();
                };
                let mut items = vec![Item::frame(&Frame::Pose {
                    pose: pose(&(self.correction() * local_pose)),
                    node: node.map(|n| n as u32),
                    scan,
                })];
                let interval = Duration::from_millis(SCAN_INTERVAL_MS);
                if self.scan_sent.is_none_or(|t| t.elapsed() >= interval)
                    && let Some(scan) = self.scan_frame()
                {
                    self.scan_sent = Some(Instant::now());
                    items.push(Item::frame(&scan));
                }
                items
            }
            Event::SubmapUpdated { id, .. } => self.tile(*id).map(Item::Tile).into_iter().collect(),
            Event::GraphOptimized { is_final, .. } => vec![self.graph_item(*is_final)],
            Event::LoopClosure {
                node,
                submap,
                score,
            } => vec![Item::frame(&Frame::LoopClosure {
                node: *node as u32,
                submap: *submap as u32,
                score: *score as f32,
            })],
            _ => Vec::new(),
        }
    }

    fn submap_global(&self, id: usize, local: &Rigid2) -> Rigid2 {
        self.optimized_submaps
            .get(id)
            .copied()
            .unwrap_or_else(|| self.correction() * local)
    }

    fn tile(&self, id: usize) -> Option<Arc<TileData>> {
        let (local, grid, _, finished) = self.submaps.get(&id)?;
        let l = grid.limits();
        let (start, size) = tile_window(grid);
        Some(Arc::new(TileData {
            id: id as u32,
            pose: pose(&self.submap_global(id, local)),
            local_pose: pose(local),
            resolution: l.resolution,
            origin: (
                l.origin_x + f64::from(start.0) * l.resolution,
                l.origin_y + f64::from(start.1) * l.resolution,
            ),
            width: size.0 as u32,
            height: size.1 as u32,
            finished: *finished,
            cells: Arc::new(tile_cells(grid, start, size)),
            encoded: std::sync::Mutex::new(Vec::new()),
        }))
    }

    fn graph_item(&self, is_final: bool) -> Item {
        let submaps = (0..self.optimized_submaps.len().max(self.submaps.len()))
            .map(|i| match self.submaps.get(&i) {
                Some((local, ..)) => pose(&self.submap_global(i, local)),
                None => self.optimized_submaps.get(i).map(pose).unwrap_or_default(),
            })
            .collect();
        Item::frame(&Frame::Graph {
            nodes: self
                .trajectory()
                .iter()
                .map(|(t, p)| (*t, pose(p)))
                .collect(),
            submaps,
            is_final,
        })
    }

    /// Takes in the final result: every submap's last grid and the final
    /// optimised poses.
    pub fn finish(&mut self, result: &mapwright_engine::slam::RunResult) {
        for sub in &result.submaps {
            self.submaps.insert(
                sub.id,
                (
                    sub.local_pose,
                    Arc::clone(&sub.grid),
                    sub.num_range_data,
                    true,
                ),
            );
        }
        self.optimized_submaps.clone_from(&result.submap_poses);
        self.optimized_nodes.clone_from(&result.trajectory);
    }

    /// Everything a viewer needs to draw the session as it is now, without
    /// the session header and the end marker.
    pub fn snapshot(&self) -> Vec<Item> {
        let mut out: Vec<Item> = self
            .submaps
            .keys()
            .filter_map(|&id| self.tile(id).map(Item::Tile))
            .collect();
        out.push(self.graph_item(self.final_graph));
        out.extend(
            self.loop_closures
                .chunks(LOOP_CLOSURES_PER_FRAME)
                .map(|c| Item::frame(&Frame::LoopClosures(c.to_vec()))),
        );
        out.extend(self.scan_frame().map(|f| Item::frame(&f)));
        let (scans, filter, slips) = (&self.scan_history, &self.filter_history, &self.slip_history);
        let frames = scans
            .len()
            .max(filter.len())
            .max(slips.len())
            .div_ceil(HISTORY_PER_FRAME);
        out.extend((0..frames).map(|i| {
            fn part<T: Clone>(v: &[T], i: usize) -> Vec<T> {
                let n = v.len();
                v[(i * HISTORY_PER_FRAME).min(n)..((i + 1) * HISTORY_PER_FRAME).min(n)].to_vec()
            }
            Item::frame(&Frame::History {
                scans: part(scans, i),
                filter: part(filter, i),
                slips: part(slips, i),
            })
        }));
        out
    }

    /// The latest scan, placed by the current correction.
    fn scan_frame(&self) -> Option<Frame> {
        let (time_ns, local, points) = self.last_scan.as_ref()?;
        // Centimetres; a point past ±327 m (none within a scanner's range)
        // is clamped.
        let cm = |v: f64| (v * 100.0).round().clamp(-32768.0, 32767.0) as i16;
        Some(Frame::Scan {
            time_ns: *time_ns,
            pose: pose(&(self.correction() * local)),
            points: points.iter().map(|p| (cm(p.x), cm(p.y))).collect(),
        })
    }

    /// The local → global correction of the newest optimised node, applied
    /// to everything the optimiser has not seen yet.
    fn correction(&self) -> Rigid2 {
        let n = self.optimized_nodes.len();
        match (n.checked_sub(1), self.optimized_nodes.last()) {
            (Some(i), Some(&(_, global))) if i < self.local_nodes.len() => {
                global * self.local_nodes[i].1.inverse()
            }
            _ => Rigid2::identity(),
        }
    }

    /// Node poses: optimised where known, corrected local poses after.
    pub fn trajectory(&self) -> Vec<(i64, Rigid2)> {
        let c = self.correction();
        let mut out = self.optimized_nodes.clone();
        out.extend(
            self.local_nodes
                .iter()
                .skip(self.optimized_nodes.len())
                .map(|&(t, p)| (t, c * p)),
        );
        out
    }

    /// The trajectory in TUM format.
    pub fn trajectory_tum(&self) -> String {
        write_tum(&self.trajectory())
    }

    /// The map of the submaps so far, at their latest global poses; `None`
    /// before the first submap snapshot.
    pub fn map(&self) -> Option<OccupancyMap> {
        let c = self.correction();
        let submaps: Vec<Submap> = self
            .submaps
            .iter()
            .map(|(&id, (local_pose, grid, n, finished))| Submap {
                id,
                local_pose: *local_pose,
                grid: Arc::clone(grid),
                num_range_data: *n,
                finished: *finished,
            })
            .collect();
        let first = submaps.first()?;
        let resolution = first.grid.limits().resolution;
        let poses: Vec<Rigid2> = submaps
            .iter()
            .map(|s| {
                self.optimized_submaps
                    .get(s.id)
                    .copied()
                    .unwrap_or(c * s.local_pose)
            })
            .collect();
        let refs: Vec<&Submap> = submaps.iter().collect();
        Some(merge(&refs, &poses, resolution))
    }
}

/// Encodes a tile for a viewer that already has `previous` (the tile it was
/// last sent for this submap): a delta when the geometry is unchanged.
pub fn encode_tile(t: &TileData, previous: Option<&Arc<TileData>>) -> Arc<Vec<u8>> {
    use mapwright_protocol::{Tile, TileCells, deflate, delta};
    let base = previous.filter(|p| {
        (p.width, p.height, p.origin, p.resolution) == (t.width, t.height, t.origin, t.resolution)
    });
    let mut cache = t.encoded.lock().unwrap_or_else(|p| p.into_inner());
    // A live Weak cannot point at a reused address, so pointer equality is
    // identity here.
    let hit = cache.iter().find(|(key, _)| match (key, base) {
        (None, None) => true,
        (Some(w), Some(b)) => w.upgrade().is_some_and(|w| Arc::ptr_eq(&w, b)),
        _ => false,
    });
    if let Some((_, bytes)) = hit {
        return bytes.clone();
    }
    let cells = match base {
        Some(p) => TileCells::Delta(delta(&p.cells, &t.cells)),
        None => TileCells::Full(deflate(&t.cells)),
    };
    let bytes = Arc::new(encode(&Frame::Submap(Tile {
        id: t.id,
        pose: t.pose,
        local_pose: t.local_pose,
        resolution: t.resolution,
        origin: t.origin,
        width: t.width,
        height: t.height,
        finished: t.finished,
        cells,
    })));
    // Keep a few: the common base, the whole tile, stragglers.
    if cache.len() >= 4 {
        cache.remove(0);
    }
    cache.push((base.map(Arc::downgrade), bytes.clone()));
    bytes
}

/// Writes a snapshot as a frame file (see [`super::frame_file`]), tiles
/// whole: what a viewer of a finished session gets.
pub fn snapshot_bytes(items: &[Item]) -> Vec<u8> {
    let mut out = Vec::new();
    for item in items {
        let frame = match item {
            Item::Frame(f) => f.as_ref().clone(),
            Item::Tile(t) => encode_tile(t, None).as_ref().clone(),
        };
        super::frame_file::append(&mut out, &frame);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point2;

    #[test]
    fn a_tile_is_the_known_window_snapped_to_blocks() {
        // 300 × 300 cells of 0.1 m, origin at (-15, -15).
        let mut grid = ProbabilityGrid::new(Point2::origin(), 0.1, 300, 300);
        for (x, y, p) in [(-7.95, -6.95, 0.9), (-2.05, 5.05, 0.2), (0.05, 0.05, 0.7)] {
            grid.set_probability_at(&Point2::new(x, y), p);
        }
        let (start, size) = tile_window(&grid);
        // Known cells span x 70..=129, y 80..=200.
        assert_eq!((start, size), ((64, 64), (128, 192)));
        let cells = tile_cells(&grid, start, size);
        assert_eq!(cells.len(), 128 * 192);
        // The tile holds every known cell, at its place; the rest of the
        // grid is unknown.
        let l = grid.limits();
        let mut known = 0;
        for y in 0..l.height {
            for x in 0..l.width {
                let Some(p) = grid.probability((x, y)) else {
                    continue;
                };
                known += 1;
                let (tx, ty) = (x - start.0, y - start.1);
                assert!((0..size.0).contains(&tx) && (0..size.1).contains(&ty));
                let v = cells[(ty * size.0 + tx) as usize];
                assert_eq!(v, 1 + (p * 254.0).round() as u8);
            }
        }
        assert_eq!(known, 3);
        assert_eq!(cells.iter().filter(|&&v| v != 0).count(), 3);
        // A grid with nothing known goes whole.
        let empty = ProbabilityGrid::new(Point2::origin(), 0.1, 100, 50);
        assert_eq!(tile_window(&empty), ((0, 0), (100, 50)));
    }

    #[test]
    fn a_snapshot_keeps_every_slip_that_thinning_drops_from_the_history() {
        let mut live = LiveMap::default();
        let n = 3 * mapwright_protocol::MAX_HISTORY;
        // Odd updates are the first that thinning drops.
        let slips = [1001, 12_345, n - 1];
        for i in 0..n {
            let update = UpdateDiagnostics {
                sensor: "odometry",
                innovation: vec![0.0, 0.0],
                nis: 1.0,
                nis_bound: Some(9.21),
                gated: false,
                rewound: if slips.contains(&i) { 8 } else { 0 },
                q_diag: [0.0; 6],
                r_diag: vec![0.1, 0.1],
                p_diag: [0.0; 6],
            };
            live.apply(&Event::FilterUpdate {
                time_ns: i as i64,
                update,
            });
        }
        let (mut filter, mut kept) = (Vec::new(), Vec::new());
        for item in live.snapshot() {
            if let Item::Frame(bytes) = item
                && let Ok(Frame::History {
                    filter: f,
                    slips: s,
                    ..
                }) = mapwright_protocol::decode(&bytes)
            {
                filter.extend(f);
                kept.extend(s.iter().map(|r| (r.time_ns as usize, r.rewound)));
            }
        }
        assert!(filter.len() <= mapwright_protocol::MAX_HISTORY);
        assert!(
            filter
                .iter()
                .all(|r| r.rewound == 0 || slips.contains(&(r.time_ns as usize)))
        );
        assert_eq!(kept, slips.map(|i| (i, 8)));
    }
}
