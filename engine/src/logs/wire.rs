//! The two wire encodings of ROS messages: ROS 1 serialization (packed,
//! little-endian) and CDR as ROS 2 uses it (aligned, either byte order, with a
//! 4-byte encapsulation header).
//!
//! Readers check every length against the bytes that remain, so a hostile
//! length field yields an error instead of a huge allocation.

/// Where and why a message failed to decode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("at byte {offset} of the message: {message}")]
pub struct WireError {
    /// Offset within the message payload.
    pub offset: usize,
    /// What went wrong.
    pub message: String,
}

/// Reading primitive fields in one wire encoding.
pub trait WireRead {
    /// Reads a `uint8` (also `int8`, reinterpreted by the caller).
    fn u8(&mut self) -> Result<u8, WireError>;
    /// Reads a `uint16`.
    fn u16(&mut self) -> Result<u16, WireError>;
    /// Reads a `uint32`.
    fn u32(&mut self) -> Result<u32, WireError>;
    /// Reads an `int32`.
    fn i32(&mut self) -> Result<i32, WireError>;
    /// Reads a `float32`.
    fn f32(&mut self) -> Result<f32, WireError>;
    /// Reads a `float64`.
    fn f64(&mut self) -> Result<f64, WireError>;
    /// Reads a `string`.
    fn string(&mut self) -> Result<String, WireError>;
    /// Reads a sequence length whose elements take `elem_size` bytes each,
    /// checked against the bytes left.
    fn seq_len(&mut self, elem_size: usize) -> Result<usize, WireError>;
    /// Reads a `std_msgs/Header`, returning `(stamp_ns, frame_id)`.
    fn header(&mut self) -> Result<(i64, String), WireError>;

    /// Reads a `float32[]`.
    fn f32_seq(&mut self) -> Result<Vec<f32>, WireError> {
        let n = self.seq_len(4)?;
        (0..n).map(|_| self.f32()).collect()
    }
    /// Reads `N` `float64`s (a fixed-size array).
    fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], WireError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64()?;
        }
        Ok(out)
    }
}

/// A cursor over a message payload with bounds-checked takes.
#[derive(Debug)]
struct Cursor<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], WireError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        match end {
            Some(end) => {
                let s = &self.data[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(self.err(format!(
                "needs {n} more bytes, {} left (truncated or wrong message type)",
                self.data.len() - self.pos
            ))),
        }
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], WireError> {
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        Ok(a)
    }

    fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    /// `n` if `n` elements of `elem_size` bytes fit in what is left.
    fn check_fits(&self, n: usize, elem_size: usize) -> Result<usize, WireError> {
        if n.saturating_mul(elem_size) > self.remaining() {
            return Err(self.err(format!(
                "sequence of {n} elements does not fit in the {} bytes left",
                self.remaining()
            )));
        }
        Ok(n)
    }

    fn err(&self, message: String) -> WireError {
        WireError {
            offset: self.pos,
            message,
        }
    }
}

fn string_from(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// ROS 1 serialization: little-endian, no padding, `uint32` length prefixes.
#[derive(Debug)]
pub struct Ros1Reader<'a> {
    cur: Cursor<'a>,
}

impl<'a> Ros1Reader<'a> {
    /// Reads from a ROS 1 message payload.
    pub fn new(data: &'a [u8]) -> Self {
        Self {
            cur: Cursor { data, pos: 0 },
        }
    }
}

impl WireRead for Ros1Reader<'_> {
    fn u8(&mut self) -> Result<u8, WireError> {
        Ok(self.cur.array::<1>()?[0])
    }
    fn u16(&mut self) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.cur.array()?))
    }
    fn u32(&mut self) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.cur.array()?))
    }
    fn i32(&mut self) -> Result<i32, WireError> {
        Ok(i32::from_le_bytes(self.cur.array()?))
    }
    fn f32(&mut self) -> Result<f32, WireError> {
        Ok(f32::from_le_bytes(self.cur.array()?))
    }
    fn f64(&mut self) -> Result<f64, WireError> {
        Ok(f64::from_le_bytes(self.cur.array()?))
    }
    fn string(&mut self) -> Result<String, WireError> {
        let n = self.seq_len(1)?;
        Ok(string_from(self.cur.take(n)?))
    }
    fn seq_len(&mut self, elem_size: usize) -> Result<usize, WireError> {
        let n = self.u32()? as usize;
        self.cur.check_fits(n, elem_size)
    }
    fn header(&mut self) -> Result<(i64, String), WireError> {
        let _seq = self.u32()?;
        let sec = self.u32()?;
        let nsec = self.u32()?;
        let frame = self.string()?;
        Ok((i64::from(sec) * 1_000_000_000 + i64::from(nsec), frame))
    }
}

/// CDR (XCDR1) as ROS 2 writes it: a 4-byte encapsulation header giving the
/// byte order, then fields aligned to their size relative to the data start.
#[derive(Debug)]
pub struct CdrReader<'a> {
    cur: Cursor<'a>,
    little_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Reads the encapsulation header of a CDR payload.
    pub fn new(data: &'a [u8]) -> Result<Self, WireError> {
        let mut cur = Cursor { data, pos: 0 };
        let head: [u8; 4] = cur.array()?;
        let little_endian = match (head[0], head[1]) {
            (0, 1) => true,
            (0, 0) => false,
            (a, b) => {
                return Err(WireError {
                    offset: 0,
                    message: format!(
                        "unsupported CDR encapsulation {a:#04x} {b:#04x} (plain CDR expected)"
                    ),
                });
            }
        };
        // Alignment is relative to the end of the encapsulation header.
        Ok(Self {
            cur: Cursor {
                data: &data[4..],
                pos: 0,
            },
            little_endian,
        })
    }

    fn align(&mut self, n: usize) -> Result<(), WireError> {
        let pad = (n - self.cur.pos % n) % n;
        self.cur.take(pad).map(|_| ())
    }

    fn word<const N: usize>(&mut self) -> Result<[u8; N], WireError> {
        self.align(N)?;
        let mut a = self.cur.array::<N>()?;
        if !self.little_endian {
            a.reverse();
        }
        Ok(a)
    }
}

impl WireRead for CdrReader<'_> {
    fn u8(&mut self) -> Result<u8, WireError> {
        Ok(self.word::<1>()?[0])
    }
    fn u16(&mut self) -> Result<u16, WireError> {
        Ok(u16::from_le_bytes(self.word()?))
    }
    fn u32(&mut self) -> Result<u32, WireError> {
        Ok(u32::from_le_bytes(self.word()?))
    }
    fn i32(&mut self) -> Result<i32, WireError> {
        Ok(i32::from_le_bytes(self.word()?))
    }
    fn f32(&mut self) -> Result<f32, WireError> {
        Ok(f32::from_le_bytes(self.word()?))
    }
    fn f64(&mut self) -> Result<f64, WireError> {
        Ok(f64::from_le_bytes(self.word()?))
    }
    fn string(&mut self) -> Result<String, WireError> {
        // The length counts the terminating NUL.
        let n = self.seq_len(1)?;
        let bytes = self.cur.take(n)?;
        let bytes = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        Ok(string_from(bytes))
    }
    fn seq_len(&mut self, elem_size: usize) -> Result<usize, WireError> {
        let n = self.u32()? as usize;
        self.cur.check_fits(n, elem_size)
    }
    fn header(&mut self) -> Result<(i64, String), WireError> {
        let sec = self.i32()?;
        let nsec = self.u32()?;
        let frame = self.string()?;
        Ok((i64::from(sec) * 1_000_000_000 + i64::from(nsec), frame))
    }
}

/// Writes little-endian CDR with the encapsulation header, as ROS 2 does.
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// Starts a payload with the CDR_LE encapsulation header.
    pub fn new() -> Self {
        Self {
            buf: vec![0, 1, 0, 0],
        }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - 4;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// Writes a `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// Writes a `uint16`.
    pub fn u16(&mut self, v: u16) {
        self.align(2);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes an `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `float32`.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Writes a `string` (length with NUL, bytes, NUL).
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// Writes a `float32[]`.
    pub fn f32_seq(&mut self, v: &[f32]) {
        self.u32(v.len() as u32);
        for &x in v {
            self.f32(x);
        }
    }
    /// Writes a `std_msgs/Header`.
    pub fn header(&mut self, stamp_ns: i64, frame_id: &str) {
        let sec = stamp_ns.div_euclid(1_000_000_000);
        let nsec = stamp_ns.rem_euclid(1_000_000_000);
        self.i32(sec as i32);
        self.u32(nsec as u32);
        self.string(frame_id);
    }
    /// The finished payload.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_round_trips_with_alignment() {
        let mut w = CdrWriter::new();
        w.header(1_500_000_000_123, "laser");
        w.f64(2.5);
        w.f32_seq(&[1.0, 2.0]);
        w.string("");
        let bytes = w.finish();
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(
            r.header().unwrap(),
            (1_500_000_000_123, "laser".to_string())
        );
        assert_eq!(r.f64().unwrap(), 2.5);
        assert_eq!(r.f32_seq().unwrap(), vec![1.0, 2.0]);
        assert_eq!(r.string().unwrap(), "");
        assert!(r.u32().is_err());
    }

    #[test]
    fn hostile_sequence_length_is_an_error_not_an_allocation() {
        let mut w = CdrWriter::new();
        w.u32(u32::MAX);
        let bytes = w.finish();
        let mut r = CdrReader::new(&bytes).unwrap();
        let err = r.f32_seq().unwrap_err();
        assert!(err.message.contains("does not fit"), "{err}");
        let mut r1 = Ros1Reader::new(&[0xff, 0xff, 0xff, 0x7f, 1, 2]);
        assert!(r1.string().is_err());
    }

    #[test]
    fn big_endian_cdr_reads() {
        let bytes = [0u8, 0, 0, 0, 0, 0, 0, 7];
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u32().unwrap(), 7);
        assert!(CdrReader::new(&[0, 7, 0, 0]).is_err());
    }
}
