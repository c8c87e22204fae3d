//! Reads rosbag2 MCAP bags: a bag folder through its `metadata.yaml`, or a bare `.mcap`.
//!
//! # How a file is read
//!
//! Opening walks each file's records once, seeking over chunk bodies: that finds every chunk
//! (with its log-time range from the chunk header) and where the data stops. When the file is
//! complete (footer and summary present and consistent) topics and counts come from the summary
//! and no chunk is decompressed at open. When it is not (a killed writer, a cut copy), every
//! complete chunk is decompressed and checked at open instead, and counts come from what is
//! really there.
//!
//! Iteration merges chunks by their start times (as MCAP's indexed readers do): a chunk is
//! decompressed only when the next message to return could come from it, so memory holds the
//! chunks that overlap in time, not the bag. Messages come out in log-time order; equal times
//! keep file order.
//!
//! # Strict and lenient
//!
//! [`ReadMode::Strict`] rejects anything not a complete, consistent bag. [`ReadMode::Lenient`]
//! is for recovery: a truncated file yields its complete chunks and reports the truncation
//! ([`BagReader::truncations`]); a `metadata.yaml` that disagrees with the data, or a folder
//! without one, becomes a warning ([`BagReader::warnings`]) and the data wins. Neither mode
//! accepts data it cannot decode: a non-`ros2` profile, a schema that is not `ros2msg`/`ros2idl`,
//! a channel not in CDR, or a corrupt chunk inside a complete file.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap, HashMap};
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::metadata::{BagMetadata, METADATA_FILE};
use crate::qos::{parse_qos_profiles_text, QosProfile};
use crate::records::{
    self, op, ChannelRecord, ChunkHeader, SchemaRecord, CHUNK_FIXED, FOOTER_RECORD, MAGIC,
    RECORD_PREFIX,
};

/// How much the reader tolerates; see the [module docs](self).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ReadMode {
    /// Only complete, consistent bags.
    #[default]
    Strict,
    /// Recover what is complete from truncated bags; metadata disagreements become warnings.
    Lenient,
}

/// A message type's schema as stored in the bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// `pkg/msg/Type`.
    pub name: String,
    /// `ros2msg` or `ros2idl`.
    pub encoding: String,
    /// The definition text with its dependencies.
    pub text: String,
}

/// One topic of the bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    pub name: String,
    /// `pkg/msg/Type`.
    pub type_name: String,
    /// Always `cdr`.
    pub serialization_format: String,
    pub schema: Arc<Schema>,
    pub offered_qos_profiles: Vec<QosProfile>,
    /// `RIHS01_...`, or empty if the bag does not say.
    pub type_description_hash: String,
    /// Messages on this topic that the reader can return.
    pub message_count: u64,
}

/// Where and why a file ends early.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Truncation {
    pub file: PathBuf,
    /// The first byte that is not part of a complete record.
    pub offset: u64,
    pub file_size: u64,
    pub detail: String,
    /// Complete chunks before `offset`, whose messages are readable.
    pub complete_chunks: usize,
}

impl Truncation {
    /// Bytes after the last complete record (lost, or a partial chunk).
    pub fn lost_bytes(&self) -> u64 {
        self.file_size.saturating_sub(self.offset)
    }
}

/// One message read from a bag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagMessage {
    pub topic: Arc<Topic>,
    /// Receive time, nanoseconds since the epoch.
    pub log_time: u64,
    /// Send time as recorded (rosbag2 writers often set it to the log time).
    pub publish_time: u64,
    pub sequence: u32,
    /// The CDR payload, encapsulation header included.
    pub data: Vec<u8>,
}

impl BagMessage {
    pub fn topic_name(&self) -> &str {
        &self.topic.name
    }
    pub fn type_name(&self) -> &str {
        &self.topic.type_name
    }
    pub fn schema(&self) -> &Schema {
        &self.topic.schema
    }
}

/// Per-file summary for [`BagInfo`](crate::BagInfo).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FileSummary {
    pub path: PathBuf,
    pub size: u64,
    pub profile: String,
    pub library: String,
    pub message_count: u64,
    pub chunk_count: usize,
    /// Log-time range of the file's messages.
    pub time_range: Option<(u64, u64)>,
    /// Whether the file has its summary and footer (it was finished).
    pub complete: bool,
}

// Chunks larger than this (uncompressed) are rejected rather than allocated.
const MAX_CHUNK_BYTES: u64 = 1 << 32;

#[derive(Debug, Clone)]
enum BlockKind {
    Chunk(ChunkHeader),
    /// messages outside chunks, in the byte range [offset, offset + len)
    Loose,
}

#[derive(Debug, Clone)]
struct Block {
    /// start of the chunk record, or of the first loose record
    offset: u64,
    /// chunk: the record body length; loose: the range length
    len: u64,
    start: u64,
    kind: BlockKind,
    /// channels present, from the message indexes, if the file has them
    channels: Option<BTreeSet<u16>>,
}

#[derive(Debug)]
struct FileScan {
    summary: FileSummary,
    /// channel id -> index into the reader's topics
    channels: HashMap<u16, usize>,
    blocks: Vec<Block>,
    counts: BTreeMap<u16, u64>,
    truncation: Option<Truncation>,
    /// the `serialized_metadata` of the file's `rosbag2` metadata record
    rosbag2_metadata: Option<String>,
}

/// Topics by name, built as files are scanned.
#[derive(Default)]
struct TopicTable {
    topics: Vec<Topic>,
    by_name: HashMap<String, usize>,
}

impl TopicTable {
    /// Registers a channel, checking it is a CDR channel with a ros2 schema.
    fn register(
        &mut self,
        path: &Path,
        offset: u64,
        ch: &ChannelRecord,
        schemas: &HashMap<u16, SchemaRecord>,
        warnings: &mut Vec<String>,
    ) -> Result<usize> {
        let schema = match ch.schema_id {
            0 => {
                return Err(Error::UnsupportedSchemaEncoding {
                    path: path.to_path_buf(),
                    topic: ch.topic.clone(),
                    schema: "(none)".into(),
                    encoding: String::new(),
                })
            }
            id => schemas.get(&id).ok_or_else(|| Error::Corrupt {
                path: path.to_path_buf(),
                offset,
                detail: format!(
                    "channel {} (topic {}) refers to schema {id}, which is not defined before it",
                    ch.id, ch.topic
                ),
            })?,
        };
        if schema.encoding != "ros2msg" && schema.encoding != "ros2idl" {
            return Err(Error::UnsupportedSchemaEncoding {
                path: path.to_path_buf(),
                topic: ch.topic.clone(),
                schema: schema.name.clone(),
                encoding: schema.encoding.clone(),
            });
        }
        if ch.message_encoding != "cdr" {
            return Err(Error::UnsupportedMessageEncoding {
                path: path.to_path_buf(),
                topic: ch.topic.clone(),
                encoding: ch.message_encoding.clone(),
            });
        }
        let text = String::from_utf8(schema.data.clone()).map_err(|_| Error::Corrupt {
            path: path.to_path_buf(),
            offset,
            detail: format!(
                "schema {} of topic {} is not UTF-8 text",
                schema.name, ch.topic
            ),
        })?;
        if let Some(&idx) = self.by_name.get(&ch.topic) {
            let existing = &self.topics[idx];
            if existing.type_name != schema.name {
                return Err(Error::TopicConflict {
                    topic: ch.topic.clone(),
                    existing_type: existing.type_name.clone(),
                    new_type: schema.name.clone(),
                });
            }
            return Ok(idx);
        }
        let qos = match ch.metadata.get("offered_qos_profiles") {
            None => Vec::new(),
            Some(text) => parse_qos_profiles_text(text).unwrap_or_else(|e| {
                warnings.push(format!(
                    "{}: topic {}: cannot read offered_qos_profiles ({e}); using none",
                    path.display(),
                    ch.topic
                ));
                Vec::new()
            }),
        };
        let idx = self.topics.len();
        self.topics.push(Topic {
            name: ch.topic.clone(),
            type_name: schema.name.clone(),
            serialization_format: ch.message_encoding.clone(),
            schema: Arc::new(Schema {
                name: schema.name.clone(),
                encoding: schema.encoding.clone(),
                text,
            }),
            offered_qos_profiles: qos,
            type_description_hash: ch
                .metadata
                .get("topic_type_hash")
                .cloned()
                .unwrap_or_default(),
            message_count: 0,
        });
        self.by_name.insert(ch.topic.clone(), idx);
        Ok(idx)
    }
}

fn read_at(file: &mut File, path: &Path, offset: u64, len: u64) -> Result<Vec<u8>> {
    let mut buf = vec![0u8; len as usize];
    file.seek(SeekFrom::Start(offset))
        .and_then(|_| file.read_exact(&mut buf))
        .map_err(|e| Error::io(path, "read", e))?;
    Ok(buf)
}

/// Shows the first bytes of a file that is not MCAP: printable text as text, else hex.
fn describe_bytes(b: &[u8]) -> String {
    let printable = b.iter().all(|c| c.is_ascii_graphic() || *c == b' ');
    if printable {
        format!("{:?}", String::from_utf8_lossy(b))
    } else {
        let hex: Vec<String> = b.iter().map(|c| format!("{c:02x}")).collect();
        format!("bytes {}", hex.join(" "))
    }
}

/// Decompresses a chunk's records and checks their CRC.
fn decompress_chunk(h: &ChunkHeader, data: &[u8]) -> std::result::Result<Vec<u8>, String> {
    if h.uncompressed_size > MAX_CHUNK_BYTES {
        return Err(format!(
            "chunk declares {} uncompressed bytes, more than the {MAX_CHUNK_BYTES} this reader accepts",
            h.uncompressed_size
        ));
    }
    let size = h.uncompressed_size;
    let read_limited = |mut r: Box<dyn Read + '_>| -> std::result::Result<Vec<u8>, String> {
        let mut out = Vec::with_capacity(size.min(64 << 20) as usize);
        r.by_ref()
            .take(size + 1)
            .read_to_end(&mut out)
            .map_err(|e| format!("{} data does not decompress: {e}", h.compression))?;
        Ok(out)
    };
    let out = match h.compression.as_str() {
        "" => data.to_vec(),
        "zstd" => read_limited(Box::new(
            zstd::stream::read::Decoder::with_buffer(data).map_err(|e| format!("zstd: {e}"))?,
        ))?,
        "lz4" => read_limited(Box::new(
            lz4::Decoder::new(data).map_err(|e| format!("lz4: {e}"))?,
        ))?,
        other => return Err(format!("unsupported chunk compression {other:?}")),
    };
    if out.len() as u64 != size {
        return Err(format!(
            "chunk holds {} bytes once decompressed, its header says {size}",
            out.len()
        ));
    }
    if h.uncompressed_crc != 0 {
        let crc = crc32fast::hash(&out);
        if crc != h.uncompressed_crc {
            return Err(format!(
                "chunk CRC is {crc:08x}, its header says {:08x}",
                h.uncompressed_crc
            ));
        }
    }
    Ok(out)
}

/// What the scan of one file learns from its summary section.
#[derive(Default)]
struct SummarySection {
    schemas: HashMap<u16, SchemaRecord>,
    channels: Vec<ChannelRecord>,
    stats: Option<records::Statistics>,
}

fn parse_summary(buf: &[u8]) -> std::result::Result<SummarySection, String> {
    let mut s = SummarySection::default();
    records::walk(buf, |_, opcode, body| {
        match opcode {
            op::SCHEMA => {
                let r = records::schema(body)?;
                s.schemas.insert(r.id, r);
            }
            op::CHANNEL => s.channels.push(records::channel(body)?),
            op::STATISTICS => s.stats = Some(records::statistics(body)?),
            _ => {}
        }
        Ok(())
    })?;
    Ok(s)
}

struct Scanner<'a> {
    path: &'a Path,
    file: File,
    table: &'a mut TopicTable,
    warnings: &'a mut Vec<String>,
    schemas: HashMap<u16, SchemaRecord>,
    channels: HashMap<u16, usize>,
    /// decompress chunks at open (no usable summary)
    scan_contents: bool,
    counts: BTreeMap<u16, u64>,
    bounds: Option<(u64, u64)>,
    blocks: Vec<Block>,
    chunk_count: usize,
    rosbag2_metadata: Option<String>,
}

impl Scanner<'_> {
    fn corrupt(&self, offset: u64, detail: impl Into<String>) -> Error {
        Error::Corrupt {
            path: self.path.to_path_buf(),
            offset,
            detail: detail.into(),
        }
    }

    fn read(&mut self, offset: u64, len: u64) -> Result<Vec<u8>> {
        read_at(&mut self.file, self.path, offset, len)
    }

    fn add_schema(&mut self, offset: u64, body: &[u8]) -> Result<()> {
        let r = records::schema(body).map_err(|d| self.corrupt(offset, d))?;
        if r.id == 0 {
            return Err(self.corrupt(offset, "schema record with id 0"));
        }
        self.schemas.insert(r.id, r);
        Ok(())
    }

    fn add_channel(&mut self, offset: u64, body: &[u8]) -> Result<()> {
        let ch = records::channel(body).map_err(|d| self.corrupt(offset, d))?;
        self.add_channel_record(offset, &ch)
    }

    fn add_channel_record(&mut self, offset: u64, ch: &ChannelRecord) -> Result<()> {
        let idx = self
            .table
            .register(self.path, offset, ch, &self.schemas, self.warnings)?;
        self.channels.insert(ch.id, idx);
        Ok(())
    }

    fn count_message(&mut self, offset: u64, channel_id: u16, log_time: u64) -> Result<()> {
        if !self.channels.contains_key(&channel_id) {
            return Err(self.corrupt(
                offset,
                format!("message on channel {channel_id}, which is not defined before it"),
            ));
        }
        *self.counts.entry(channel_id).or_insert(0) += 1;
        self.bounds = Some(match self.bounds {
            None => (log_time, log_time),
            Some((a, b)) => (a.min(log_time), b.max(log_time)),
        });
        Ok(())
    }

    /// Decompresses a chunk at open, registering its schemas and channels and counting its
    /// messages.
    fn scan_chunk(&mut self, offset: u64, h: &ChunkHeader, data: &[u8]) -> Result<()> {
        let buf = decompress_chunk(h, data).map_err(|d| self.corrupt(offset, d))?;
        let mut found: Vec<(u64, u8, Vec<u8>)> = Vec::new();
        records::walk(&buf, |at, opcode, body| {
            if matches!(opcode, op::SCHEMA | op::CHANNEL | op::MESSAGE) {
                found.push((at as u64, opcode, body.to_vec()));
            }
            Ok(())
        })
        .map_err(|d| self.corrupt(offset, format!("inside the chunk: {d}")))?;
        for (at, opcode, body) in found {
            let where_ = offset; // records inside a chunk have no file offset of their own
            match opcode {
                op::SCHEMA => self.add_schema(where_, &body)?,
                op::CHANNEL => self.add_channel(where_, &body)?,
                _ => {
                    let m = records::message(&body).map_err(|d| self.corrupt(where_, d))?;
                    check_in_chunk(h, m.log_time).map_err(|d| {
                        self.corrupt(where_, format!("message at chunk offset {at}: {d}"))
                    })?;
                    self.count_message(where_, m.channel_id, m.log_time)?;
                }
            }
        }
        Ok(())
    }
}

fn check_in_chunk(h: &ChunkHeader, log_time: u64) -> std::result::Result<(), String> {
    if log_time < h.message_start_time {
        return Err(format!(
            "log time {log_time} is before the chunk's declared start {}",
            h.message_start_time
        ));
    }
    Ok(())
}

/// Scans one MCAP file; see the module docs.
fn scan_file(
    path: &Path,
    mode: ReadMode,
    table: &mut TopicTable,
    warnings: &mut Vec<String>,
) -> Result<FileScan> {
    let (mut file, size) = open_mcap(path)?;
    let (header, data_start) = read_header(&mut file, path, size, mode, warnings)?;
    let (footer_at, summary) = read_summary(&mut file, path, size, data_start, mode, warnings)?;
    // Use the summary only if it accounts for every channel with messages.
    let summary = summary.filter(|s| {
        s.stats.as_ref().is_some_and(|st| {
            st.channel_message_counts
                .iter()
                .all(|(id, n)| *n == 0 || s.channels.iter().any(|c| c.id == *id))
        })
    });

    let mut sc = Scanner {
        path,
        file,
        table,
        warnings,
        schemas: HashMap::new(),
        channels: HashMap::new(),
        scan_contents: summary.is_none(),
        counts: BTreeMap::new(),
        bounds: None,
        blocks: Vec::new(),
        chunk_count: 0,
        rosbag2_metadata: None,
    };
    let summary_stats = match summary {
        Some(s) => {
            sc.schemas = s.schemas;
            for ch in &s.channels {
                sc.add_channel_record(footer_at.unwrap_or(0), ch)?;
            }
            s.stats
        }
        None => None,
    };

    let (pos, complete, mut truncation) = sc.walk_data(data_start, size, footer_at.is_some(), mode)?;
    // Data complete but no footer: the summary was cut off.
    if complete && footer_at.is_none() {
        truncation = Some((
            pos,
            "the data is complete but the summary and footer after it are missing or cut".into(),
        ));
    }
    if let Some((offset, detail)) = &truncation {
        if mode == ReadMode::Strict {
            return Err(truncated(path, size, *offset, detail.clone(), sc.chunk_count));
        }
    }

    let (counts, bounds) = match &summary_stats {
        Some(st) => {
            if mode == ReadMode::Strict && st.chunk_count as usize != sc.chunk_count {
                return Err(sc.corrupt(
                    pos,
                    format!(
                        "the summary counts {} chunks but the data section holds {}",
                        st.chunk_count, sc.chunk_count
                    ),
                ));
            }
            let bounds =
                (st.message_count > 0).then_some((st.message_start_time, st.message_end_time));
            (st.channel_message_counts.clone(), bounds)
        }
        None => (sc.counts.clone(), sc.bounds),
    };
    let truncation = truncation.map(|(offset, detail)| Truncation {
        file: path.to_path_buf(),
        offset,
        file_size: size,
        detail,
        complete_chunks: sc.chunk_count,
    });
    Ok(FileScan {
        summary: FileSummary {
            path: path.to_path_buf(),
            size,
            profile: header.profile,
            library: header.library,
            message_count: counts.values().sum(),
            chunk_count: sc.chunk_count,
            time_range: bounds,
            complete: truncation.is_none() && footer_at.is_some(),
        },
        channels: sc.channels,
        blocks: sc.blocks,
        counts,
        truncation,
        rosbag2_metadata: sc.rosbag2_metadata,
    })
}

/// The error of a file cut at `offset`.
fn truncated(path: &Path, size: u64, offset: u64, detail: String, complete_chunks: usize) -> Error {
    Error::Truncated {
        path: path.to_path_buf(),
        offset,
        file_size: size,
        detail,
        complete_chunks,
    }
}

/// The file opened, with its size, once it is known to start with the MCAP magic.
fn open_mcap(path: &Path) -> Result<(File, u64)> {
    let mut file = File::open(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => Error::NotFound {
            path: path.to_path_buf(),
        },
        _ => Error::io(path, "open", e),
    })?;
    let size = file
        .metadata()
        .map_err(|e| Error::io(path, "stat", e))?
        .len();
    if size == 0 {
        return Err(Error::EmptyFile {
            path: path.to_path_buf(),
        });
    }
    let head = read_at(&mut file, path, 0, size.min(8))?;
    if head[..] != MAGIC[..head.len()] {
        return Err(Error::NotMcap {
            path: path.to_path_buf(),
            found: describe_bytes(&head),
        });
    }
    if head.len() < 8 {
        return Err(truncated(path, size, 0, "the file ends inside the MCAP magic".into(), 0));
    }
    Ok((file, size))
}

/// The header record (always first, and needed for the profile) and the offset of the
/// data section after it.
fn read_header(
    file: &mut File,
    path: &Path,
    size: u64,
    mode: ReadMode,
    warnings: &mut Vec<String>,
) -> Result<(records::Header, u64)> {
    let header_prefix_end = 8 + RECORD_PREFIX;
    if size < header_prefix_end {
        return Err(truncated(path, size, 8, "the file ends before its header record".into(), 0));
    }
    let prefix = read_at(file, path, 8, RECORD_PREFIX)?;
    let header_len = u64::from_le_bytes(prefix[1..9].try_into().unwrap_or([0; 8]));
    if prefix[0] != op::HEADER {
        return Err(Error::Corrupt {
            path: path.to_path_buf(),
            offset: 8,
            detail: format!(
                "the first record is a {}, not a header",
                records::op_name(prefix[0])
            ),
        });
    }
    if header_len > size - header_prefix_end {
        return Err(truncated(path, size, 8, "the file ends inside its header record".into(), 0));
    }
    let body = read_at(file, path, header_prefix_end, header_len)?;
    let header = records::header(&body).map_err(|detail| Error::Corrupt {
        path: path.to_path_buf(),
        offset: 8,
        detail,
    })?;
    if header.profile != "ros2" {
        if mode == ReadMode::Lenient && header.profile.is_empty() {
            warnings.push(format!(
                "{}: MCAP profile is empty; reading it as ros2 since its channels are checked anyway",
                path.display()
            ));
        } else {
            return Err(Error::UnsupportedProfile {
                path: path.to_path_buf(),
                profile: header.profile,
            });
        }
    }
    Ok((header, header_prefix_end + header_len))
}

/// The footer's offset and the summary section, if the file was finished. A damaged
/// summary is an error when strict; when lenient, a warning, and the chunks are read.
fn read_summary(
    file: &mut File,
    path: &Path,
    size: u64,
    data_start: u64,
    mode: ReadMode,
    warnings: &mut Vec<String>,
) -> Result<(Option<u64>, Option<SummarySection>)> {
    if size < data_start + FOOTER_RECORD + 8 {
        return Ok((None, None));
    }
    let tail_at = size - FOOTER_RECORD - 8;
    let tail = read_at(file, path, tail_at, FOOTER_RECORD + 8)?;
    let len = u64::from_le_bytes(tail[1..9].try_into().unwrap_or([0; 8]));
    if !(tail[0] == op::FOOTER && len == 20 && tail[FOOTER_RECORD as usize..] == MAGIC[..]) {
        return Ok((None, None));
    }
    let footer = records::footer(&tail[9..29]).map_err(|detail| Error::Corrupt {
        path: path.to_path_buf(),
        offset: tail_at,
        detail,
    })?;
    if footer.summary_start == 0 {
        return Ok((Some(tail_at), None));
    }
    let problem = if footer.summary_start < data_start || footer.summary_start > tail_at {
        Err(format!(
            "the footer puts the summary at byte {}, outside the file's data",
            footer.summary_start
        ))
    } else {
        let buf = read_at(file, path, footer.summary_start, tail_at - footer.summary_start)?;
        let crc_ok = footer.summary_crc == 0 || {
            let mut h = crc32fast::Hasher::new();
            h.update(&buf);
            h.update(&tail[..25]);
            h.finalize() == footer.summary_crc
        };
        if crc_ok {
            parse_summary(&buf)
        } else {
            Err("the summary section's CRC does not match".to_string())
        }
    };
    match problem {
        Ok(s) => Ok((Some(tail_at), Some(s))),
        Err(detail) if mode == ReadMode::Strict => Err(Error::Corrupt {
            path: path.to_path_buf(),
            offset: footer.summary_start,
            detail,
        }),
        Err(detail) => {
            warnings.push(format!("{}: {detail}; reading every chunk instead", path.display()));
            Ok((Some(tail_at), None))
        }
    }
}

/// A run of messages outside chunks: (start offset, end offset, min log time).
type Loose = Option<(u64, u64, u64)>;

impl Scanner<'_> {
    /// Walks the data section from `data_start`: where it stopped, whether it reached the
    /// data end (or footer), and where and why it was cut, if it was.
    fn walk_data(
        &mut self,
        data_start: u64,
        size: u64,
        finished: bool,
        mode: ReadMode,
    ) -> Result<(u64, bool, Option<(u64, String)>)> {
        let mut pos = data_start;
        let mut loose: Loose = None;
        let mut indexes_follow_chunk = false;
        let mut complete = false;
        let truncation = loop {
            if pos == size {
                break Some((
                    pos,
                    "the file ends without a data-end record, summary or footer: the writer did not finish".into(),
                ));
            }
            if size - pos < RECORD_PREFIX {
                break Some((
                    pos,
                    format!("the file ends {} bytes into a record's opcode and length", size - pos),
                ));
            }
            let prefix = self.read(pos, RECORD_PREFIX)?;
            let opcode = prefix[0];
            let len = u64::from_le_bytes(prefix[1..9].try_into().unwrap_or([0; 8]));
            let avail = size - pos - RECORD_PREFIX;
            if opcode == op::CHUNK && len == u64::MAX {
                break Some((
                    pos,
                    "a chunk that was never closed (its header is still the writer's placeholder): \
                     the writer stopped while writing it"
                        .into(),
                ));
            }
            if len > avail {
                let detail = format!(
                    "a {} record declares {len} bytes but only {avail} remain",
                    records::op_name(opcode)
                );
                // With a footer at the end the file was finished: this is damage, not a cut.
                if finished && mode == ReadMode::Strict {
                    return Err(self.corrupt(pos, detail));
                }
                break Some((pos, detail));
            }
            let body_at = pos + RECORD_PREFIX;
            let next = body_at + len;
            if opcode != op::MESSAGE_INDEX {
                indexes_follow_chunk = false;
            }
            if opcode != op::MESSAGE && !matches!(opcode, op::SCHEMA | op::CHANNEL) {
                // a chunk, index or summary record ends a run of loose messages
                self.close_loose(&mut loose);
            }
            match opcode {
                op::HEADER => return Err(self.corrupt(pos, "a second header record")),
                op::CHUNK => indexes_follow_chunk = self.chunk_record(pos, len, mode)?,
                op::MESSAGE_INDEX if indexes_follow_chunk && len >= 2 => {
                    let id = self.read(body_at, 2)?;
                    if let Some(block) = self.blocks.last_mut() {
                        block
                            .channels
                            .get_or_insert_with(BTreeSet::new)
                            .insert(u16::from_le_bytes([id[0], id[1]]));
                    }
                }
                op::SCHEMA => {
                    let body = self.read(body_at, len)?;
                    self.add_schema(pos, &body)?;
                }
                op::CHANNEL => {
                    let body = self.read(body_at, len)?;
                    self.add_channel(pos, &body)?;
                }
                op::MESSAGE => {
                    let head = self.read(body_at, len.min(22))?;
                    let m = records::message(&head).map_err(|d| self.corrupt(pos, d))?;
                    if self.scan_contents {
                        self.count_message(pos, m.channel_id, m.log_time)?;
                    }
                    loose = Some(match loose {
                        None => (pos, next, m.log_time),
                        Some((start, _, t)) => (start, next, t.min(m.log_time)),
                    });
                }
                op::METADATA => {
                    let body = self.read(body_at, len)?;
                    match records::metadata(&body) {
                        Ok(r) if r.name == "rosbag2" => {
                            self.rosbag2_metadata = r.metadata.get("serialized_metadata").cloned();
                        }
                        Ok(_) => {}
                        Err(d) => return Err(self.corrupt(pos, d)),
                    }
                }
                op::DATA_END | op::FOOTER => {
                    complete = true;
                    break None;
                }
                _ => {}
            }
            pos = next;
        };
        self.close_loose(&mut loose);
        Ok((pos, complete, truncation))
    }

    /// Ends a run of loose messages as a block.
    fn close_loose(&mut self, loose: &mut Loose) {
        if let Some((start, end, min_t)) = loose.take() {
            self.blocks.push(Block {
                offset: start,
                len: end - start,
                start: min_t,
                kind: BlockKind::Loose,
                channels: None,
            });
        }
    }

    /// The chunk record at `pos` of `len` bytes: checked, scanned when there is no usable
    /// summary, and kept as a block; whether it was kept (its message indexes follow).
    fn chunk_record(&mut self, pos: u64, len: u64, mode: ReadMode) -> Result<bool> {
        let body_at = pos + RECORD_PREFIX;
        let fixed = self.read(body_at, (CHUNK_FIXED - 8).min(len))?;
        let clen = if fixed.len() as u64 >= CHUNK_FIXED - 8 {
            u32::from_le_bytes(fixed[28..32].try_into().unwrap_or([0; 4])) as u64
        } else {
            0
        };
        let head_len = (CHUNK_FIXED + clen).min(len);
        let head = self.read(body_at, head_len)?;
        let h = records::chunk_header(&head).map_err(|d| self.corrupt(pos, d))?;
        if h.header_len + h.compressed_size > len {
            return Err(self.corrupt(
                pos,
                format!(
                    "chunk declares {} compressed bytes, more than its record holds",
                    h.compressed_size
                ),
            ));
        }
        if !matches!(h.compression.as_str(), "" | "zstd" | "lz4") {
            return Err(Error::UnsupportedStorage {
                path: self.path.to_path_buf(),
                what: format!("chunk compression {:?}", h.compression),
            });
        }
        if self.scan_contents {
            let data = self.read(body_at + h.header_len, h.compressed_size)?;
            match self.scan_chunk(pos, &h, &data) {
                Ok(()) => {}
                Err(e @ Error::Corrupt { .. }) if mode == ReadMode::Lenient => {
                    self.warnings.push(format!("skipped a chunk: {e}"));
                    return Ok(false);
                }
                Err(e) => return Err(e),
            }
        }
        self.chunk_count += 1;
        self.blocks.push(Block {
            offset: pos,
            len,
            start: h.message_start_time,
            kind: BlockKind::Chunk(h),
            // known once its message indexes follow; unknown without them
            channels: None,
        });
        Ok(true)
    }
}

/// An open bag.
#[derive(Debug)]
pub struct BagReader {
    path: PathBuf,
    mode: ReadMode,
    metadata: Option<(PathBuf, BagMetadata)>,
    files: Vec<FileScan>,
    topics: Vec<Arc<Topic>>,
    warnings: Vec<String>,
}

impl BagReader {
    /// Opens a bag folder (through its `metadata.yaml`), a `metadata.yaml`, or a bare `.mcap`.
    pub fn open(path: impl AsRef<Path>, mode: ReadMode) -> Result<BagReader> {
        let path = path.as_ref().to_path_buf();
        let stat = std::fs::metadata(&path).map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => Error::NotFound { path: path.clone() },
            _ => Error::io(&path, "stat", e),
        })?;
        let mut warnings = Vec::new();
        let (metadata, file_paths) = if stat.is_dir() {
            open_folder(&path, mode, &mut warnings)?
        } else if path.file_name().is_some_and(|n| n == METADATA_FILE) {
            let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
            open_folder(&dir, mode, &mut warnings)?
        } else {
            (None, vec![path.clone()])
        };

        let mut table = TopicTable::default();
        let mut files = Vec::new();
        for p in &file_paths {
            files.push(scan_file(p, mode, &mut table, &mut warnings)?);
        }
        for f in &files {
            for (id, n) in &f.counts {
                if let Some(&idx) = f.channels.get(id) {
                    table.topics[idx].message_count += n;
                }
            }
        }
        let mut reader = BagReader {
            path,
            mode,
            metadata,
            files,
            topics: table.topics.into_iter().map(Arc::new).collect(),
            warnings,
        };
        reader.check_metadata()?;
        Ok(reader)
    }

    /// Compares `metadata.yaml` with what the files hold.
    fn check_metadata(&mut self) -> Result<()> {
        let Some((meta_path, meta)) = &self.metadata else {
            return Ok(());
        };
        let mut problems = Vec::new();
        let total: u64 = self.files.iter().map(|f| f.summary.message_count).sum();
        if meta.message_count != total {
            problems.push(format!(
                "metadata.yaml counts {} messages, the data holds {total}",
                meta.message_count
            ));
        }
        for t in &meta.topics_with_message_count {
            let m = &t.topic_metadata;
            match self.topics.iter().find(|x| x.name == m.name) {
                None if t.message_count > 0 => problems.push(format!(
                    "topic {} ({} messages in metadata.yaml) is not in the data",
                    m.name, t.message_count
                )),
                None => {}
                Some(x) => {
                    if x.type_name != m.type_name {
                        problems.push(format!(
                            "topic {} is {} in metadata.yaml but {} in the data",
                            m.name, m.type_name, x.type_name
                        ));
                    }
                    if x.message_count != t.message_count {
                        problems.push(format!(
                            "topic {} has {} messages in metadata.yaml, {} in the data",
                            m.name, t.message_count, x.message_count
                        ));
                    }
                }
            }
        }
        for x in &self.topics {
            let listed = meta
                .topics_with_message_count
                .iter()
                .any(|t| t.topic_metadata.name == x.name);
            if !listed && x.message_count > 0 {
                problems.push(format!(
                    "topic {} ({} messages) is not listed in metadata.yaml",
                    x.name, x.message_count
                ));
            }
        }
        if problems.is_empty() {
            return Ok(());
        }
        let file = self
            .files
            .first()
            .map(|f| f.summary.path.clone())
            .unwrap_or_default();
        if self.mode == ReadMode::Strict {
            return Err(Error::MetadataMismatch {
                metadata: meta_path.clone(),
                file,
                detail: problems.join("; "),
            });
        }
        for p in problems {
            self.warnings
                .push(format!("{}: {p}; using the data", meta_path.display()));
        }
        Ok(())
    }

    /// The path given to [`open`](Self::open).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The mode the bag was opened in.
    pub fn mode(&self) -> ReadMode {
        self.mode
    }

    /// The parsed `metadata.yaml`, when the bag was opened through one.
    pub fn metadata(&self) -> Option<&BagMetadata> {
        self.metadata.as_ref().map(|(_, m)| m)
    }

    /// The bag information rosbag2 stored inside the first file (`rosbag2` metadata record),
    /// if any: what describes a bare `.mcap`.
    pub fn embedded_metadata(&self) -> Option<&str> {
        self.files
            .iter()
            .find_map(|f| f.rosbag2_metadata.as_deref())
    }

    /// Topics in the order they first appear.
    pub fn topics(&self) -> &[Arc<Topic>] {
        &self.topics
    }

    /// The topic with this name.
    pub fn topic(&self, name: &str) -> Option<&Arc<Topic>> {
        self.topics.iter().find(|t| t.name == name)
    }

    /// The data files read.
    pub fn files(&self) -> Vec<FileSummary> {
        self.files.iter().map(|f| f.summary.clone()).collect()
    }

    /// Truncated files (lenient mode only; strict mode refuses them).
    pub fn truncations(&self) -> Vec<Truncation> {
        self.files
            .iter()
            .filter_map(|f| f.truncation.clone())
            .collect()
    }

    /// What lenient mode let pass.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// Messages readable.
    pub fn message_count(&self) -> u64 {
        self.files.iter().map(|f| f.summary.message_count).sum()
    }

    /// First and last log time, if there are messages.
    pub fn time_range(&self) -> Option<(u64, u64)> {
        self.files
            .iter()
            .filter_map(|f| f.summary.time_range)
            .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
    }

    /// All messages in log-time order.
    pub fn messages(&self) -> Messages<'_> {
        Messages::new(self, None)
    }

    /// Messages on the named topics, in log-time order. Every name must be a topic of the bag.
    pub fn messages_on(&self, topics: &[&str]) -> Result<Messages<'_>> {
        let mut wanted = vec![false; self.topics.len()];
        for name in topics {
            let idx = self
                .topics
                .iter()
                .position(|t| t.name == *name)
                .ok_or_else(|| Error::NoSuchTopic {
                    path: self.path.clone(),
                    topic: name.to_string(),
                    known: self
                        .topics
                        .iter()
                        .map(|t| t.name.clone())
                        .collect::<Vec<_>>()
                        .join(", "),
                })?;
            wanted[idx] = true;
        }
        Ok(Messages::new(self, Some(wanted)))
    }
}

/// A folder's parsed `metadata.yaml` (with its path), and the data files to read.
type FolderContents = (Option<(PathBuf, BagMetadata)>, Vec<PathBuf>);

/// Reads `metadata.yaml` in `dir` and resolves its files; without one, lenient mode falls back
/// to the folder's `.mcap` files.
fn open_folder(dir: &Path, mode: ReadMode, warnings: &mut Vec<String>) -> Result<FolderContents> {
    let meta_path = dir.join(METADATA_FILE);
    if !meta_path.is_file() {
        if mode == ReadMode::Strict {
            return Err(Error::MissingMetadata {
                dir: dir.to_path_buf(),
            });
        }
        let mut mcaps: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|e| Error::io(dir, "list", e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "mcap") && p.is_file())
            .collect();
        mcaps.sort();
        if mcaps.is_empty() {
            return Err(Error::MissingMetadata {
                dir: dir.to_path_buf(),
            });
        }
        warnings.push(format!(
            "{}: no metadata.yaml; reading the folder's .mcap file(s) alone",
            dir.display()
        ));
        return Ok((None, mcaps));
    }
    let meta = BagMetadata::read(&meta_path)?;
    if meta.storage_identifier != "mcap" {
        return Err(Error::UnsupportedStorage {
            path: meta_path,
            what: format!("storage {:?}", meta.storage_identifier),
        });
    }
    if !matches!(
        meta.compression_mode.as_str(),
        "" | "none" | "None" | "NONE"
    ) {
        return Err(Error::UnsupportedStorage {
            path: meta_path,
            what: format!(
                "rosbag2 compression (mode {:?}, format {:?})",
                meta.compression_mode, meta.compression_format
            ),
        });
    }
    if meta.relative_file_paths.is_empty() {
        return Err(Error::BadMetadata {
            path: meta_path,
            detail: "relative_file_paths lists no files".into(),
        });
    }
    let mut files = Vec::new();
    for rel in &meta.relative_file_paths {
        let direct = dir.join(rel);
        // Bags from before rosbag2 version 5 list "<bag folder>/<file>".
        let by_name = Path::new(rel).file_name().map(|n| dir.join(n));
        let found = if direct.is_file() {
            direct
        } else if let Some(p) = by_name.filter(|p| p.is_file()) {
            p
        } else {
            return Err(Error::MissingBagFile {
                bag: dir.to_path_buf(),
                file: rel.clone(),
            });
        };
        files.push(found);
    }
    Ok((Some((meta_path, meta)), files))
}

/// A message waiting in the merge, ordered by log time, then file, then place in the file.
struct Pending {
    key: (u64, usize, u64, u32),
    msg: BagMessage,
}

impl PartialEq for Pending {
    fn eq(&self, other: &Self) -> bool {
        self.key == other.key
    }
}
impl Eq for Pending {}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Pending {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.key.cmp(&other.key)
    }
}

/// Iterator over a bag's messages in log-time order. Yields an error at most once, then ends.
pub struct Messages<'r> {
    reader: &'r BagReader,
    wanted: Option<Vec<bool>>,
    /// (file, block) in order of block start time
    order: Vec<(usize, usize)>,
    next_block: usize,
    handles: Vec<Option<File>>,
    heap: BinaryHeap<Reverse<Pending>>,
    failed: bool,
}

impl std::fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("blocks_loaded", &self.next_block)
            .field("blocks", &self.order.len())
            .field("pending", &self.heap.len())
            .finish()
    }
}

impl<'r> Messages<'r> {
    fn new(reader: &'r BagReader, wanted: Option<Vec<bool>>) -> Self {
        let mut order: Vec<(usize, usize)> = Vec::new();
        for (fi, f) in reader.files.iter().enumerate() {
            for (bi, b) in f.blocks.iter().enumerate() {
                // With message indexes, a chunk holding none of the wanted topics is skipped.
                let relevant = match (&wanted, &b.channels) {
                    (Some(w), Some(chs)) => {
                        chs.iter().any(|c| f.channels.get(c).is_some_and(|&t| w[t]))
                    }
                    _ => true,
                };
                if relevant {
                    order.push((fi, bi));
                }
            }
        }
        order.sort_by_key(|&(fi, bi)| {
            let b = &reader.files[fi].blocks[bi];
            (b.start, fi, b.offset)
        });
        Messages {
            reader,
            wanted,
            order,
            next_block: 0,
            handles: (0..reader.files.len()).map(|_| None).collect(),
            heap: BinaryHeap::new(),
            failed: false,
        }
    }

    fn load(&mut self, fi: usize, bi: usize) -> Result<()> {
        let reader = self.reader;
        let scan = &reader.files[fi];
        let path = &scan.summary.path;
        let block = &scan.blocks[bi];
        let corrupt = |detail: String| Error::Corrupt {
            path: path.clone(),
            offset: block.offset,
            detail,
        };
        if self.handles[fi].is_none() {
            self.handles[fi] = Some(File::open(path).map_err(|e| Error::io(path, "open", e))?);
        }
        let Some(file) = self.handles[fi].as_mut() else {
            return Ok(());
        };
        let (buf, chunk) = match &block.kind {
            BlockKind::Chunk(h) => {
                let data = read_at(
                    file,
                    path,
                    block.offset + RECORD_PREFIX + h.header_len,
                    h.compressed_size,
                )?;
                (decompress_chunk(h, &data).map_err(&corrupt)?, Some(h))
            }
            BlockKind::Loose => (read_at(file, path, block.offset, block.len)?, None),
        };
        let mut out = Vec::new();
        records::walk(&buf, |at, opcode, body| {
            if opcode != op::MESSAGE {
                return Ok(());
            }
            let m = records::message(body)?;
            let topic = *scan.channels.get(&m.channel_id).ok_or_else(|| {
                format!("message on channel {}, which is not defined", m.channel_id)
            })?;
            if let Some(h) = chunk {
                check_in_chunk(h, m.log_time)?;
            }
            if self.wanted.as_ref().is_some_and(|w| !w[topic]) {
                return Ok(());
            }
            out.push(Pending {
                key: (m.log_time, fi, block.offset, at as u32),
                msg: BagMessage {
                    topic: reader.topics[topic].clone(),
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    sequence: m.sequence,
                    data: m.data.to_vec(),
                },
            });
            Ok(())
        })
        .map_err(corrupt)?;
        self.heap.extend(out.into_iter().map(Reverse));
        Ok(())
    }
}

impl Iterator for Messages<'_> {
    type Item = Result<BagMessage>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        loop {
            // A pending message is safe to return once every block that starts at or before it
            // is loaded; later blocks hold only later messages.
            let due = match (self.order.get(self.next_block), self.heap.peek()) {
                (None, _) => false,
                (Some(_), None) => true,
                (Some(&(fi, bi)), Some(Reverse(p))) => {
                    self.reader.files[fi].blocks[bi].start <= p.key.0
                }
            };
            if !due {
                return self.heap.pop().map(|Reverse(p)| Ok(p.msg));
            }
            let (fi, bi) = self.order[self.next_block];
            self.next_block += 1;
            if let Err(e) = self.load(fi, bi) {
                self.failed = true;
                return Some(Err(e));
            }
        }
    }
}
