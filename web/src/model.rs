//! What the app knows: the session list from the REST API, and one
//! session's live map rebuilt from the live-view frames of
//! `mapwright-protocol` (snapshot, then updates).

use std::collections::BTreeMap;

use mapwright_protocol::{self as protocol, FilterRecord, Frame, Pose, ScanRecord, Thinned, Tile};

/// `GET /api/sessions`.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
pub struct SessionList {
    /// Newest first.
    pub sessions: Vec<SessionRow>,
}

/// A session as `GET /api/sessions` lists it (or `GET /api/sessions/{id}`
/// shows it).
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
pub struct SessionRow {
    /// 16 hex digits.
    pub id: String,
    /// Name given at creation.
    pub name: String,
    /// `baseline` or `improved`.
    pub mode: String,
    /// `created`, `queued`, `running`, `finished`, `failed`, `interrupted`.
    pub state: String,
    /// The error of a failed run.
    #[serde(default)]
    pub error: Option<String>,
    /// Where the run is.
    #[serde(default)]
    pub progress: Option<Progress>,
    /// A finished run's summary.
    #[serde(default)]
    pub summary: Option<Summary>,
    /// The last run was stored by an older server: its map shows once it
    /// is rerun.
    #[serde(default)]
    pub stale_snapshot: bool,
    /// The latest run's warnings (scans skipped, messages dropped), oldest
    /// first.
    #[serde(default)]
    pub warnings: Vec<String>,
}

/// The run to overlay on `selected`'s diagnostics: the same log in the
/// other mode — a session of the same name and another mode, a finished one
/// before a running one, the newest first. Runs that failed or have not
/// started have nothing to plot.
pub fn sibling<'a>(sessions: &'a [SessionRow], selected: &str) -> Option<&'a SessionRow> {
    let me = sessions.iter().find(|s| s.id == selected)?;
    let rank = |s: &SessionRow| match s.state.as_str() {
        "finished" => Some(2),
        "running" | "interrupted" => Some(1),
        _ => None,
    };
    sessions
        .iter()
        .enumerate()
        .filter(|(_, s)| s.name == me.name && s.mode != me.mode)
        .filter_map(|(i, s)| rank(s).map(|r| ((r, i), s)))
        .max_by_key(|(key, _)| *key)
        .map(|(_, s)| s)
}

/// A session's progress.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
pub struct Progress {
    /// Percent of the log consumed, when its size is known.
    #[serde(default)]
    pub percent: Option<f64>,
    /// Log time reached, s.
    #[serde(default)]
    pub log_time_s: f64,
    /// Scans processed.
    #[serde(default)]
    pub scans: u64,
    /// Trajectory nodes.
    #[serde(default)]
    pub nodes: u64,
    /// Loop closures.
    #[serde(default)]
    pub loop_closures: u64,
    /// Log time over wall time.
    #[serde(default)]
    pub realtime_factor: f64,
    /// How late the scans are stamped against the odometry, s, as
    /// estimated so far.
    #[serde(default)]
    pub scan_latency_s: Option<f64>,
    /// A finished run's mean map entropy, nats (lower is crisper).
    #[serde(default)]
    pub map_entropy: Option<f64>,
    /// A finished run's wall-heading spread, degrees (lower is straighter).
    #[serde(default)]
    pub wall_heading_deg: Option<f64>,
}

/// What the app reads of a finished run's summary.
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
pub struct Summary {
    /// The time windows behind the wall-heading spread: only
    /// `GET /api/sessions/{id}` sends them (the list leaves them out), and
    /// a run stored by an older server has none.
    #[serde(default)]
    pub wall_windows: Vec<WallWindow>,
    /// Where the run's wheel odometry came from (none from an older
    /// server).
    #[serde(default)]
    pub odometry: Option<OdometryUsed>,
}

/// A finished run's wheel odometry, by source (`summary.json`'s).
#[derive(Debug, Clone, Default, PartialEq, serde::Deserialize)]
pub struct OdometryUsed {
    /// Odometry-topic messages.
    #[serde(default)]
    pub topic_messages: u64,
    /// Poses on scan lines (CARMEN).
    #[serde(default)]
    pub scan_poses: u64,
    /// `/tf` transforms.
    #[serde(default)]
    pub tf_transforms: u64,
    /// Their frames, `odom → base_footprint`.
    #[serde(default)]
    pub tf_frames: Option<String>,
}

impl OdometryUsed {
    /// One line for the session list: where the odometry came from.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if self.topic_messages > 0 {
            parts.push(format!("{} messages", self.topic_messages));
        }
        if self.scan_poses > 0 {
            parts.push(format!("{} on scan lines", self.scan_poses));
        }
        if self.tf_transforms > 0 {
            let frames = self.tf_frames.as_deref().unwrap_or("odom");
            parts.push(format!("{} from /tf ({frames})", self.tf_transforms));
        }
        if parts.is_empty() {
            "no odometry: scan matching alone".into()
        } else {
            format!("odometry: {}", parts.join(", "))
        }
    }
}

/// One 20 s window of a finished run's wall heading.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
pub struct WallWindow {
    /// Its start, the scans' stamp, ns.
    pub start_ns: i64,
    /// The mean offset of its walls from the map's main direction, degrees.
    pub offset_deg: f64,
}

/// One submap as last received: geometry, pose and decoded cells.
#[derive(Debug, Clone)]
pub struct Submap {
    /// The tile's geometry and pose (cells left empty).
    pub tile: Tile,
    /// One byte per cell: 0 unknown, else 1 + 254 p.
    pub cells: Vec<u8>,
    /// Bumped whenever the cells change (the view re-uploads its texture).
    pub version: u64,
}

/// One point of a diagnostics series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterPoint {
    /// Log time, s from the first frame.
    pub t: f64,
    /// Normalised innovation squared.
    pub nis: f64,
    /// The χ² bound, if the filter gates.
    pub bound: Option<f64>,
    /// The update was gated.
    pub gated: bool,
    /// Odometry (true) or matched pose.
    pub odometry: bool,
    /// The innovation's first two terms (see [`FilterRecord`]).
    pub innovation: [f64; 2],
    /// diag R of the update.
    pub r0: f64,
    /// diag Q, first velocity term.
    pub q_v: f64,
}

/// A matched scan, for the diagnostics plots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanPoint {
    /// Log time, s.
    pub t: f64,
    /// Wall-clock time it was matched, s since the run's first scan.
    pub wall_s: f64,
    /// Match score (mean grid probability).
    pub score: f64,
    /// Returns after the range filter.
    pub points_in: u32,
    /// After the fine voxel filter.
    pub points_voxel: u32,
    /// Used for matching.
    pub points: u32,
}

/// One session's map, as the live view has told it so far.
#[derive(Debug, Default)]
pub struct LiveMap {
    /// The session's identity and state.
    pub session: Option<protocol::SessionInfo>,
    /// Submaps by id.
    pub submaps: BTreeMap<u32, Submap>,
    /// Node poses: optimised ones, then those matched since.
    pub nodes: Vec<(i64, Pose)>,
    /// Loop closures (node, submap).
    pub loop_closures: Vec<(u32, u32)>,
    /// The latest matched pose.
    pub current: Option<Pose>,
    /// The latest scan's matched points, world metres.
    pub scan: Vec<[f64; 2]>,
    /// The filter updates.
    pub filter: Thinned<FilterPoint>,
    /// When the filter flagged a wheel slip, s (as the filter's times).
    pub slips: Thinned<f64>,
    /// The matched scans.
    pub scans: Thinned<ScanPoint>,
    /// The last progress frame (nodes and loop closures are the map's).
    pub progress: Option<Progress>,
    /// The snapshot has arrived in full.
    pub snapshot_done: bool,
    /// The final optimisation has arrived.
    pub final_graph: bool,
    /// Frames that failed to decode.
    pub bad_frames: u64,
    first_time_ns: Option<i64>,
    version: u64,
    revision: u64,
}

impl LiveMap {
    /// The time of node `k` (0-based), s since the first node.
    pub fn node_time_s(&self, k: usize) -> Option<f64> {
        let first = self.nodes.first()?.0;
        Some((self.nodes.get(k)?.0 - first) as f64 * 1e-9)
    }

    /// How many nodes the trajectory has `secs` after its first node (the
    /// timeline scrubbed by time). Nodes are in time order.
    pub fn nodes_until_s(&self, secs: f64) -> usize {
        let Some(first) = self.nodes.first().map(|n| n.0) else {
            return 0;
        };
        self.nodes
            .partition_point(|(t, _)| ((t - first) as f64 * 1e-9) <= secs)
    }

    /// The real-time factor over the run: at each matched scan, the log
    /// time over the wall time of the last `window_s` of log (from the
    /// first scan while less has passed), as `[log time, factor]`.
    pub fn realtime_series(&self, window_s: f64) -> Vec<[f64; 2]> {
        let mut out = Vec::with_capacity(self.scans.len());
        let mut start = 0;
        for (i, s) in self.scans.iter().enumerate() {
            while start + 1 < i && s.t - self.scans[start + 1].t >= window_s {
                start += 1;
            }
            let from = &self.scans[start];
            let wall = s.wall_s - from.wall_s;
            if wall > 0.0 {
                out.push([s.t, (s.t - from.t) / wall]);
            }
        }
        out
    }

    /// Applies one binary frame; a frame that does not decode is counted
    /// and dropped.
    pub fn apply_bytes(&mut self, bytes: &[u8]) {
        match protocol::decode(bytes) {
            Ok(frame) => self.apply(frame),
            Err(_) => self.bad_frames += 1,
        }
    }

    /// Where the run stands by its live feed (progress frames, nodes and
    /// loop closures as they come): fresher than the session list, which
    /// is polled once a second. `None` before the first progress frame.
    pub fn progress_row(&self) -> Option<Progress> {
        Some(Progress {
            nodes: self.nodes.len() as u64,
            loop_closures: self.loop_closures.len() as u64,
            ..self.progress.clone()?
        })
    }

    /// A log time on the diagnostics plots' axis (s since the first
    /// plotted record), once there is one.
    pub fn plot_time_s(&self, time_ns: i64) -> Option<f64> {
        Some((time_ns - self.first_time_ns?) as f64 * 1e-9)
    }

    /// A finished run's wall windows on the diagnostics plots' axis:
    /// (window start, mean wall offset in degrees).
    pub fn wall_series(&self, windows: &[WallWindow]) -> Vec<[f64; 2]> {
        windows
            .iter()
            .filter_map(|w| Some([self.plot_time_s(w.start_ns)?, w.offset_deg]))
            .collect()
    }

    fn seconds(&mut self, time_ns: i64) -> f64 {
        let first = *self.first_time_ns.get_or_insert(time_ns);
        (time_ns - first) as f64 * 1e-9
    }

    /// Counts the changes to what the map draws (submaps, nodes, loop
    /// closures): equal revisions, equal map.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    /// Applies one frame.
    pub fn apply(&mut self, frame: Frame) {
        if !matches!(
            frame,
            Frame::Filter { .. }
                | Frame::Progress { .. }
                | Frame::Pose { node: None, .. }
                | Frame::Scan { .. }
                | Frame::History { .. }
        ) {
            self.revision += 1;
        }
        match frame {
            Frame::Session(info) => {
                // A snapshot follows: it resends every node, loop closure
                // and the diagnostics so far (submaps are replaced tile by
                // tile).
                self.nodes.clear();
                self.loop_closures.clear();
                self.scan.clear();
                self.scans.clear();
                self.filter.clear();
                self.slips.clear();
                self.snapshot_done = false;
                self.final_graph = false;
                self.session = Some(info);
            }
            Frame::Pose { pose, node, scan } => {
                self.current = Some(pose);
                if node.is_some_and(|n| n as usize == self.nodes.len()) {
                    self.nodes.push((scan.time_ns, pose));
                }
                self.push_scan(scan);
            }
            Frame::Submap(tile) => self.apply_tile(tile),
            Frame::Graph {
                nodes,
                submaps,
                is_final,
            } => {
                // Nodes matched after this optimisation keep their place
                // at the end.
                let later: Vec<(i64, Pose)> = self.nodes.get(nodes.len()..).unwrap_or(&[]).to_vec();
                self.nodes = nodes;
                self.nodes.extend(later);
                for (id, pose) in submaps.into_iter().enumerate() {
                    if let Some(s) = self.submaps.get_mut(&(id as u32)) {
                        s.tile.pose = pose;
                    }
                }
                self.final_graph |= is_final;
            }
            Frame::LoopClosure { node, submap, .. } => self.loop_closures.push((node, submap)),
            Frame::LoopClosures(closures) => self
                .loop_closures
                .extend(closures.into_iter().map(|(node, submap, _)| (node, submap))),
            frame @ Frame::Filter { .. } => {
                if let Some(r) = FilterRecord::of(&frame) {
                    self.push_filter(r);
                    if r.rewound > 0 {
                        self.push_slip(r);
                    }
                }
            }
            Frame::History {
                scans,
                filter,
                slips,
            } => {
                for r in scans {
                    self.push_scan(r);
                }
                for r in filter {
                    self.push_filter(r);
                }
                for r in slips {
                    self.push_slip(r);
                }
            }
            Frame::Progress {
                percent,
                log_time_s,
                scans,
                realtime_factor,
                scan_latency_s,
            } => {
                self.progress = Some(Progress {
                    percent,
                    log_time_s,
                    scans,
                    realtime_factor,
                    scan_latency_s,
                    ..Progress::default()
                });
            }
            Frame::SnapshotEnd => self.snapshot_done = true,
            Frame::Scan { pose, points, .. } => {
                let (sin, cos) = pose.theta.sin_cos();
                self.scan = points
                    .into_iter()
                    .map(|(x, y)| {
                        let (x, y) = (f64::from(x) * 0.01, f64::from(y) * 0.01);
                        [pose.x + cos * x - sin * y, pose.y + sin * x + cos * y]
                    })
                    .collect();
            }
        }
    }

    fn push_scan(&mut self, r: ScanRecord) {
        let t = self.seconds(r.time_ns);
        self.scans.push(ScanPoint {
            t,
            wall_s: f64::from(r.wall_ms) * 1e-3,
            score: f64::from(r.score),
            points_in: r.points_in,
            points_voxel: r.points_voxel,
            points: r.points,
        });
    }

    fn push_filter(&mut self, r: FilterRecord) {
        let t = self.seconds(r.time_ns);
        self.filter.push(FilterPoint {
            t,
            nis: r.nis,
            bound: r.nis_bound,
            gated: r.gated,
            odometry: r.odometry,
            innovation: r.innovation,
            r0: r.r0,
            q_v: r.q_v,
        });
    }

    fn push_slip(&mut self, r: FilterRecord) {
        let t = self.seconds(r.time_ns);
        self.slips.push(t);
    }

    fn apply_tile(&mut self, mut tile: Tile) {
        let previous = self
            .submaps
            .get(&tile.id)
            .filter(|s| (s.tile.width, s.tile.height) == (tile.width, tile.height))
            .map(|s| s.cells.as_slice());
        let Ok(cells) = protocol::tile_cells(&tile, previous) else {
            self.bad_frames += 1;
            return;
        };
        tile.cells = protocol::TileCells::Full(Vec::new());
        self.version += 1;
        self.submaps.insert(
            tile.id,
            Submap {
                tile,
                cells,
                version: self.version,
            },
        );
    }

    /// The bounding box of everything known, world metres: (min, max).
    pub fn bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut grow = |x: f64, y: f64| {
            lo = [lo[0].min(x), lo[1].min(y)];
            hi = [hi[0].max(x), hi[1].max(y)];
        };
        for (_, p) in &self.nodes {
            grow(p.x, p.y);
        }
        for s in self.submaps.values() {
            for c in submap_corners(&s.tile) {
                grow(c[0], c[1]);
            }
        }
        (lo[0] <= hi[0]).then_some((lo, hi))
    }
}

/// A submap's four corners in the world (lower-left, lower-right,
/// upper-right, upper-left of the grid): a grid point p is at
/// pose · local_pose⁻¹ · p.
pub fn submap_corners(t: &Tile) -> [[f64; 2]; 4] {
    let (w, h) = (
        f64::from(t.width) * t.resolution,
        f64::from(t.height) * t.resolution,
    );
    let (ox, oy) = t.origin;
    [[ox, oy], [ox + w, oy], [ox + w, oy + h], [ox, oy + h]].map(|p| to_world(t, p))
}

/// A point of a submap's local frame, in the world.
pub fn to_world(t: &Tile, p: [f64; 2]) -> [f64; 2] {
    // local_pose⁻¹ · p
    let l = t.local_pose;
    let (s, c) = l.theta.sin_cos();
    let (dx, dy) = (p[0] - l.x, p[1] - l.y);
    let q = [c * dx + s * dy, -s * dx + c * dy];
    // pose · q
    let g = t.pose;
    let (s, c) = g.theta.sin_cos();
    [g.x + c * q[0] - s * q[1], g.y + s * q[0] + c * q[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timeline_maps_seconds_to_nodes_and_back() {
        let mut map = LiveMap::default();
        assert_eq!(map.nodes_until_s(5.0), 0);
        // Nodes at 10 s, 10.5 s, 12 s, 20 s of log time.
        map.nodes = [10.0, 10.5, 12.0, 20.0]
            .iter()
            .map(|s| ((s * 1e9) as i64, Pose::default()))
            .collect();
        assert_eq!(map.node_time_s(2), Some(2.0));
        assert_eq!(map.node_time_s(4), None);
        let until: Vec<usize> = [-1.0, 0.0, 0.4, 0.5, 1.99, 2.0, 9.9, 10.0, 99.0]
            .iter()
            .map(|&s| map.nodes_until_s(s))
            .collect();
        assert_eq!(until, [0, 1, 1, 2, 2, 3, 3, 4, 4]);
        // Round trip: the time of the last node shown shows that node.
        for k in 0..4 {
            assert_eq!(map.nodes_until_s(map.node_time_s(k).unwrap()), k + 1);
        }
    }

    #[test]
    fn a_row_carries_the_scan_latency_map_entropy_wall_heading_a_stale_snapshot_flag_and_warnings()
    {
        // As the server shows sessions (with the windows, as one session's
        // GET does): fields the app does not show are ignored, a missing or
        // null estimate is none.
        let json = r#"{"sessions":[{"id":"a","name":"aces","mode":"baseline",
            "state":"finished","summary":{"scans":7374,
            "wall_windows":[{"start_s":0.0,"start_ns":5,"wall_m":3.5,"offset_deg":0.25},
            {"start_s":20.0,"start_ns":20000000005,"wall_m":1.0,"offset_deg":-0.5}]},
            "progress":{"percent":100.0,
            "scans":7374,"scan_latency_s":0.06,"map_entropy":-2.386,"wall_heading_deg":0.255}},
            {"id":"b","name":"bag","mode":"baseline","state":"finished",
            "summary":{"scans":9},"progress":{"scans":9,"scan_latency_s":null}},
            {"id":"c","name":"old","mode":"baseline","state":"finished",
            "progress":{"scans":9},"stale_snapshot":true,
            "warnings":["2 scans had no usable range reading and were skipped"]}]}"#;
        let list: SessionList = serde_json::from_str(json).unwrap();
        let lag = |i: usize| {
            let row: &SessionRow = &list.sessions[i];
            row.progress.as_ref().and_then(|p| p.scan_latency_s)
        };
        assert_eq!((lag(0), lag(1), lag(2)), (Some(0.06), None, None));
        let mme: Vec<Option<f64>> = list
            .sessions
            .iter()
            .map(|s| s.progress.as_ref().and_then(|p| p.map_entropy))
            .collect();
        assert_eq!(mme, [Some(-2.386), None, None]);
        let walls: Vec<Option<f64>> = list
            .sessions
            .iter()
            .map(|s| s.progress.as_ref().and_then(|p| p.wall_heading_deg))
            .collect();
        assert_eq!(walls, [Some(0.255), None, None]);
        let windows: Vec<Vec<WallWindow>> = list
            .sessions
            .iter()
            .map(|s| {
                s.summary
                    .as_ref()
                    .map_or_else(Vec::new, |s| s.wall_windows.clone())
            })
            .collect();
        let first = [
            WallWindow {
                start_ns: 5,
                offset_deg: 0.25,
            },
            WallWindow {
                start_ns: 20_000_000_005,
                offset_deg: -0.5,
            },
        ];
        assert_eq!(windows, [first.to_vec(), vec![], vec![]]);
        let stale: Vec<bool> = list.sessions.iter().map(|s| s.stale_snapshot).collect();
        assert_eq!(stale, [false, false, true]);
        let warned: Vec<usize> = list.sessions.iter().map(|s| s.warnings.len()).collect();
        assert_eq!(warned, [0, 0, 1]);
    }

    #[test]
    fn a_runs_odometry_reads_as_its_source() {
        let label = |json: &str| {
            let summary: Summary = serde_json::from_str(json).unwrap();
            summary.odometry.map(|o| o.label())
        };
        assert_eq!(label("{}"), None, "an older server's summary");
        assert_eq!(
            label(
                r#"{"odometry":{"topic_messages":0,"scan_poses":0,"tf_transforms":1853,"tf_frames":"odom → base_footprint"}}"#
            ),
            Some("odometry: 1853 from /tf (odom → base_footprint)".into())
        );
        assert_eq!(
            label(
                r#"{"odometry":{"topic_messages":1853,"scan_poses":1852,"tf_transforms":0,"tf_frames":null}}"#
            ),
            Some("odometry: 1853 messages, 1852 on scan lines".into())
        );
        assert_eq!(
            label(
                r#"{"odometry":{"topic_messages":0,"scan_poses":0,"tf_transforms":0,"tf_frames":null}}"#
            ),
            Some("no odometry: scan matching alone".into())
        );
    }

    #[test]
    fn the_sibling_is_the_same_log_in_the_other_mode() {
        let row = |id: &str, name: &str, mode: &str, state: &str| SessionRow {
            id: id.into(),
            name: name.into(),
            mode: mode.into(),
            state: state.into(),
            ..Default::default()
        };
        let sessions = vec![
            row("a", "aces.clf", "baseline", "finished"),
            row("b", "aces.clf", "improved", "finished"),
            row("c", "aces.clf", "improved", "running"),
            row("d", "aces.clf", "improved", "failed"),
            row("e", "intel.clf", "improved", "finished"),
            row("f", "aces.clf", "baseline", "finished"),
            row("g", "aces.clf", "improved", "finished"),
        ];
        // Finished beats running, newer beats older; failed, other logs and
        // the same mode never.
        assert_eq!(sibling(&sessions, "a").map(|s| s.id.as_str()), Some("g"));
        assert_eq!(sibling(&sessions, "g").map(|s| s.id.as_str()), Some("f"));
        assert_eq!(sibling(&sessions, "e"), None);
        assert_eq!(sibling(&sessions, "zz"), None);
        let running_only = vec![
            row("a", "x", "baseline", "finished"),
            row("c", "x", "improved", "running"),
            row("d", "x", "improved", "created"),
        ];
        assert_eq!(
            sibling(&running_only, "a").map(|s| s.id.as_str()),
            Some("c")
        );
    }
    use mapwright_protocol::{TileCells, deflate, delta, encode};

    fn tile(cells: TileCells, pose: Pose) -> Tile {
        Tile {
            id: 0,
            pose,
            local_pose: Pose::default(),
            resolution: 0.5,
            origin: (-1.0, -1.0),
            width: 4,
            height: 4,
            finished: false,
            cells,
        }
    }

    #[test]
    fn a_delta_tile_rebuilds_the_cells_and_a_graph_moves_the_submap() {
        let mut map = LiveMap::default();
        let first: Vec<u8> = (0..16).collect();
        let mut second = first.clone();
        second[5] = 200;
        map.apply_bytes(&encode(&Frame::Submap(tile(
            TileCells::Full(deflate(&first)),
            Pose::default(),
        ))));
        map.apply_bytes(&encode(&Frame::Submap(tile(
            TileCells::Delta(delta(&first, &second)),
            Pose::default(),
        ))));
        assert_eq!(map.submaps[&0].cells, second);
        let moved = Pose {
            x: 10.0,
            y: 0.0,
            theta: std::f64::consts::FRAC_PI_2,
        };
        map.apply(Frame::Graph {
            nodes: vec![(0, moved)],
            submaps: vec![moved],
            is_final: true,
        });
        // The grid's lower-left corner (-1, -1) turned by 90° about the
        // origin and shifted by 10 m in x.
        let c = submap_corners(&map.submaps[&0].tile)[0];
        assert!(
            (c[0] - 11.0).abs() < 1e-9 && (c[1] + 1.0).abs() < 1e-9,
            "{c:?}"
        );
        assert!(map.final_graph && map.nodes.len() == 1);
    }

    #[test]
    fn garbage_frames_are_counted_not_applied() {
        let mut map = LiveMap::default();
        map.apply_bytes(&[0xff, 1, 2, 3]);
        map.apply_bytes(&[]);
        assert_eq!(map.bad_frames, 2);
        assert!(map.submaps.is_empty() && map.bounds().is_none());
    }

    #[test]
    fn the_realtime_series_follows_the_speed_over_its_window() {
        let mut map = LiveMap::default();
        // 10 scans a second of log; 20× real time for 30 s of log, then a
        // stall at 2× for 10 s, then 20× again.
        let mut wall_s = 0.0f64;
        let mut records = Vec::new();
        for i in 0..600 {
            let t = f64::from(i) * 0.1;
            wall_s += if (30.0..40.0).contains(&t) {
                0.05
            } else {
                0.005
            };
            records.push(ScanRecord {
                time_ns: 1_000_000_000 + i64::from(i) * 100_000_000,
                wall_ms: (wall_s * 1e3).round() as u32,
                score: 0.5,
                points: 100,
                points_in: 361,
                points_voxel: 300,
            });
        }
        map.apply(Frame::History {
            scans: records,
            filter: Vec::new(),
            slips: Vec::new(),
        });
        let series = map.realtime_series(5.0);
        let at = |t: f64| {
            series
                .iter()
                .find(|p| p[0] >= t)
                .map(|p| p[1])
                .unwrap_or_default()
        };
        for (t, want) in [(20.0, 20.0), (38.0, 2.0), (55.0, 20.0)] {
            assert!(
                (at(t) - want).abs() < 0.1 * want,
                "at {t} s: {} not {want}",
                at(t)
            );
        }
        assert!(series.windows(2).all(|w| w[0][0] < w[1][0]));
    }

    #[test]
    fn wall_windows_go_on_the_plots_axis_once_it_has_a_start() {
        let mut map = LiveMap::default();
        let windows = [
            WallWindow {
                start_ns: 3_000_000_000,
                offset_deg: 0.4,
            },
            WallWindow {
                start_ns: 23_000_000_000,
                offset_deg: -0.1,
            },
        ];
        assert!(
            map.wall_series(&windows).is_empty(),
            "no axis before a record"
        );
        let scan = ScanRecord {
            time_ns: 1_000_000_000,
            wall_ms: 0,
            score: 0.5,
            points: 100,
            points_in: 361,
            points_voxel: 300,
        };
        map.apply(Frame::History {
            scans: vec![scan],
            filter: Vec::new(),
            slips: Vec::new(),
        });
        assert_eq!(map.wall_series(&windows), [[2.0, 0.4], [22.0, -0.1]]);
    }

    #[test]
    fn the_live_feed_gives_the_progress_row() {
        let mut map = LiveMap::default();
        assert_eq!(map.progress_row(), None);
        for n in 0..3u32 {
            map.apply(Frame::Pose {
                pose: Pose::default(),
                node: Some(n),
                scan: ScanRecord {
                    time_ns: i64::from(n),
                    wall_ms: 0,
                    score: 0.5,
                    points: 100,
                    points_in: 180,
                    points_voxel: 170,
                },
            });
        }
        map.apply(Frame::LoopClosure {
            node: 2,
            submap: 0,
            score: 0.7,
        });
        map.apply(Frame::Progress {
            percent: Some(40.0),
            log_time_s: 12.0,
            scans: 3,
            realtime_factor: 25.0,
            scan_latency_s: Some(0.08),
        });
        let p = map.progress_row().unwrap();
        assert_eq!(
            (p.percent, p.scans, p.nodes, p.loop_closures),
            (Some(40.0), 3, 3, 1)
        );
        assert_eq!(
            (p.log_time_s, p.realtime_factor, p.scan_latency_s),
            (12.0, 25.0, Some(0.08))
        );
    }

    #[test]
    fn nodes_matched_after_an_optimisation_stay_at_the_end() {
        let mut map = LiveMap::default();
        for n in 0..3 {
            map.apply(Frame::Pose {
                pose: Pose {
                    x: n as f64,
                    ..Pose::default()
                },
                node: Some(n as u32),
                scan: ScanRecord {
                    time_ns: n,
                    wall_ms: 0,
                    score: 0.5,
                    points: 100,
                    points_in: 180,
                    points_voxel: 170,
                },
            });
        }
        map.apply(Frame::Graph {
            nodes: vec![(0, Pose::default()), (1, Pose::default())],
            submaps: vec![],
            is_final: false,
        });
        assert_eq!(map.nodes.len(), 3);
        assert_eq!(map.nodes[2].1.x, 2.0);
        assert_eq!(map.scans.len(), 3);
    }

    #[test]
    fn a_snapshots_history_replaces_the_diagnostics() {
        let record = |i: i64| ScanRecord {
            time_ns: 1_000_000_000 + i * 100_000_000,
            wall_ms: i as u32,
            score: 0.5,
            points: 100 + i as u32,
            points_in: 361,
            points_voxel: 300,
        };
        let update = |i: i64| FilterRecord {
            time_ns: 1_000_000_000 + i * 50_000_000,
            odometry: i % 2 == 0,
            innovation: [0.01, -0.02],
            nis: 1.0,
            nis_bound: Some(5.99),
            gated: false,
            rewound: 0,
            r0: 0.1,
            q_v: 0.2,
        };
        let slip = |i: i64| FilterRecord {
            rewound: 8,
            ..update(i)
        };
        let snapshot = |n: i64| {
            vec![
                Frame::Session(protocol::SessionInfo::default()),
                Frame::History {
                    scans: (0..n).map(record).collect(),
                    filter: (0..2 * n).map(update).collect(),
                    slips: vec![slip(n)],
                },
                Frame::SnapshotEnd,
            ]
        };
        let mut map = LiveMap::default();
        let revision = map.revision();
        for f in snapshot(3) {
            map.apply(f);
        }
        assert_eq!((map.scans.len(), map.filter.len()), (3, 6));
        assert_eq!(map.scans[2].t, 0.2);
        assert_eq!(map.scans[2].points, 102);
        assert!(map.filter[1].t == 0.05 && !map.filter[1].odometry);
        // On the axis of the update with its stamp.
        assert_eq!(&map.slips[..], &[map.filter[3].t]);
        // A fresh snapshot (a viewer moved past its backlog, a run's end)
        // replaces what came before instead of adding to it.
        for f in snapshot(5) {
            map.apply(f);
        }
        assert_eq!((map.scans.len(), map.filter.len()), (5, 10));
        assert_eq!(map.scans[4].t, 0.4);
        assert_eq!(&map.slips[..], &[map.filter[5].t]);
        // A live update marks a slip only when it took readings back.
        for rewound in [0, 4] {
            map.apply(Frame::Filter {
                time_ns: 2_000_000_000,
                sensor: "odometry".into(),
                innovation: vec![0.3, 0.2],
                nis: 20.0,
                nis_bound: Some(9.21),
                gated: true,
                rewound,
                q_diag: vec![0.0; 6],
                r_diag: vec![0.1, 0.1],
                p_diag: vec![0.0; 6],
            });
        }
        assert_eq!((map.filter.len(), map.slips.len()), (12, 2));
        assert_eq!(map.slips[1], 1.0);
        // Diagnostics are not map changes (Session and SnapshotEnd are).
        assert_eq!(map.revision(), revision + 4);
    }

    #[test]
    fn a_scan_is_placed_at_its_pose_and_leaves_the_map_revision_alone() {
        let mut map = LiveMap::default();
        let revision = map.revision();
        map.apply(Frame::Scan {
            time_ns: 1,
            pose: Pose {
                x: 1.0,
                y: 2.0,
                theta: std::f64::consts::FRAC_PI_2,
            },
            points: vec![(100, 0), (0, -250)],
        });
        assert_eq!(map.revision(), revision);
        let expect = [[1.0, 3.0], [3.5, 2.0]];
        assert_eq!(map.scan.len(), 2);
        for (p, e) in map.scan.iter().zip(expect) {
            assert!(
                (p[0] - e[0]).abs() < 1e-12 && (p[1] - e[1]).abs() < 1e-12,
                "{p:?}"
            );
        }
        // A new snapshot starts without it.
        map.apply(Frame::Session(protocol::SessionInfo::default()));
        assert!(map.scan.is_empty());
    }

    #[test]
    fn the_session_list_parses_the_servers_json() {
        let text = r#"{"sessions": [{"id":"0123456789abcdef","name":"aces","mode":"improved","state":"running",
            "created_s":1,"log_bytes":10,"error":null,
            "progress":{"bytes_read":5,"bytes_total":10,"percent":50.0,"log_time_s":12.5,
            "scans":40,"nodes":12,"loop_closures":1,"realtime_factor":30.0}}]}"#;
        let rows = serde_json::from_str::<SessionList>(text)
            .unwrap_or_default()
            .sessions;
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].progress.as_ref().map(|p| p.nodes), Some(12));
    }
}
