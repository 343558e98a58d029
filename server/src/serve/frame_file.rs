//! Frames stored in one file, each as a u32 little-endian length and its
//! bytes: a finished run's live-view snapshot, a robot's ingest stream.

/// Appends one frame.
pub fn append(out: &mut Vec<u8>, frame: &[u8]) {
    out.extend_from_slice(&(frame.len() as u32).to_le_bytes());
    out.extend_from_slice(frame);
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
}
