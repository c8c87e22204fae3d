//! Writes a rosbag2 bag folder (`metadata.yaml` + one `.mcap`) as `ros2 bag record` (Jazzy)
//! does, built so that a recorder killed outright still leaves a readable bag.
//!
//! # Crash safety
//!
//! The MCAP writer streams each chunk's compressed bytes into the file behind a placeholder
//! header and patches the header when the chunk closes. Until then the chunk is unreadable, and
//! a killed process leaves it behind as a truncated tail. So this writer:
//!
//! - closes chunks itself, when their uncompressed size passes [`WriterOptions::chunk_size`] or
//!   their log-time span passes [`WriterOptions::max_chunk_duration_ns`], and flushes the file
//!   right after each, so every closed chunk is in the kernel's hands (and with
//!   [`WriterOptions::sync_on_flush`], on the disk);
//! - writes `metadata.yaml` when it starts, and rewrites it (atomically, by rename) whenever a
//!   topic is added and after every flushed chunk, counting only messages in flushed chunks. A
//!   killed recording's `metadata.yaml` therefore describes exactly what its complete chunks
//!   hold (unless the kill fell between a flush and the rename, when it is one chunk behind);
//! - on [`BagWriter::finish`] writes the last chunk, the MCAP summary (schemas, channels,
//!   statistics, chunk indexes), a `rosbag2` metadata record, the footer, and the final
//!   `metadata.yaml`.
//!
//! The reader's lenient mode reads such a truncated bag; `mcap recover` and `ros2 bag reindex`
//! can also repair it.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::metadata::{
    BagMetadata, FileInformation, Nanoseconds, TimeSinceEpoch, TopicMetadata,
    TopicWithMessageCount, METADATA_VERSION,
};
use crate::qos::{qos_profiles_to_yaml, QosProfile};
use crate::schema::DEFINITION_SEPARATOR;

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkCompression {
    None,
    Zstd,
    Lz4,
}

/// How the writer lays out the bag.
#[derive(Debug, Clone)]
pub struct WriterOptions {
    /// Close a chunk once its uncompressed size passes this many bytes. Default 786 432
    /// (768 KiB), the MCAP C++ writer's default that rosbag2 uses.
    pub chunk_size: u64,
    /// Also close a chunk once the log times in it span this many nanoseconds, bounding what a
    /// kill can lose on slow topics. `None`: by size only. Default 1 s.
    pub max_chunk_duration_ns: Option<u64>,
    /// Default zstd.
    pub compression: ChunkCompression,
    /// Compressor level; 0 is the compressor's default.
    pub compression_level: u32,
    /// zstd worker threads; 0 compresses on the calling thread. Default 0: a recorder shares
    /// the machine with the learner.
    pub compression_threads: u32,
    /// `fsync` the file after every closed chunk (and at finish), for power-loss safety as well
    /// as process-kill safety. Default false.
    pub sync_on_flush: bool,
    /// `ros_distro` in `metadata.yaml`. Default `jazzy`, the rosbag2 release whose layout this
    /// writes.
    pub ros_distro: String,
    /// `custom_data` in `metadata.yaml`.
    pub custom_data: BTreeMap<String, String>,
    /// Go on in the next file (`<stem>_1.mcap`, `<stem>_2.mcap`, ...) once the current one
    /// holds at least this many bytes, as `ros2 bag record -b`; checked as each chunk
    /// closes, so a file ends at most a chunk past it. `None` (the default): one file.
    pub max_file_size: Option<u64>,
    /// Also go on in the next file once the log times in the current one span this many
    /// nanoseconds, as `ros2 bag record -d`. `None` (the default): no bound.
    pub max_file_duration_ns: Option<u64>,
}

impl Default for WriterOptions {
    fn default() -> Self {
        WriterOptions {
            chunk_size: 786_432,
            max_chunk_duration_ns: Some(1_000_000_000),
            compression: ChunkCompression::Zstd,
            compression_level: 0,
            compression_threads: 0,
            sync_on_flush: false,
            ros_distro: "jazzy".into(),
            custom_data: BTreeMap::new(),
            max_file_size: None,
            max_file_duration_ns: None,
        }
    }
}

/// What the bag records about one topic.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicSpec {
    /// The topic name, e.g. `/joint_states`.
    pub name: String,
    /// `pkg/msg/Type`, e.g. `sensor_msgs/msg/JointState`.
    pub type_name: String,
    /// The schema text with all dependencies: `ros2msg` as built by
    /// [`ros2msg_schema`](crate::ros2msg_schema), or `ros2idl` (text starting with the
    /// separator line and `IDL: `).
    pub schema: String,
    /// The QoS profiles the topic's publishers offered (for `ros2 bag play` to offer again).
    pub offered_qos_profiles: Vec<QosProfile>,
    /// `RIHS01_...` type hash, or empty if unknown.
    pub type_description_hash: String,
}

impl TopicSpec {
    /// A topic with the default publisher QoS, and the type hash of `liayn_msgs`' mirror
    /// of the type if it has one (else none).
    pub fn new(
        name: impl Into<String>,
        type_name: impl Into<String>,
        schema: impl Into<String>,
    ) -> Self {
        let type_name = type_name.into();
        TopicSpec {
            name: name.into(),
            type_description_hash: liayn_msgs::find_message(&type_name)
                .map(|m| (m.type_hash)())
                .unwrap_or_default(),
            type_name,
            schema: schema.into(),
            offered_qos_profiles: vec![QosProfile::default()],
        }
    }

    fn schema_encoding(&self) -> &'static str {
        if self.schema.starts_with(DEFINITION_SEPARATOR)
            && self.schema[DEFINITION_SEPARATOR.len()..]
                .trim_start_matches(['\r', '\n'])
                .starts_with("IDL: ")
        {
            "ros2idl"
        } else {
            "ros2msg"
        }
    }
}

/// A handle to a topic added to a [`BagWriter`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TopicId(usize);

#[derive(Debug)]
struct TopicState {
    spec: TopicSpec,
    channel_id: u16,
    /// messages written, and messages in chunks already flushed
    count: u64,
    flushed: u64,
}

/// Log-time bounds and count of a set of messages.
#[derive(Debug, Clone, Copy, Default)]
struct Span {
    bounds: Option<(u64, u64)>,
}

impl Span {
    fn add(&mut self, t: u64) {
        self.bounds = Some(match self.bounds {
            None => (t, t),
            Some((a, b)) => (a.min(t), b.max(t)),
        });
    }
    fn merge(&mut self, other: Span) {
        if let Some((a, b)) = other.bounds {
            self.add(a);
            self.add(b);
        }
    }
}

type McapWriter = mcap::Writer<BufWriter<File>>;

/// Writes one bag. Call [`finish`](Self::finish) at the end; dropping the writer finishes it too,
/// but swallows any error.
pub struct BagWriter {
    dir: PathBuf,
    /// Files are `<stem>_<index>.mcap`.
    stem: String,
    file_name: String,
    mcap_path: PathBuf,
    /// The files already finished (split off by size or duration), in order.
    closed_files: Vec<FileInformation>,
    /// Log times of the current file's flushed messages.
    file_span: Span,
    options: WriterOptions,
    mcap: Option<McapWriter>,
    topics: Vec<TopicState>,
    by_name: HashMap<String, TopicId>,
    /// log times of flushed messages, and of messages in the open chunk
    flushed_span: Span,
    chunk_span: Span,
    /// estimated uncompressed bytes in the open chunk
    chunk_bytes: u64,
    /// When (by this machine's clock) the open chunk took its first message.
    chunk_opened: Option<std::time::Instant>,
    chunks: u64,
}

impl std::fmt::Debug for BagWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BagWriter")
            .field("dir", &self.dir)
            .field("topics", &self.topics.len())
            .field("chunks", &self.chunks)
            .finish_non_exhaustive()
    }
}

// Record sizes inside a chunk, for the chunk-size estimate: opcode + length, then the fields.
const RECORD_OVERHEAD: u64 = 1 + 8;
const MESSAGE_HEADER: u64 = 2 + 4 + 8 + 8;

fn validate_topic(spec: &TopicSpec) -> Result<()> {
    let bad = |what, name: &str, reason| Error::InvalidName {
        what,
        name: name.to_string(),
        reason,
    };
    if spec.name.is_empty() {
        return Err(bad("topic name", &spec.name, "it is empty"));
    }
    if spec
        .name
        .chars()
        .any(|c| c.is_whitespace() || c.is_control())
    {
        return Err(bad(
            "topic name",
            &spec.name,
            "it contains whitespace or control characters",
        ));
    }
    let parts: Vec<&str> = spec.type_name.split('/').collect();
    let ok = parts.len() == 3
        && parts[1] == "msg"
        && parts
            .iter()
            .all(|p| !p.is_empty() && p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'));
    if !ok {
        return Err(bad(
            "message type name",
            &spec.type_name,
            "expected pkg/msg/Type",
        ));
    }
    Ok(())
}

/// Refuses a bag folder that exists and is not empty, as [`BagWriter::create`] would: a
/// tool that writes a bag at the end of a long run checks first, before it starts.
pub fn check_new_bag_folder(dir: &Path) -> Result<()> {
    if dir.exists() {
        let mut entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, "list", e))?;
        if entries.next().is_some() {
            return Err(Error::BagExists { path: dir.to_owned() });
        }
    }
    Ok(())
}

/// Creates `path` (which must not exist) as an MCAP file of the `ros2` profile.
fn open_mcap(path: &Path, options: &WriterOptions) -> Result<McapWriter> {
    let file = File::create_new(path).map_err(|e| Error::io(path, "create", e))?;

    let compression = match options.compression {
        ChunkCompression::None => None,
        ChunkCompression::Zstd => Some(mcap::Compression::Zstd),
        ChunkCompression::Lz4 => Some(mcap::Compression::Lz4),
    };
    let mcap = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!(
            "liayn_bag/",
            env!("CARGO_PKG_VERSION"),
            "; ",
            "mcap-rust"
        ))
        .compression(compression)
        .compression_level(options.compression_level)
        .compression_threads(options.compression_threads)
        // Chunks are closed by `after_write`, which also flushes the file.
        .chunk_size(None)
        .create(BufWriter::new(file))
        .map_err(|source| Error::Mcap {
            path: path.to_owned(),
            source,
        })?;

    Ok(mcap)
}

impl BagWriter {
    /// Creates the bag folder `dir` (which must not exist, or be empty) and starts
    /// `<folder name>_0.mcap` in it, as `ros2 bag record -s mcap -o dir` does.
    pub fn create(dir: impl AsRef<Path>, options: WriterOptions) -> Result<BagWriter> {
        let dir = dir.as_ref();
        let stem = dir
            .file_name()
            .and_then(|s| s.to_str())
            .filter(|s| !s.is_empty() && *s != "." && *s != "..")
            .unwrap_or("bag");
        let file_name = format!("{stem}_0.mcap");
        Self::create_named(dir, &file_name, options)
    }

    /// [`create`](Self::create) with the `.mcap` file named `file_name` instead of
    /// `<folder name>_0.mcap` (a rewrite that must keep the name its metadata lists).
    pub fn create_named(
        dir: impl AsRef<Path>,
        file_name: &str,
        options: WriterOptions,
    ) -> Result<BagWriter> {
        let dir = dir.as_ref().to_path_buf();
        check_new_bag_folder(&dir)?;
        std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, "create folder", e))?;
        let file_name = file_name.to_owned();
        let mcap_path = dir.join(&file_name);
        let mcap = open_mcap(&mcap_path, &options)?;
        // A split bag goes on as `<stem>_1.mcap`, ...: the stem of `<stem>_0.mcap`.
        let stem = file_name
            .strip_suffix(".mcap")
            .map(|s| s.rsplit_once('_').filter(|(_, n)| n.parse::<u64>().is_ok()).map_or(s, |(stem, _)| stem))
            .unwrap_or(&file_name)
            .to_owned();
        let mut writer = BagWriter {
            dir,
            stem,
            file_name,
            mcap_path,
            closed_files: Vec::new(),
            file_span: Span::default(),
            options,
            mcap: Some(mcap),
            topics: Vec::new(),
            by_name: HashMap::new(),
            flushed_span: Span::default(),
            chunk_span: Span::default(),
            chunk_bytes: 0,
            chunk_opened: None,
            chunks: 0,
        };
        // The magic and header are on disk and metadata.yaml names the file from the start.
        writer.close_chunk()?;
        Ok(writer)
    }

    /// The bag folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// The `.mcap` file being written.
    pub fn mcap_path(&self) -> &Path {
        &self.mcap_path
    }

    fn mcap(&mut self) -> Result<&mut McapWriter> {
        let path = &self.mcap_path;
        self.mcap
            .as_mut()
            .ok_or_else(|| Error::WriterClosed { path: path.clone() })
    }

    fn mcap_err(&self, source: mcap::McapError) -> Error {
        Error::Mcap {
            path: self.mcap_path.clone(),
            source,
        }
    }

    /// Adds a topic and returns its handle. Adding the same topic again with the same spec
    /// returns the same handle; with a different spec it is an error.
    pub fn add_topic(&mut self, spec: TopicSpec) -> Result<TopicId> {
        if let Some(&id) = self.by_name.get(&spec.name) {
            let existing = &self.topics[id.0].spec;
            if *existing == spec {
                return Ok(id);
            }
            return Err(Error::TopicConflict {
                topic: spec.name,
                existing_type: existing.type_name.clone(),
                new_type: spec.type_name,
            });
        }
        validate_topic(&spec)?;
        let channel_id = self.add_channel(&spec)?;
        let id = TopicId(self.topics.len());
        self.by_name.insert(spec.name.clone(), id);
        self.topics.push(TopicState {
            spec,
            channel_id,
            count: 0,
            flushed: 0,
        });
        self.write_metadata_yaml()?;
        Ok(id)
    }

    /// The schema and channel of `spec` in the current file; returns the channel id.
    fn add_channel(&mut self, spec: &TopicSpec) -> Result<u16> {
        let encoding = spec.schema_encoding();
        let qos_text = qos_profiles_to_yaml(&spec.offered_qos_profiles);
        let channel_metadata = BTreeMap::from([
            ("offered_qos_profiles".to_string(), qos_text),
            (
                "topic_type_hash".to_string(),
                spec.type_description_hash.clone(),
            ),
        ]);
        let mcap = self.mcap()?;
        // add_schema returns the existing id for an identical schema, so topics of one type share it.
        let schema_id = mcap
            .add_schema(&spec.type_name, encoding, spec.schema.as_bytes())
            .map_err(|e| self.mcap_err(e))?;
        let mcap = self.mcap()?;
        let channel_id = mcap
            .add_channel(schema_id, &spec.name, "cdr", &channel_metadata)
            .map_err(|e| self.mcap_err(e))?;
        self.chunk_bytes += 2 * RECORD_OVERHEAD
            + spec.schema.len() as u64
            + spec.type_name.len() as u64
            + spec.name.len() as u64
            + channel_metadata
                .iter()
                .map(|(k, v)| (k.len() + v.len()) as u64)
                .sum::<u64>()
            + 32;
        Ok(channel_id)
    }

    /// Writes one message: `cdr` is the serialized payload (with its encapsulation header),
    /// `log_time_ns` the receive time in nanoseconds since the epoch. The publish time is set
    /// to the log time.
    pub fn write(&mut self, topic: TopicId, log_time_ns: u64, cdr: &[u8]) -> Result<()> {
        self.write_with_publish_time(topic, log_time_ns, log_time_ns, cdr)
    }

    /// [`write`](Self::write) with a separate publish (send) time.
    pub fn write_with_publish_time(
        &mut self,
        topic: TopicId,
        log_time_ns: u64,
        publish_time_ns: u64,
        cdr: &[u8],
    ) -> Result<()> {
        let state = self
            .topics
            .get(topic.0)
            .ok_or(Error::UnknownTopic { id: topic.0 })?;
        let header = mcap::records::MessageHeader {
            channel_id: state.channel_id,
            // Per-topic sequence, as MCAP suggests; rosbag2 does not use it.
            sequence: state.count as u32,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        let mcap = self.mcap()?;
        mcap.write_to_known_channel(&header, cdr)
            .map_err(|e| self.mcap_err(e))?;
        self.topics[topic.0].count += 1;
        if self.chunk_span.bounds.is_none() {
            self.chunk_opened = Some(std::time::Instant::now());
        }
        self.chunk_span.add(log_time_ns);
        self.chunk_bytes += RECORD_OVERHEAD + MESSAGE_HEADER + cdr.len() as u64;
        self.after_write()
    }

    /// Adds the topic if it is new (see [`add_topic`](Self::add_topic)) and writes one message:
    /// the one-call form for a recorder that learns topics as messages arrive.
    pub fn write_message(&mut self, spec: &TopicSpec, log_time_ns: u64, cdr: &[u8]) -> Result<()> {
        let id = match self.by_name.get(&spec.name) {
            Some(&id) if self.topics[id.0].spec == *spec => id,
            _ => self.add_topic(spec.clone())?,
        };
        self.write(id, log_time_ns, cdr)
    }

    fn after_write(&mut self) -> Result<()> {
        let by_size = self.chunk_bytes > self.options.chunk_size;
        let by_time = match (self.options.max_chunk_duration_ns, self.chunk_span.bounds) {
            (Some(max), Some((a, b))) => b - a >= max,
            _ => false,
        };
        if by_size || by_time {
            self.flush()?;
        }
        Ok(())
    }

    /// Whether the current file has reached [`WriterOptions::max_file_size`] or
    /// [`WriterOptions::max_file_duration_ns`] (with its open chunk flushed).
    fn file_is_full(&self) -> Result<bool> {
        if let Some(max) = self.options.max_file_size {
            let size = std::fs::metadata(&self.mcap_path)
                .map_err(|e| Error::io(&self.mcap_path, "stat", e))?
                .len();
            if size >= max {
                return Ok(true);
            }
        }
        Ok(match (self.options.max_file_duration_ns, self.file_span.bounds) {
            (Some(max), Some((a, b))) => b - a >= max,
            _ => false,
        })
    }

    /// Finishes the current file and goes on in `<stem>_<index + 1>.mcap`, with every
    /// topic's schema and channel again (each file reads on its own, as rosbag2's do).
    fn next_file(&mut self) -> Result<()> {
        let finished = self.finish_file()?;
        self.closed_files.push(finished);
        self.file_name = format!("{}_{}.mcap", self.stem, self.closed_files.len());
        self.mcap_path = self.dir.join(&self.file_name);
        self.mcap = Some(open_mcap(&self.mcap_path, &self.options)?);
        self.file_span = Span::default();
        for i in 0..self.topics.len() {
            let spec = self.topics[i].spec.clone();
            self.topics[i].channel_id = self.add_channel(&spec)?;
        }
        self.close_chunk()
    }

    /// Writes the current file's last chunk, its rosbag2 metadata record (the bag as of
    /// now), its summary and footer; returns what `metadata.yaml` lists for it.
    fn finish_file(&mut self) -> Result<FileInformation> {
        let Some(mut mcap) = self.mcap.take() else {
            return Err(Error::WriterClosed {
                path: self.mcap_path.clone(),
            });
        };
        let mut span = self.flushed_span;
        span.merge(self.chunk_span);
        let mut file_span = self.file_span;
        file_span.merge(self.chunk_span);
        let metadata = self.build_metadata(|t| t.count, span, file_span);
        // rosbag2 also keeps its bag information inside the file, so a bare .mcap is self-describing.
        let record = mcap::records::Metadata {
            name: "rosbag2".into(),
            metadata: BTreeMap::from([(
                "serialized_metadata".to_string(),
                metadata.to_inner_yaml(),
            )]),
        };
        let result = mcap
            .write_metadata(&record)
            .and_then(|_| mcap.finish().map(|_| ()));
        if let Err(e) = result {
            return Err(self.mcap_err(e));
        }
        let buffered = mcap.into_inner();
        let file = buffered
            .into_inner()
            .map_err(|e| Error::io(&self.mcap_path, "write", e.into_error()))?;
        if self.options.sync_on_flush {
            file.sync_all()
                .map_err(|e| Error::io(&self.mcap_path, "sync", e))?;
        }
        for t in &mut self.topics {
            t.flushed = t.count;
        }
        self.flushed_span = span;
        self.file_span = file_span;
        self.chunk_span = Span::default();
        self.chunk_opened = None;
        self.chunk_bytes = 0;
        Ok(metadata.files.last().cloned().expect("the current file is listed"))
    }

    /// Closes the open chunk if its first message was written at least
    /// [`WriterOptions::max_chunk_duration_ns`] ago by this machine's clock. A recorder calls
    /// this on a timer, so that messages on a topic that has gone quiet are safe in the file
    /// within that bound even though no later message closes their chunk. The machine's
    /// clock, not the log times: with `use_sim_time` those are simulated time, which may
    /// run at any rate or stop. Returns whether it flushed.
    pub fn flush_if_open_too_long(&mut self) -> Result<bool> {
        let (Some(max), Some(opened)) = (self.options.max_chunk_duration_ns, self.chunk_opened) else {
            return Ok(false);
        };
        if opened.elapsed() < std::time::Duration::from_nanos(max) {
            return Ok(false);
        }
        self.flush()?;
        Ok(true)
    }

    /// Closes the open chunk, flushes the file (and syncs it if asked) and rewrites
    /// `metadata.yaml` to count what is now safely in the file; then goes on in the next
    /// file if this one has reached its split bound.
    pub fn flush(&mut self) -> Result<()> {
        self.close_chunk()?;
        if self.file_is_full()? {
            self.next_file()?;
        }
        Ok(())
    }

    /// [`flush`](Self::flush) without the split check.
    fn close_chunk(&mut self) -> Result<()> {
        let sync = self.options.sync_on_flush;
        let had_chunk = self.chunk_bytes > 0;
        let mcap = self.mcap()?;
        // Writer::flush closes the chunk (patching its header and writing its message indexes)
        // and flushes the BufWriter.
        mcap.flush().map_err(|e| self.mcap_err(e))?;
        if sync {
            let path = &self.mcap_path;
            // mcap's Writer gives no access to the File; fsync through a second handle syncs
            // the same inode.
            File::open(path)
                .and_then(|f| f.sync_data())
                .map_err(|e| Error::io(path, "sync", e))?;
        }
        if had_chunk {
            self.chunks += 1;
        }
        for t in &mut self.topics {
            t.flushed = t.count;
        }
        let chunk_span = std::mem::take(&mut self.chunk_span);
        self.chunk_opened = None;
        self.flushed_span.merge(chunk_span);
        self.file_span.merge(chunk_span);
        self.chunk_bytes = 0;
        self.write_metadata_yaml()
    }

    /// The bag information as of now: counting only messages in flushed chunks.
    pub fn metadata(&self) -> BagMetadata {
        self.build_metadata(|t| t.flushed, self.flushed_span, self.file_span)
    }

    /// The bag's metadata with `count` messages per topic and `span` of log times in all;
    /// `file_span` of them in the current file.
    fn build_metadata(&self, count: impl Fn(&TopicState) -> u64, span: Span, file_span: Span) -> BagMetadata {
        let (start, end) = span.bounds.unwrap_or((0, 0));
        let message_count: u64 = self.topics.iter().map(&count).sum();
        let starting_time = TimeSinceEpoch {
            nanoseconds_since_epoch: start,
        };
        let duration = Nanoseconds {
            nanoseconds: end - start,
        };
        BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap".into(),
            duration,
            starting_time,
            message_count,
            topics_with_message_count: self
                .topics
                .iter()
                .map(|t| TopicWithMessageCount {
                    topic_metadata: TopicMetadata {
                        name: t.spec.name.clone(),
                        type_name: t.spec.type_name.clone(),
                        serialization_format: "cdr".into(),
                        offered_qos_profiles: t.spec.offered_qos_profiles.clone(),
                        type_description_hash: t.spec.type_description_hash.clone(),
                    },
                    message_count: count(t),
                })
                .collect(),
            // MCAP chunk compression is the storage's own; rosbag2 compression is off.
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: self
                .closed_files
                .iter()
                .map(|f| f.path.clone())
                .chain([self.file_name.clone()])
                .collect(),
            files: self
                .closed_files
                .iter()
                .cloned()
                .chain([{
                    let (start, end) = file_span.bounds.unwrap_or((0, 0));
                    FileInformation {
                        path: self.file_name.clone(),
                        starting_time: TimeSinceEpoch {
                            nanoseconds_since_epoch: start,
                        },
                        duration: Nanoseconds { nanoseconds: end - start },
                        message_count: message_count
                            - self.closed_files.iter().map(|f| f.message_count).sum::<u64>(),
                    }
                }])
                .collect(),
            custom_data: self.options.custom_data.clone(),
            ros_distro: self.options.ros_distro.clone(),
        }
    }

    fn write_metadata_yaml(&self) -> Result<()> {
        self.metadata().write_atomically(&self.dir)
    }

    /// Writes the last chunk, the MCAP summary and footer, and the final `metadata.yaml`, and
    /// returns that metadata.
    pub fn finish(mut self) -> Result<BagMetadata> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<BagMetadata> {
        self.finish_file()?;
        let final_metadata = self.metadata();
        final_metadata.write_atomically(&self.dir)?;
        Ok(final_metadata)
    }
}

impl Drop for BagWriter {
    fn drop(&mut self) {
        if self.mcap.is_some() {
            // Best effort: an unfinished bag is still readable in lenient mode, so nothing is
            // lost by ignoring an error here. Call finish() to see it.
            let _ = self.finish_inner();
        }
    }
}
