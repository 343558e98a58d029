//! Helpers shared by the engine's integration tests.
#![allow(dead_code, missing_docs)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use mapwright_engine::logs::{self, LogReader, Message, MessageData};

/// `../shared/data/<rel>` beside the repository.
pub fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data")
        .join(rel)
}

pub fn open(rel: &str) -> Box<dyn LogReader> {
    let path = data(rel);
    let f = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    logs::open(f).expect("opens")
}

pub fn read_all(reader: &mut dyn LogReader) -> Vec<Message> {
    let mut out = Vec::new();
    while let Some(m) = reader.next_message().expect("reads") {
        out.push(m);
    }
    out
}

/// The scans' ranges in file order.
pub fn scan_ranges(msgs: &[Message]) -> Vec<Vec<f32>> {
    msgs.iter()
        .filter_map(|m| match &m.data {
            MessageData::Scan(s) => Some(s.ranges.clone()),
            _ => None,
        })
        .collect()
}
