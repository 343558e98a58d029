//! Shared bodies of the fuzz targets: read a log to its end or first error.

/// Lets the one known panic through: the `mcap` crate's (0.26) count of an
/// uncompressed chunk's bytes underflows when its records run past it. The
/// reader catches it as an error (engine/tests/corrupt.rs keeps an input),
/// but libfuzzer-sys's panic hook aborts on every panic, which would end
/// each run at the first such input; every other panic still aborts.
fn tolerate_known_upstream_panic() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let abort = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let known = info
                .location()
                .is_some_and(|l| l.file().contains("mcap-0.26.0/src/sans_io/linear_reader.rs"));
            if !known {
                abort(info);
            }
        }));
    });
}

/// Prefixes `magic` (so the fuzzer spends its time inside one reader) and
/// reads every message; any outcome but a panic is fine.
pub fn read_with_magic(magic: &[u8], data: &[u8]) {
    tolerate_known_upstream_panic();
    let input = if data.starts_with(magic) { data.to_vec() } else { [magic, data].concat() };
    if let Ok(mut reader) = mapwright_engine::logs::open(&input[..]) {
        for _ in 0..100_000 {
            match reader.next_message() {
                Ok(Some(_)) => {}
                Ok(None) | Err(_) => break,
            }
        }
    }
}

/// Splits `data` into ingest frames, each a u16 little-endian length and
/// that many bytes (a last short frame takes what is left), and reads them
/// as a robot's WebSocket stream; any outcome but a panic is fine.
pub fn read_ingest_frames(data: &[u8]) {
    let mut frames: Vec<std::io::Result<Vec<u8>>> = Vec::new();
    let mut rest = data;
    while rest.len() >= 2 {
        let n = (u16::from_le_bytes([rest[0], rest[1]]) as usize).min(rest.len() - 2);
        frames.push(Ok(rest[2..2 + n].to_vec()));
        rest = &rest[2 + n..];
    }
    let mut reader = mapwright_engine::logs::ingest::IngestReader::new(frames.into_iter());
    while let Ok(Some(_)) = mapwright_engine::logs::LogReader::next_message(&mut reader) {}
}
