//! Shared bodies of the fuzz targets: read a log to its end or first error.

/// Prefixes `magic` (so the fuzzer spends its time inside one reader) and
/// reads every message; any outcome but a panic is fine.
pub fn read_with_magic(magic: &[u8], data: &[u8]) {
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
