//! Just enough little-endian CDR (XCDR1, as ROS 2's rmw implementations send it) to hand-encode
//! and check standard messages in tests and the sample tool. The message types themselves live
//! in `liayn_msgs`.
//!
//! A payload starts with the 4-byte encapsulation header `00 01 00 00` (CDR_LE, no options).
//! Primitives are aligned to their size, counted from the end of that header; a string is a
//! `u32` length including the trailing NUL, the bytes, then the NUL; a sequence is a `u32`
//! count then its elements.

/// The encapsulation header of a little-endian plain-CDR payload.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Builds a CDR payload.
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
    /// Starts a payload with the little-endian encapsulation header.
    pub fn new() -> Self {
        CdrWriter {
            buf: CDR_LE_HEADER.to_vec(),
        }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - CDR_LE_HEADER.len();
        let pad = (n - pos % n) % n;
        self.buf.extend(std::iter::repeat_n(0u8, pad));
    }

    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.u8(v as u8)
    }
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }
    pub fn strings(&mut self, v: &[&str]) -> &mut Self {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s);
        }
        self
    }
    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        self.u32(v.len() as u32);
        for x in v {
            self.f64(*x);
        }
        self
    }
    /// `builtin_interfaces/msg/Time`.
    pub fn time(&mut self, ns_since_epoch: u64) -> &mut Self {
        self.i32((ns_since_epoch / 1_000_000_000) as i32)
            .u32((ns_since_epoch % 1_000_000_000) as u32)
    }
    /// `std_msgs/msg/Header`.
    pub fn header(&mut self, stamp_ns: u64, frame_id: &str) -> &mut Self {
        self.time(stamp_ns).string(frame_id)
    }

    /// The finished payload.
    pub fn finish(&self) -> Vec<u8> {
        self.buf.clone()
    }
}

/// Why a payload could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    #[error("CDR payload ends at byte {at}, needed {needed} more")]
    Short { at: usize, needed: usize },
    #[error("CDR encapsulation header {found:02x?} is not little-endian plain CDR (00 01 00 00)")]
    Header { found: Vec<u8> },
    #[error("CDR string at byte {at} is not NUL-terminated UTF-8")]
    BadString { at: usize },
}

/// Reads a CDR payload written as [`CdrWriter`] writes it.
#[derive(Debug, Clone)]
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header.
    pub fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        match buf.get(..4) {
            Some(h) if h[..2] == CDR_LE_HEADER[..2] => Ok(CdrReader { buf, pos: 4 }),
            Some(h) => Err(CdrError::Header { found: h.to_vec() }),
            None => Err(CdrError::Short {
                at: 0,
                needed: 4 - buf.len(),
            }),
        }
    }

    fn take(&mut self, align: usize, n: usize) -> Result<&'a [u8], CdrError> {
        let rel = self.pos - 4;
        self.pos += (align - rel % align) % align;
        let end = self.pos + n;
        let out = self.buf.get(self.pos..end).ok_or(CdrError::Short {
            at: self.pos,
            needed: end.saturating_sub(self.buf.len()),
        })?;
        self.pos = end;
        Ok(out)
    }

    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1, 1)?[0])
    }
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        let b = self.take(4, 4)?;
        Ok(i32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        let b = self.take(4, 4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        let b = self.take(8, 8)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }
    pub fn string(&mut self) -> Result<String, CdrError> {
        let len = self.u32()? as usize;
        let at = self.pos;
        let bytes = self.take(1, len)?;
        match bytes.split_last() {
            Some((0, text)) => std::str::from_utf8(text)
                .map(str::to_string)
                .map_err(|_| CdrError::BadString { at }),
            _ => Err(CdrError::BadString { at }),
        }
    }
    pub fn strings(&mut self) -> Result<Vec<String>, CdrError> {
        let n = self.u32()?;
        (0..n).map(|_| self.string()).collect()
    }
    pub fn f64s(&mut self) -> Result<Vec<f64>, CdrError> {
        let n = self.u32()? as usize;
        // bound the allocation by what the payload can hold
        let mut v = Vec::with_capacity(n.min(self.buf.len() / 8));
        for _ in 0..n {
            v.push(self.f64()?);
        }
        Ok(v)
    }
    /// `builtin_interfaces/msg/Time` as nanoseconds since the epoch.
    pub fn time(&mut self) -> Result<i64, CdrError> {
        let sec = self.i32()? as i64;
        let nsec = self.u32()? as i64;
        Ok(sec * 1_000_000_000 + nsec)
    }
    /// Bytes not yet read.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn string_msg_bytes() {
        // std_msgs/msg/String "hi": header, length 3, 'h' 'i' NUL
        assert_eq!(
            CdrWriter::new().string("hi").finish(),
            [0, 1, 0, 0, 3, 0, 0, 0, b'h', b'i', 0]
        );
    }

    #[test]
    fn alignment_is_from_after_the_header_and_round_trips() {
        let mut w = CdrWriter::new();
        w.header(1_700_000_000_123_456_789, "base")
            .strings(&["a", "bc"])
            .f64s(&[1.5, -2.0]);
        let b = w.finish();
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.time().unwrap(), 1_700_000_000_123_456_789);
        assert_eq!(r.string().unwrap(), "base");
        assert_eq!(r.strings().unwrap(), ["a", "bc"]);
        assert_eq!(r.f64s().unwrap(), [1.5, -2.0]);
        assert_eq!(r.remaining(), 0);
        // "base" ends at offset 4+4+4+5 = 17 past the header; the count is aligned to 20.
        assert_eq!(&b[4 + 17..4 + 20], &[0, 0, 0]);
    }

    #[test]
    fn bad_payloads() {
        assert!(matches!(
            CdrReader::new(&[0, 1]),
            Err(CdrError::Short { .. })
        ));
        assert!(matches!(
            CdrReader::new(&[0, 0, 0, 0]),
            Err(CdrError::Header { .. })
        ));
        let mut r = CdrReader::new(&[0, 1, 0, 0, 9, 0, 0, 0, b'x']).unwrap();
        assert!(matches!(r.string(), Err(CdrError::Short { .. })));
    }
}
