//! Damaged input: truncation at many offsets, flipped bytes and absurd
//! length fields must give a clean error (or, where the damage happens to
//! leave a valid log, a clean read) — never a panic or a runaway allocation.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use std::io::Read;
use std::panic::{AssertUnwindSafe, catch_unwind};

use mapwright_engine::logs::{self, LogError};

fn bytes(rel: &str) -> Vec<u8> {
    let mut raw = std::fs::read(common::data(rel)).unwrap();
    if raw.starts_with(&[0x1f, 0x8b]) {
        let mut out = Vec::new();
        flate2::read::MultiGzDecoder::new(&raw[..])
            .read_to_end(&mut out)
            .unwrap();
        raw = out;
    }
    raw
}

/// Reads everything; `Ok(n)` messages or the first error. Panics are caught
/// and reported with `what`.
fn read(data: &[u8], what: &str) -> Result<usize, LogError> {
    let r = catch_unwind(AssertUnwindSafe(|| {
        let mut reader = logs::open(data)?;
        let mut n = 0;
        while reader.next_message()?.is_some() {
            n += 1;
        }
        Ok(n)
    }));
    r.unwrap_or_else(|_| panic!("reader panicked on {what}"))
}

/// A small deterministic generator (tests must be reproducible).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
}

fn truncations(rel: &str, must_fail: bool) {
    let data = bytes(rel);
    let full = read(&data, rel).expect("the intact file reads");
    let steps = 97;
    for i in 1..steps {
        let cut = data.len() * i / steps + i; // not aligned to anything
        let cut = cut.min(data.len() - 1);
        match read(&data[..cut], &format!("{rel} cut at {cut}")) {
            Err(e) => {
                let msg = e.to_string();
                assert!(!msg.is_empty());
            }
            Ok(n) => {
                assert!(
                    !must_fail,
                    "{rel} cut at {cut} of {} read cleanly ({n} of {full} messages)",
                    data.len()
                );
                assert!(n <= full);
            }
        }
    }
}

fn flips(rel: &str, seed: u64) {
    let data = bytes(rel);
    let mut rng = Lcg(seed);
    for _ in 0..150 {
        let mut d = data.clone();
        for _ in 0..4 {
            let at = rng.next() as usize % d.len();
            d[at] ^= 1 << (rng.next() % 8);
        }
        let _ = read(&d, &format!("{rel} with flipped bytes (seed {seed})"));
    }
}

#[test]
fn truncated_mcap_is_an_error() {
    truncations("ros2-mcap-ccny-demo/demo.mcap", true);
}

#[test]
fn truncated_ros1_bag_is_an_error() {
    truncations("ros1-ccny-laser-scan-matcher-demo/demo.bag", true);
    truncations("ros1-robot-localization-husky/test1.bag", true);
}

#[test]
fn truncated_carmen_never_panics() {
    // A CARMEN log cut at a line end is a shorter valid log.
    let data = bytes("mit-csail/mit-csail.clf.gz");
    let excerpt = &data[..data.len() / 8];
    for cut in (1..excerpt.len()).step_by(excerpt.len() / 211) {
        let _ = read(&excerpt[..cut], "mit-csail excerpt");
    }
}

#[test]
fn flipped_bytes_never_panic() {
    flips("ros2-mcap-ccny-demo/demo.mcap", 1);
    flips("ros1-ccny-laser-scan-matcher-demo/demo.bag", 2);
    flips("ros1-robot-localization-husky/test1.bag", 3);
}

#[test]
fn flipped_bytes_in_carmen_never_panic() {
    let data = bytes("aces/aces.clf.gz");
    let excerpt = data[..200_000].to_vec();
    let mut rng = Lcg(4);
    for _ in 0..100 {
        let mut d = excerpt.clone();
        let at = rng.next() as usize % d.len();
        d[at] = (rng.next() % 256) as u8;
        let _ = read(&d, "aces excerpt with a changed byte");
    }
}

#[test]
fn absurd_length_fields_are_rejected() {
    // ROS 1 bag: the first record's header length right after the magic line.
    let mut bag = bytes("ros1-ccny-laser-scan-matcher-demo/demo.bag");
    bag[13..17].copy_from_slice(&0xffff_fff0u32.to_le_bytes());
    let err = read(&bag, "bag with absurd header length")
        .unwrap_err()
        .to_string();
    assert!(err.contains("over the") && err.contains("byte 13"), "{err}");

    // MCAP: the header record's u64 length after the 8-byte magic and opcode.
    let mut mcap = bytes("ros2-mcap-ccny-demo/demo.mcap");
    mcap[9..17].copy_from_slice(&(u64::MAX / 2).to_le_bytes());
    let err = read(&mcap, "mcap with absurd record length")
        .unwrap_err()
        .to_string();
    assert!(err.contains("MCAP"), "{err}");

    // CARMEN: a scan claiming a billion readings.
    let log = b"FLASER 1000000000 1.0 2.0 0 0 0 0 0 0 1.0 host 0\n";
    let err = read(log, "carmen absurd count").unwrap_err().to_string();
    assert!(err.contains("line 1"), "{err}");
}

#[test]
fn not_a_log_is_named_as_such() {
    let err = read(b"\x7fELF\x02\x01\x01", "elf").unwrap_err().to_string();
    assert!(
        err.contains("not a supported log") && err.contains("7f 45 4c 46"),
        "{err}"
    );
    assert!(matches!(read(b"", "empty"), Err(LogError::Empty)));
    // gzip of garbage
    let err = read(&[0x1f, 0x8b, 8, 0, 0, 0, 0, 0, 0, 3, 1, 2, 3], "bad gzip").unwrap_err();
    assert!(!err.to_string().is_empty());
}

/// Reads a fuzzer's finding kept in tests/fixtures; its error.
fn read_fuzz_finding(name: &str) -> LogError {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    let data = std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    read(&data, name).unwrap_err()
}

#[test]
fn fuzz_finding_huge_mcap_chunk_is_rejected_without_allocating_it() {
    // A demo.mcap excerpt whose chunk header the fuzzer set to claim
    // 0x06ff_ffff_ffff_ffff bytes; it used to exhaust memory.
    let err = read_fuzz_finding("fuzz-mcap-oom-huge-chunk.mcap").to_string();
    assert!(err.contains("MCAP"), "{err}");
}

#[test]
fn fuzz_finding_huge_schema_name_is_rejected_without_allocating_it() {
    // A Schema record whose name length the fuzzer set to ~4 GB; the mcap
    // crate's record parser allocated it up front and aborted the process.
    let err = read_fuzz_finding("fuzz-mcap-oom-schema-name.mcap").to_string();
    assert!(
        err.contains("schema record") || err.contains("MCAP"),
        "{err}"
    );
}

#[test]
fn fuzz_finding_mcap_chunk_underflow_is_an_error_not_a_panic() {
    // demo.mcap's head as the fuzzer left it: an uncompressed chunk whose
    // records run past its stated size, where the mcap crate's remaining
    // count underflows (a panic in builds with overflow checks).
    let err = read_fuzz_finding("fuzz-mcap-panic-chunk-underflow.mcap").to_string();
    assert!(err.contains("could not read past"), "{err}");
}
