//! OMG CDR (XCDR1, "plain CDR") as ROS 2 serialises messages: a 4-byte encapsulation header
//! (`00 00` big endian, `00 01` little endian, two option bytes), then the fields, each
//! primitive aligned to its own size (8 for `float64` / `int64`) relative to the byte after the
//! header; strings are a `uint32` length counting the terminating NUL, the bytes and the NUL;
//! sequences a `uint32` element count and the elements; fixed arrays the elements only.

use super::{Result, RosError};

/// Encapsulation header of little-endian plain CDR (`CDR_LE`).
pub const CDR_LE: [u8; 4] = [0, 1, 0, 0];

/// A CDR reader over one serialised message.
///
/// # Examples
/// ```
/// use trav_pipeline::ros::cdr::CdrReader;
///
/// // CDR_LE, a uint8, then a uint32 aligned to 4 (3 padding bytes), then a string.
/// let bytes = [0, 1, 0, 0, 7, 0, 0, 0, 42, 0, 0, 0, 3, 0, 0, 0, b'h', b'i', 0];
/// let mut r = CdrReader::new(&bytes).unwrap();
/// assert_eq!(r.u8().unwrap(), 7);
/// assert_eq!(r.u32().unwrap(), 42);
/// assert_eq!(r.string().unwrap(), "hi");
/// ```
#[derive(Clone, Debug)]
pub struct CdrReader<'a> {
    body: &'a [u8],
    pos: usize,
    big_endian: bool,
}

impl<'a> CdrReader<'a> {
    /// Reads the encapsulation header of `bytes`.
    ///
    /// # Errors
    /// Fewer than 4 bytes, or an encapsulation other than plain CDR (big or little endian).
    pub fn new(bytes: &'a [u8]) -> Result<Self> {
        let Some((head, body)) = bytes.split_first_chunk::<4>() else {
            return Err(RosError::Cdr(format!(
                "{} bytes: shorter than the 4-byte CDR encapsulation header",
                bytes.len()
            )));
        };
        let big_endian = match (head[0], head[1]) {
            (0, 0) => true,
            (0, 1) => false,
            (a, b) => {
                return Err(RosError::Cdr(format!(
                    "encapsulation {a:#04x} {b:#04x} is not plain CDR (00 00 or 00 01)"
                )));
            }
        };
        Ok(Self {
            body,
            pos: 0,
            big_endian,
        })
    }

    /// Whether the message is big endian.
    pub fn big_endian(&self) -> bool {
        self.big_endian
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.body.len() - self.pos
    }

    fn align(&mut self, n: usize) -> Result<()> {
        let pad = (n - self.pos % n) % n;
        if self.pos + pad > self.body.len() {
            return Err(self.truncated(pad));
        }
        self.pos += pad;
        Ok(())
    }

    fn truncated(&self, want: usize) -> RosError {
        RosError::Cdr(format!(
            "truncated: {want} bytes wanted at offset {} of a {}-byte body",
            self.pos,
            self.body.len()
        ))
    }

    /// The next `n` raw bytes (no alignment).
    ///
    /// # Errors
    /// Fewer than `n` bytes left.
    pub fn bytes(&mut self, n: usize) -> Result<&'a [u8]> {
        if n > self.remaining() {
            return Err(self.truncated(n));
        }
        let s = &self.body[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N]> {
        self.align(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(self.bytes(N)?);
        if self.big_endian {
            a.reverse();
        }
        Ok(a)
    }

    /// A `uint8` (also `byte`, `char`).
    ///
    /// # Errors
    /// The message ends.
    pub fn u8(&mut self) -> Result<u8> {
        Ok(self.bytes(1)?[0])
    }

    /// An `int8`.
    ///
    /// # Errors
    /// The message ends.
    pub fn i8(&mut self) -> Result<i8> {
        Ok(i8::from_le_bytes([self.u8()?]))
    }

    /// A `bool` (any non-zero byte is true).
    ///
    /// # Errors
    /// The message ends.
    pub fn bool(&mut self) -> Result<bool> {
        Ok(self.u8()? != 0)
    }

    /// A `uint32`.
    ///
    /// # Errors
    /// The message ends.
    pub fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    /// An `int32`.
    ///
    /// # Errors
    /// The message ends.
    pub fn i32(&mut self) -> Result<i32> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    /// A `float32`.
    ///
    /// # Errors
    /// The message ends.
    pub fn f32(&mut self) -> Result<f32> {
        Ok(f32::from_le_bytes(self.array()?))
    }

    /// A `float64`.
    ///
    /// # Errors
    /// The message ends.
    pub fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    /// A sequence length, checked against the bytes left at `min_element_bytes` per element,
    /// so that an absurd count is an error before anything is allocated.
    ///
    /// # Errors
    /// The message ends, or the count cannot fit in what is left.
    pub fn sequence_len(&mut self, min_element_bytes: usize) -> Result<usize> {
        let n = self.u32()? as usize;
        if n.saturating_mul(min_element_bytes.max(1)) > self.remaining() {
            return Err(RosError::Cdr(format!(
                "sequence of {n} elements cannot fit in the {} bytes left",
                self.remaining()
            )));
        }
        Ok(n)
    }

    /// A `string`.
    ///
    /// # Errors
    /// The message ends, the length is 0 (no NUL), the NUL is missing or the bytes are not
    /// UTF-8.
    pub fn string(&mut self) -> Result<String> {
        let n = self.sequence_len(1)?;
        if n == 0 {
            // Some writers encode the empty string as length 0.
            return Ok(String::new());
        }
        let raw = self.bytes(n)?;
        let (text, nul) = raw.split_at(n - 1);
        if nul != [0] {
            return Err(RosError::Cdr("string without its terminating NUL".into()));
        }
        String::from_utf8(text.to_vec())
            .map_err(|_| RosError::Cdr("string is not valid UTF-8".into()))
    }

    /// `n` consecutive `float64` (a fixed array).
    ///
    /// # Errors
    /// The message ends.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N]> {
        let mut a = [0.0; N];
        for v in &mut a {
            *v = self.f64()?;
        }
        Ok(a)
    }
}

/// A little-endian CDR writer (what rosbag2 records on x86 and ARM).
///
/// # Examples
/// ```
/// use trav_pipeline::ros::cdr::CdrWriter;
///
/// let mut w = CdrWriter::new();
/// w.u8(7);
/// w.u32(42);
/// w.string("hi");
/// assert_eq!(w.finish(), vec![0, 1, 0, 0, 7, 0, 0, 0, 42, 0, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]);
/// ```
#[derive(Clone, Debug)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty message (the header written).
    pub fn new() -> Self {
        Self {
            buf: CDR_LE.to_vec(),
        }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - 4;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    /// A `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// An `int8`.
    pub fn i8(&mut self, v: i8) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `bool`.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `float32`.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A sequence or string length.
    ///
    /// # Panics
    /// If `n` exceeds `u32::MAX` (no ROS message can hold it).
    pub fn len(&mut self, n: usize) {
        self.u32(u32::try_from(n).expect("a CDR sequence holds at most u32::MAX elements"));
    }

    /// A `string`.
    pub fn string(&mut self, s: &str) {
        self.len(s.len() + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }

    /// A `uint8[]` (`byte[]`) sequence.
    pub fn byte_sequence(&mut self, data: &[u8]) {
        self.len(data.len());
        self.buf.extend_from_slice(data);
    }

    /// The serialised message.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn big_endian_values_and_alignment_after_the_header() {
        // CDR_BE; u8 1; pad to 8; f64 1.5 big endian; u32 2; string "ab".
        let mut b = vec![0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0];
        b.extend_from_slice(&1.5f64.to_be_bytes());
        b.extend_from_slice(&2u32.to_be_bytes());
        b.extend_from_slice(&3u32.to_be_bytes());
        b.extend_from_slice(b"ab\0");
        let mut r = CdrReader::new(&b).unwrap();
        assert!(r.big_endian());
        assert_eq!(r.u8().unwrap(), 1);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.u32().unwrap(), 2);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn truncation_bad_headers_and_absurd_counts_are_errors() {
        assert!(CdrReader::new(&[0, 1]).is_err());
        assert!(CdrReader::new(&[0, 7, 0, 0]).is_err());
        let mut r = CdrReader::new(&[0, 1, 0, 0, 1, 2]).unwrap();
        assert!(r.u32().is_err());
        let mut r = CdrReader::new(&[0, 1, 0, 0, 0xff, 0xff, 0xff, 0x7f, 1]).unwrap();
        let e = r.sequence_len(1).unwrap_err().to_string();
        assert!(e.contains("cannot fit"), "{e}");
        let mut r = CdrReader::new(&[0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b']).unwrap();
        assert!(r.string().is_err(), "no NUL");
    }

    #[test]
    fn writer_and_reader_agree_on_padding() {
        let mut w = CdrWriter::new();
        w.bool(true);
        w.f64(-2.25);
        w.i8(-3);
        w.f32(0.5);
        w.string("");
        w.byte_sequence(&[9, 8]);
        let b = w.finish();
        // 1 + 7 pad + 8 + 1 + 3 pad + 4 + 4 + 1 ("" is length 1: the NUL) + 3 pad + 4 + 2.
        assert_eq!(b.len(), 4 + 38);
        let mut r = CdrReader::new(&b).unwrap();
        assert!(r.bool().unwrap());
        assert_eq!(r.f64().unwrap(), -2.25);
        assert_eq!(r.i8().unwrap(), -3);
        assert_eq!(r.f32().unwrap(), 0.5);
        assert_eq!(r.string().unwrap(), "");
        let n = r.sequence_len(1).unwrap();
        assert_eq!(r.bytes(n).unwrap(), &[9, 8]);
    }
}
