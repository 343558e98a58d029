//! Frames stored in one file, each as a u32 little-endian length and its
//! bytes: a finished run's live-view snapshot, a robot's ingest stream.

/// Appends one frame.
pub fn append(out: &mut Vec<u8>, frame: &[u8]) {
    out.extend_from_slice(&(frame.len() as u32).to_le_bytes());
    out.extend_from_slice(frame);
}

/// The first byte of a file's first frame (a live-view snapshot's
/// protocol version), reading only that far; None for a missing, empty or
/// cut file.
pub fn first_byte(path: &std::path::Path) -> Option<u8> {
    use std::io::Read;
    let mut head = [0u8; 5];
    std::fs::File::open(path).ok()?.read_exact(&mut head).ok()?;
    let n = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
    (n > 0).then_some(head[4])
}

/// The frames of a file; stops at the first damaged record (a file cut
/// short by a crash keeps its whole frames).
pub fn frames(bytes: &[u8]) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    let mut rest = bytes;
    while rest.len() >= 4 {
        let n = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
        let Some(frame) = rest.get(4..4 + n) else {
            break;
        };
        out.push(frame.to_vec());
        rest = &rest[4 + n..];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_a_cut_file_keeps_its_whole_frames() {
        let mut f = Vec::new();
        append(&mut f, b"abc");
        append(&mut f, b"");
        append(&mut f, b"defgh");
        assert_eq!(frames(&f), vec![b"abc".to_vec(), vec![], b"defgh".to_vec()]);
        assert_eq!(frames(&f[..f.len() - 1]), vec![b"abc".to_vec(), vec![]]);
    }

    #[test]
    fn the_first_byte_is_read_from_the_head_only() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f");
        assert_eq!(first_byte(&path), None);
        let mut f = Vec::new();
        append(&mut f, b"");
        append(&mut f, b"xyz");
        std::fs::write(&path, &f).unwrap();
        assert_eq!(first_byte(&path), None, "an empty first frame");
        let mut f = Vec::new();
        append(&mut f, b"xyz");
        std::fs::write(&path, &f).unwrap();
        assert_eq!(first_byte(&path), Some(b'x'));
    }
}
