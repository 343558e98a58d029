//! The live-view wire format of Mapwright: what `GET /api/sessions/{id}/live`
//! sends over its WebSocket, shared by the server (encoding) and the web app
//! (decoding).
//!
//! # Encoding
//!
//! Every WebSocket message is one binary frame:
//!
//! | bytes | content |
//! |---|---|
//! | 0 | [`VERSION`] (5) |
//! | 1.. | a [`Frame`] in [postcard](https://docs.rs/postcard) encoding (serde; enum variants as a varint index in declaration order, integers as varints, floats little-endian, sequences length-prefixed) |
//!
//! A viewer gets a snapshot on connect — [`Frame::Session`], every submap as
//! a full [`Frame::Submap`], [`Frame::Graph`] with all node poses, the loop
//! closures, the latest [`Frame::Scan`], the run's diagnostics so far in
//! [`Frame::History`], then [`Frame::SnapshotEnd`] — and incremental frames
//! after that; the [`Feed::Diagnostics`] feed leaves the map's frames out.
//! A viewer that falls behind is sent a fresh snapshot instead of the
//! frames it missed. New frame kinds are appended (older decoders reject
//! them with [`DecodeError`]); any other change bumps [`VERSION`].
//!
//! Submap cells are one byte each: 0 unknown, otherwise 1–255 for an
//! occupancy probability of (v − 1) / 254. A [`Tile`] carries them deflated,
//! either whole or as the XOR with the previous tile of the same submap and
//! geometry ([`TileCells::Delta`]), which is mostly zeros and compresses to
//! little.
//!
//! ```
//! use mapwright_protocol::{Frame, decode, encode};
//! let f = Frame::LoopClosure { node: 7, submap: 2, score: 0.61 };
//! assert_eq!(decode(&encode(&f)).unwrap(), f);
//! ```

use std::io::{Read, Write};

use serde::{Deserialize, Serialize};

/// The encoding version, the first byte of every frame.
pub const VERSION: u8 = 5;

/// Largest decompressed tile, bytes (a 4096 × 4096 submap).
pub const MAX_TILE_CELLS: usize = 4096 * 4096;

/// A planar pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Pose {
    /// x, m.
    pub x: f64,
    /// y, m.
    pub y: f64,
    /// Heading, rad.
    pub theta: f64,
}

/// Where a session stands (sent first and whenever it changes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct SessionInfo {
    /// Session id.
    pub id: String,
    /// Name.
    pub name: String,
    /// Mode (`baseline`, …).
    pub mode: String,
    /// State (`created`, `queued`, `running`, `finished`, `failed`, `interrupted`).
    pub state: String,
    /// Error of a failed run.
    pub error: Option<String>,
}

/// A submap grid, whole or as a delta.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tile {
    /// Submap id.
    pub id: u32,
    /// Global pose of the submap (optimised when known).
    pub pose: Pose,
    /// The submap's pose in the local SLAM frame. The grid is in
    /// local-frame coordinates: a grid point p is at pose · local_pose⁻¹ · p
    /// globally (and stays so when [`Frame::Graph`] moves the submap).
    pub local_pose: Pose,
    /// Cell size, m.
    pub resolution: f64,
    /// Local-frame coordinates of the lower-left corner of cell (0, 0), m.
    pub origin: (f64, f64),
    /// Columns.
    pub width: u32,
    /// Rows (row 0 at the bottom).
    pub height: u32,
    /// No more scans go in.
    pub finished: bool,
    /// Deflated cells.
    pub cells: TileCells,
}

/// Deflated cell bytes, row-major from the bottom row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TileCells {
    /// The cells themselves.
    Full(Vec<u8>),
    /// XOR with the previous tile of this submap (same geometry).
    Delta(Vec<u8>),
}

/// One live-view message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Frame {
    /// The session's identity and state.
    Session(SessionInfo),
    /// A scan was matched.
    Pose {
        /// Global pose (the local pose corrected by the last optimisation).
        pose: Pose,
        /// The node it became, if any.
        node: Option<u32>,
        /// Its time and diagnostics.
        scan: ScanRecord,
    },
    /// A submap changed.
    Submap(Tile),
    /// The pose graph was optimised: every node and submap pose.
    Graph {
        /// Node times (ns) and global poses.
        nodes: Vec<(i64, Pose)>,
        /// Submap global poses, by id.
        submaps: Vec<Pose>,
        /// The final optimisation of the run.
        is_final: bool,
    },
    /// A loop closure was found.
    LoopClosure {
        /// Node index.
        node: u32,
        /// Submap id.
        submap: u32,
        /// Match score.
        score: f32,
    },
    /// A fusion filter update (UKF / AUKF motion models).
    Filter {
        /// Measurement time, ns.
        time_ns: i64,
        /// `odometry` or `pose`.
        sensor: String,
        /// Innovation.
        innovation: Vec<f64>,
        /// Normalised innovation squared.
        nis: f64,
        /// The gate's χ² bound, if gating is on.
        nis_bound: Option<f64>,
        /// The gate fired.
        gated: bool,
        /// On the update that flagged a wheel slip, how many odometry
        /// readings the filter took back and re-ran as rejected; else 0.
        rewound: u32,
        /// diag Q (rates per second).
        q_diag: Vec<f64>,
        /// diag R.
        r_diag: Vec<f64>,
        /// diag P.
        p_diag: Vec<f64>,
    },
    /// Progress through the log.
    Progress {
        /// Percent of the log consumed, when known.
        percent: Option<f64>,
        /// Log time reached, s.
        log_time_s: f64,
        /// Scans processed.
        scans: u64,
        /// Log time / wall time.
        realtime_factor: f64,
        /// How late the scans are stamped, s, as estimated so far.
        scan_latency_s: Option<f64>,
    },
    /// The snapshot sent on connect (or after falling behind) is complete.
    SnapshotEnd,
    /// Loop closures found earlier, (node, submap, score) each: a snapshot
    /// sends them in a few of these rather than one frame apiece (a
    /// browser pays per message).
    LoopClosures(Vec<(u32, u32, f32)>),
    /// The latest scan's matched points, sent at most [`SCAN_INTERVAL_MS`]
    /// apart (a live picture, not a record) and as the last scan in a
    /// snapshot.
    Scan {
        /// Scan time, ns.
        time_ns: i64,
        /// Global pose of the scan (as in its [`Frame::Pose`]).
        pose: Pose,
        /// Points in the scan's frame at `pose`, centimetres.
        points: Vec<(i16, i16)>,
    },
    /// In a snapshot, the diagnostics of the run so far — what its
    /// [`Frame::Pose`]s and [`Frame::Filter`]s said — so that a viewer who
    /// joins late, or opens a finished session, can plot them. Each series
    /// is a [`Thinned`] of at most [`MAX_HISTORY`] entries and
    /// sent in frames of at most [`HISTORY_PER_FRAME`] entries of each.
    History {
        /// One entry per matched scan.
        scans: Vec<ScanRecord>,
        /// One entry per filter update.
        filter: Vec<FilterRecord>,
        /// The filter updates that flagged a wheel slip (`rewound` > 0),
        /// kept apart so that thinning `filter` never drops one.
        slips: Vec<FilterRecord>,
    },
}

/// A matched scan's time and diagnostics, in its [`Frame::Pose`] and in a
/// [`Frame::History`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScanRecord {
    /// Scan time, ns.
    pub time_ns: i64,
    /// Wall-clock time the scan was matched, ms since the run's first
    /// matched scan (log time over wall time is the real-time factor).
    pub wall_ms: u32,
    /// Match score.
    pub score: f32,
    /// Points used for matching.
    pub points: u32,
    /// Returns after the range filter.
    pub points_in: u32,
    /// After the fine voxel filter.
    pub points_voxel: u32,
}

/// A filter update in a [`Frame::History`]: the part of its
/// [`Frame::Filter`] a viewer plots.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FilterRecord {
    /// Update time, ns.
    pub time_ns: i64,
    /// An odometry update (else a matched pose).
    pub odometry: bool,
    /// The innovation's first two terms: speed (m/s) and yaw rate (rad/s)
    /// of an odometry update, x and y (m) of a matched pose's.
    pub innovation: [f64; 2],
    /// Normalised innovation squared.
    pub nis: f64,
    /// The χ² bound, if the filter gates.
    pub nis_bound: Option<f64>,
    /// The gate fired.
    pub gated: bool,
    /// Odometry readings taken back as a slip's (see [`Frame::Filter`]).
    pub rewound: u32,
    /// diag R, first term.
    pub r0: f64,
    /// diag Q, first velocity term (index 3).
    pub q_v: f64,
}

impl FilterRecord {
    /// The record of a [`Frame::Filter`]: what a viewer plots of it (the
    /// first two innovation terms, the first R term and Q's first velocity
    /// term); `None` for any other frame.
    pub fn of(frame: &Frame) -> Option<Self> {
        let Frame::Filter {
            time_ns,
            sensor,
            innovation,
            nis,
            nis_bound,
            gated,
            rewound,
            q_diag,
            r_diag,
            ..
        } = frame
        else {
            return None;
        };
        let term = |v: &[f64], i: usize| v.get(i).copied().unwrap_or(0.0);
        Some(Self {
            time_ns: *time_ns,
            odometry: sensor == "odometry",
            innovation: [term(innovation, 0), term(innovation, 1)],
            nis: *nis,
            nis_bound: *nis_bound,
            gated: *gated,
            rewound: *rewound,
            r0: term(r_diag, 0),
            q_v: term(q_diag, 3),
        })
    }
}

/// Most entries of each series a [`Frame::History`] covers.
pub const MAX_HISTORY: usize = 20_000;

/// Most entries of each series in one [`Frame::History`] (≈ 130 kB).
pub const HISTORY_PER_FRAME: usize = 5_000;

/// A series kept to at most `cap` entries, evenly spaced: when it is full
/// every other entry is dropped, and from then on every other new one (the
/// stride doubles), so a long run keeps its whole span at a coarser step.
///
/// ```
/// let mut s = mapwright_protocol::Thinned::new(4);
/// for i in 0..10 {
///     s.push(i);
/// }
/// assert_eq!(&s[..], &[0, 4, 8]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Thinned<T> {
    items: Vec<T>,
    cap: usize,
    stride: usize,
    skipped: usize,
}

impl<T> Thinned<T> {
    /// An empty series of at most `cap` (at least 2) entries.
    pub fn new(cap: usize) -> Self {
        Self {
            items: Vec::new(),
            cap: cap.max(2),
            stride: 1,
            skipped: 0,
        }
    }

    /// Offers the next entry; it is kept if it falls on the stride.
    pub fn push(&mut self, item: T) {
        if self.skipped + 1 < self.stride {
            self.skipped += 1;
            return;
        }
        self.skipped = 0;
        if self.items.len() >= self.cap {
            let mut i = 0;
            self.items.retain(|_| {
                i += 1;
                i % 2 == 1
            });
            self.stride *= 2;
        }
        self.items.push(item);
    }

    /// Empties the series (and resets the stride).
    pub fn clear(&mut self) {
        self.items.clear();
        self.stride = 1;
        self.skipped = 0;
    }
}

/// A [`Thinned`] of [`MAX_HISTORY`] entries.
impl<T> Default for Thinned<T> {
    fn default() -> Self {
        Self::new(MAX_HISTORY)
    }
}

impl<T> std::ops::Deref for Thinned<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.items
    }
}

/// Least time between two [`Frame::Scan`]s of a session, ms.
pub const SCAN_INTERVAL_MS: u64 = 100;

/// Most loop closures a [`Frame::LoopClosures`] carries (≈ 90 kB).
pub const LOOP_CLOSURES_PER_FRAME: usize = 10_000;

/// A frame that cannot be decoded.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DecodeError {
    /// Empty message.
    #[error("empty frame")]
    Empty,
    /// Another encoding version.
    #[error("frame version {0}, this viewer reads version {VERSION}")]
    Version(u8),
    /// Malformed payload.
    #[error("malformed frame: {0}")]
    Malformed(String),
    /// A tile whose cells do not match its size.
    #[error("tile {0}: {1}")]
    Tile(u32, String),
}

/// What a live view sends: `GET /api/sessions/{id}/live?feed=…`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Feed {
    /// Everything: the map and the diagnostics.
    #[default]
    Full,
    /// The diagnostics only — [`Frame::Session`], [`Frame::Pose`],
    /// [`Frame::Filter`], [`Frame::Progress`], [`Frame::History`],
    /// [`Frame::SnapshotEnd`] — for a viewer that plots a run beside another
    /// and draws none of its map (a tenth of the bytes or less).
    Diagnostics,
}

impl Frame {
    /// Whether the frame is part of the diagnostics (see [`Feed`]).
    pub fn is_diagnostics(&self) -> bool {
        match self {
            Frame::Session(_)
            | Frame::Pose { .. }
            | Frame::Filter { .. }
            | Frame::Progress { .. }
            | Frame::SnapshotEnd
            | Frame::History { .. } => true,
            Frame::Submap(_)
            | Frame::Graph { .. }
            | Frame::LoopClosure { .. }
            | Frame::LoopClosures(_)
            | Frame::Scan { .. } => false,
        }
    }
}

/// The postcard variant indices of the frames [`Frame::is_diagnostics`]
/// accepts (a test checks the two agree on every kind).
const DIAGNOSTIC_KINDS: [u8; 6] = [0, 1, 5, 6, 7, 10];

impl Feed {
    /// Whether an encoded frame goes on this feed, read from its kind byte
    /// without decoding it (a tile is large).
    pub fn carries(self, bytes: &[u8]) -> bool {
        match self {
            Feed::Full => true,
            Feed::Diagnostics => bytes
                .get(1)
                .is_some_and(|kind| DIAGNOSTIC_KINDS.contains(kind)),
        }
    }
}

/// Encodes a frame.
pub fn encode(frame: &Frame) -> Vec<u8> {
    let mut out = vec![VERSION];
    // Serialising these types to a Vec cannot fail.
    out.extend(postcard::to_allocvec(frame).unwrap_or_default());
    out
}

/// Decodes a frame.
pub fn decode(bytes: &[u8]) -> Result<Frame, DecodeError> {
    let (&version, payload) = bytes.split_first().ok_or(DecodeError::Empty)?;
    if version != VERSION {
        return Err(DecodeError::Version(version));
    }
    postcard::from_bytes(payload).map_err(|e| DecodeError::Malformed(e.to_string()))
}

/// Deflates cell bytes.
pub fn deflate(cells: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::DeflateEncoder::new(Vec::new(), flate2::Compression::fast());
    // Writing to a Vec cannot fail.
    let _ = e.write_all(cells);
    e.finish().unwrap_or_default()
}

/// The cells of `tile`, given the previous cells of the same submap for a
/// delta. Never inflates past the tile's declared size.
pub fn tile_cells(tile: &Tile, previous: Option<&[u8]>) -> Result<Vec<u8>, DecodeError> {
    let n = tile.width as usize * tile.height as usize;
    if n > MAX_TILE_CELLS {
        return Err(DecodeError::Tile(
            tile.id,
            format!("{n} cells is over the limit"),
        ));
    }
    let (bytes, delta) = match &tile.cells {
        TileCells::Full(b) => (b, false),
        TileCells::Delta(b) => (b, true),
    };
    let mut cells = Vec::with_capacity(n);
    flate2::read::DeflateDecoder::new(&bytes[..])
        .take(n as u64 + 1)
        .read_to_end(&mut cells)
        .map_err(|e| DecodeError::Tile(tile.id, e.to_string()))?;
    if cells.len() != n {
        return Err(DecodeError::Tile(
            tile.id,
            format!("{} cells for {}×{}", cells.len(), tile.width, tile.height),
        ));
    }
    if delta {
        let prev = previous
            .filter(|p| p.len() == n)
            .ok_or_else(|| DecodeError::Tile(tile.id, "a delta without its base".into()))?;
        for (c, p) in cells.iter_mut().zip(prev) {
            *c ^= p;
        }
    }
    Ok(cells)
}

/// The XOR of two equal-length cell arrays, deflated: a delta tile's cells.
pub fn delta(previous: &[u8], cells: &[u8]) -> Vec<u8> {
    let xor: Vec<u8> = previous.iter().zip(cells).map(|(a, b)| a ^ b).collect();
    deflate(&xor)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn tile(cells: TileCells) -> Tile {
        Tile {
            id: 3,
            pose: Pose {
                x: 1.0,
                y: -2.0,
                theta: 0.5,
            },
            local_pose: Pose::default(),
            resolution: 0.05,
            origin: (-10.0, -5.0),
            width: 40,
            height: 30,
            finished: false,
            cells,
        }
    }

    /// One frame of every kind.
    fn every_kind() -> Vec<Frame> {
        let cells: Vec<u8> = (0..1200u32).map(|i| (i % 7) as u8).collect();
        vec![
            Frame::Session(SessionInfo {
                id: "0123456789abcdef".into(),
                name: "n".into(),
                mode: "baseline".into(),
                state: "running".into(),
                error: None,
            }),
            Frame::Pose {
                pose: Pose::default(),
                node: Some(4),
                scan: ScanRecord {
                    time_ns: -5,
                    wall_ms: 70,
                    score: 0.5,
                    points: 200,
                    points_in: 361,
                    points_voxel: 300,
                },
            },
            Frame::Submap(tile(TileCells::Full(deflate(&cells)))),
            Frame::Graph {
                nodes: vec![
                    (1, Pose::default()),
                    (
                        2,
                        Pose {
                            x: 1.0,
                            y: 2.0,
                            theta: 3.0,
                        },
                    ),
                ],
                submaps: vec![Pose::default()],
                is_final: true,
            },
            Frame::LoopClosure {
                node: 1,
                submap: 0,
                score: 0.7,
            },
            Frame::Filter {
                time_ns: 9,
                sensor: "odometry".into(),
                innovation: vec![0.1, -0.2],
                nis: 1.5,
                nis_bound: Some(5.99),
                gated: false,
                rewound: 6,
                q_diag: vec![1.0; 6],
                r_diag: vec![0.1, 0.2],
                p_diag: vec![0.5; 6],
            },
            Frame::Progress {
                percent: Some(50.0),
                log_time_s: 10.0,
                scans: 3,
                realtime_factor: 20.0,
                scan_latency_s: Some(0.06),
            },
            Frame::SnapshotEnd,
            Frame::LoopClosures(vec![(1, 0, 0.7), (9, 2, 0.55)]),
            Frame::Scan {
                time_ns: 11,
                pose: Pose {
                    x: 1.0,
                    y: 2.0,
                    theta: 0.5,
                },
                points: vec![(150, -20), (i16::MIN, i16::MAX)],
            },
            Frame::History {
                scans: vec![ScanRecord {
                    time_ns: 12,
                    wall_ms: 300,
                    score: 0.6,
                    points: 170,
                    points_in: 361,
                    points_voxel: 290,
                }],
                filter: vec![FilterRecord {
                    time_ns: 13,
                    odometry: true,
                    innovation: [0.1, -0.2],
                    nis: 2.5,
                    nis_bound: None,
                    gated: true,
                    rewound: 0,
                    r0: 0.01,
                    q_v: 0.2,
                }],
                slips: vec![FilterRecord {
                    time_ns: 14,
                    odometry: true,
                    innovation: [0.4, 0.3],
                    nis: 30.0,
                    nis_bound: Some(9.21),
                    gated: true,
                    rewound: 8,
                    r0: 0.02,
                    q_v: 0.2,
                }],
            },
        ]
    }

    #[test]
    fn every_frame_kind_round_trips() {
        for f in every_kind() {
            let bytes = encode(&f);
            assert_eq!(bytes[0], VERSION);
            assert_eq!(decode(&bytes).unwrap(), f);
        }
    }

    #[test]
    fn a_filter_record_keeps_what_the_plots_show() {
        let frames = every_kind();
        let records: Vec<FilterRecord> = frames.iter().filter_map(FilterRecord::of).collect();
        assert_eq!(records.len(), 1, "only a Filter frame has a record");
        let r = records[0];
        assert_eq!(
            (r.time_ns, r.odometry, r.gated, r.rewound),
            (9, true, false, 6)
        );
        assert_eq!(
            (r.innovation, r.nis, r.nis_bound),
            ([0.1, -0.2], 1.5, Some(5.99))
        );
        assert_eq!((r.r0, r.q_v), (0.1, 1.0));
        // A short innovation (a one-term measurement) pads with zeros.
        let short = Frame::Filter {
            time_ns: 1,
            sensor: "pose".into(),
            innovation: vec![0.3],
            nis: 0.0,
            nis_bound: None,
            gated: false,
            rewound: 0,
            q_diag: vec![],
            r_diag: vec![],
            p_diag: vec![],
        };
        let r = FilterRecord::of(&short).unwrap();
        assert_eq!(
            (r.odometry, r.innovation, r.r0, r.q_v),
            (false, [0.3, 0.0], 0.0, 0.0)
        );
    }

    #[test]
    fn the_diagnostics_feed_reads_the_kind_byte_as_the_decoder_does() {
        let frames = every_kind();
        assert_eq!(frames.len(), 11, "a new frame kind: list it here");
        let carried = frames
            .iter()
            .filter(|f| Feed::Diagnostics.carries(&encode(f)))
            .count();
        assert_eq!(carried, DIAGNOSTIC_KINDS.len());
        for f in &frames {
            let bytes = encode(f);
            assert_eq!(
                Feed::Diagnostics.carries(&bytes),
                f.is_diagnostics(),
                "{f:?}"
            );
            assert!(Feed::Full.carries(&bytes));
        }
        assert!(!Feed::Diagnostics.carries(&[VERSION]));
    }

    #[test]
    fn a_thinned_series_keeps_its_span_evenly_under_the_cap() {
        for n in [99, 1000, 12_345] {
            let mut s = Thinned::new(100);
            for i in 0..n {
                s.push(i);
                assert!(s.len() <= 100);
            }
            // The start is kept, the end within one stride, the spacing even.
            let step = s[1] - s[0];
            assert_eq!(s[0], 0);
            assert!(n - 1 - s[s.len() - 1] < step, "{n}: ends at {:?}", s.last());
            assert!(s.windows(2).all(|w| w[1] - w[0] == step), "{n}");
            assert!(s.len() > 45, "{n}: {} kept", s.len());
        }
    }

    #[test]
    fn tiles_decode_whole_and_as_deltas() {
        let a: Vec<u8> = (0..1200u32).map(|i| (i % 7) as u8).collect();
        let mut b = a.clone();
        b[17] = 200;
        b[1100] = 9;
        assert_eq!(
            tile_cells(&tile(TileCells::Full(deflate(&a))), None).unwrap(),
            a
        );
        let d = tile(TileCells::Delta(delta(&a, &b)));
        assert_eq!(tile_cells(&d, Some(&a)).unwrap(), b);
        assert!(matches!(tile_cells(&d, None), Err(DecodeError::Tile(3, _))));
    }

    #[test]
    fn bad_frames_are_errors() {
        assert_eq!(decode(&[]), Err(DecodeError::Empty));
        assert_eq!(
            decode(&[VERSION + 1, 0]),
            Err(DecodeError::Version(VERSION + 1))
        );
        assert!(matches!(
            decode(&[VERSION, 200]),
            Err(DecodeError::Malformed(_))
        ));
        // A tile that claims more cells than it carries, or a deflate bomb
        // beyond its declared size.
        let bomb = deflate(&vec![0u8; 10_000]);
        assert!(tile_cells(&tile(TileCells::Full(bomb)), None).is_err());
        let mut huge = tile(TileCells::Full(vec![]));
        huge.width = 1 << 16;
        huge.height = 1 << 16;
        assert!(tile_cells(&huge, None).is_err());
        // Truncations of every frame never panic.
        let f = encode(&Frame::Submap(tile(TileCells::Full(deflate(&[1; 1200])))));
        for n in 0..f.len() {
            let _ = decode(&f[..n]);
        }
    }
}
