//! A bounded parser for the MCAP records the reader needs.
//!
//! The reader parses record bodies itself rather than through `mcap::parse_record`, so that
//! every length read from the file is checked against the bytes actually present before
//! anything is allocated: a corrupt string length yields an error, not a 4 GiB reservation.
//! Layouts follow the MCAP specification (all integers little-endian; a string is a `u32`
//! byte length then UTF-8; a map is a `u32` byte length then its entries).

use std::collections::BTreeMap;

pub(crate) use mcap::records::op;

/// The 8 magic bytes at both ends of an MCAP file.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// opcode (1) + length (8).
pub(crate) const RECORD_PREFIX: u64 = 9;
/// A footer record: prefix + summary start (8) + summary offset start (8) + CRC (4).
pub(crate) const FOOTER_RECORD: u64 = RECORD_PREFIX + 20;
/// Fixed part of a chunk header before its compression string, and the compressed size after.
pub(crate) const CHUNK_FIXED: u64 = 8 + 8 + 8 + 4 + 4 + 8;

/// Names an opcode for messages.
pub(crate) fn op_name(opcode: u8) -> String {
    let name = match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        _ => return format!("opcode 0x{opcode:02x}"),
    };
    name.to_string()
}

/// Reads little-endian fields from a record body, never past its end.
pub(crate) struct Cursor<'a> {
    buf: &'a [u8],
    pos: usize,
    what: &'static str,
}

impl<'a> Cursor<'a> {
    pub(crate) fn new(buf: &'a [u8], what: &'static str) -> Self {
        Cursor { buf, pos: 0, what }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| {
                format!(
                    "{} record of {} bytes is too short: a field at byte {} needs {} bytes",
                    self.what,
                    self.buf.len(),
                    self.pos,
                    n
                )
            })?;
        let out = &self.buf[self.pos..end];
        self.pos = end;
        Ok(out)
    }

    pub(crate) fn u16(&mut self) -> Result<u16, String> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }
    pub(crate) fn u32(&mut self) -> Result<u32, String> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    pub(crate) fn u64(&mut self) -> Result<u64, String> {
        let mut a = [0u8; 8];
        a.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(a))
    }
    pub(crate) fn bytes_u32(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    pub(crate) fn string(&mut self) -> Result<String, String> {
        let what = self.what;
        let b = self.bytes_u32()?;
        String::from_utf8(b.to_vec())
            .map_err(|_| format!("{what} record holds a string that is not UTF-8"))
    }
    pub(crate) fn string_map(&mut self) -> Result<BTreeMap<String, String>, String> {
        let body = self.bytes_u32()?;
        let mut inner = Cursor::new(body, self.what);
        let mut map = BTreeMap::new();
        while inner.pos < body.len() {
            let k = inner.string()?;
            let v = inner.string()?;
            map.insert(k, v);
        }
        Ok(map)
    }
    pub(crate) fn rest(&mut self) -> &'a [u8] {
        let out = &self.buf[self.pos..];
        self.pos = self.buf.len();
        out
    }
}

pub(crate) struct Header {
    pub profile: String,
    pub library: String,
}

pub(crate) fn header(body: &[u8]) -> Result<Header, String> {
    let mut c = Cursor::new(body, "header");
    Ok(Header {
        profile: c.string()?,
        library: c.string()?,
    })
}

pub(crate) struct Footer {
    pub summary_start: u64,
    #[allow(dead_code)]
    pub summary_offset_start: u64,
    pub summary_crc: u32,
}

pub(crate) fn footer(body: &[u8]) -> Result<Footer, String> {
    let mut c = Cursor::new(body, "footer");
    Ok(Footer {
        summary_start: c.u64()?,
        summary_offset_start: c.u64()?,
        summary_crc: c.u32()?,
    })
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct SchemaRecord {
    pub id: u16,
    pub name: String,
    pub encoding: String,
    pub data: Vec<u8>,
}

pub(crate) fn schema(body: &[u8]) -> Result<SchemaRecord, String> {
    let mut c = Cursor::new(body, "schema");
    Ok(SchemaRecord {
        id: c.u16()?,
        name: c.string()?,
        encoding: c.string()?,
        data: c.bytes_u32()?.to_vec(),
    })
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct ChannelRecord {
    pub id: u16,
    pub schema_id: u16,
    pub topic: String,
    pub message_encoding: String,
    pub metadata: BTreeMap<String, String>,
}

pub(crate) fn channel(body: &[u8]) -> Result<ChannelRecord, String> {
    let mut c = Cursor::new(body, "channel");
    Ok(ChannelRecord {
        id: c.u16()?,
        schema_id: c.u16()?,
        topic: c.string()?,
        message_encoding: c.string()?,
        metadata: c.string_map()?,
    })
}

pub(crate) struct MessageRecord<'a> {
    pub channel_id: u16,
    pub sequence: u32,
    pub log_time: u64,
    pub publish_time: u64,
    pub data: &'a [u8],
}

pub(crate) fn message(body: &[u8]) -> Result<MessageRecord<'_>, String> {
    let mut c = Cursor::new(body, "message");
    Ok(MessageRecord {
        channel_id: c.u16()?,
        sequence: c.u32()?,
        log_time: c.u64()?,
        publish_time: c.u64()?,
        data: c.rest(),
    })
}

#[derive(Debug, Clone)]
pub(crate) struct ChunkHeader {
    pub message_start_time: u64,
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: String,
    pub compressed_size: u64,
    /// bytes from the start of the body to the compressed data
    pub header_len: u64,
}

/// Parses the header at the start of a chunk body (the compressed data need not be present).
pub(crate) fn chunk_header(body_start: &[u8]) -> Result<ChunkHeader, String> {
    let mut c = Cursor::new(body_start, "chunk");
    let message_start_time = c.u64()?;
    let _message_end_time = c.u64()?;
    let uncompressed_size = c.u64()?;
    let uncompressed_crc = c.u32()?;
    let compression = c.string()?;
    let compressed_size = c.u64()?;
    Ok(ChunkHeader {
        message_start_time,
        uncompressed_size,
        uncompressed_crc,
        compression,
        compressed_size,
        header_len: c.pos as u64,
    })
}

pub(crate) struct Statistics {
    pub message_count: u64,
    pub chunk_count: u32,
    pub message_start_time: u64,
    pub message_end_time: u64,
    pub channel_message_counts: BTreeMap<u16, u64>,
}

pub(crate) fn statistics(body: &[u8]) -> Result<Statistics, String> {
    let mut c = Cursor::new(body, "statistics");
    let message_count = c.u64()?;
    let _schema_count = c.u16()?;
    let _channel_count = c.u32()?;
    let _attachment_count = c.u32()?;
    let _metadata_count = c.u32()?;
    let chunk_count = c.u32()?;
    let message_start_time = c.u64()?;
    let message_end_time = c.u64()?;
    let map = c.bytes_u32()?;
    let mut m = Cursor::new(map, "statistics");
    let mut channel_message_counts = BTreeMap::new();
    while m.pos < map.len() {
        let id = m.u16()?;
        let n = m.u64()?;
        channel_message_counts.insert(id, n);
    }
    Ok(Statistics {
        message_count,
        chunk_count,
        message_start_time,
        message_end_time,
        channel_message_counts,
    })
}

pub(crate) struct MetadataRecord {
    pub name: String,
    pub metadata: BTreeMap<String, String>,
}

pub(crate) fn metadata(body: &[u8]) -> Result<MetadataRecord, String> {
    let mut c = Cursor::new(body, "metadata");
    Ok(MetadataRecord {
        name: c.string()?,
        metadata: c.string_map()?,
    })
}

/// Walks the records packed in `buf` (a decompressed chunk, or a summary section), calling
/// `f(offset, opcode, body)` for each. Returns a description of the first framing problem.
pub(crate) fn walk(
    buf: &[u8],
    mut f: impl FnMut(usize, u8, &[u8]) -> Result<(), String>,
) -> Result<(), String> {
    let mut pos = 0usize;
    while pos < buf.len() {
        let rest = &buf[pos..];
        if rest.len() < RECORD_PREFIX as usize {
            return Err(format!(
                "{} stray bytes at offset {pos}, too few for a record",
                rest.len()
            ));
        }
        let opcode = rest[0];
        let mut len = [0u8; 8];
        len.copy_from_slice(&rest[1..9]);
        let len = u64::from_le_bytes(len);
        let avail = (rest.len() - 9) as u64;
        if len > avail {
            return Err(format!(
                "{} record at offset {pos} declares {len} bytes but only {avail} remain",
                op_name(opcode)
            ));
        }
        let body = &rest[9..9 + len as usize];
        f(pos, opcode, body)?;
        pos += 9 + len as usize;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lengths_are_bounded() {
        // a channel whose topic string claims 4 GiB
        let mut body = vec![1, 0, 1, 0];
        body.extend_from_slice(&u32::MAX.to_le_bytes());
        body.extend_from_slice(b"/x");
        let e = channel(&body).unwrap_err();
        assert!(e.contains("too short"), "{e}");
        assert!(
            walk(&[5, 255, 255, 255, 255, 255, 255, 255, 255], |_, _, _| Ok(
                ()
            ))
            .is_err()
        );
        assert!(walk(&[5, 0], |_, _, _| Ok(()))
            .unwrap_err()
            .contains("stray"));
    }
}
