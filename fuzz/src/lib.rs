//! Shared body of the fuzz targets: read a log to its end or first error.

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
