//! The one error type of this crate.
//!
//! Every variant names the file it is about, so a message printed by a tool (`liayn bag info`)
//! tells the user which file is bad and what is wrong with it without a backtrace.

use std::path::PathBuf;

/// Errors from writing or reading a bag.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// An operating-system I/O call failed.
    #[error("{path}: cannot {action}: {source}")]
    Io {
        path: PathBuf,
        action: &'static str,
        #[source]
        source: std::io::Error,
    },

    /// The path given to the reader does not exist.
    #[error("{path}: no such file or directory")]
    NotFound { path: PathBuf },

    /// The file has no bytes at all.
    #[error("{path}: file is empty (0 bytes), not an MCAP file")]
    EmptyFile { path: PathBuf },

    /// The file does not start with the MCAP magic bytes.
    #[error("{path}: not an MCAP file (starts with {found} instead of the MCAP magic)")]
    NotMcap { path: PathBuf, found: String },

    /// The MCAP header names a profile other than `ros2`.
    #[error("{path}: MCAP profile is {profile:?}; a rosbag2 file has profile \"ros2\"")]
    UnsupportedProfile { path: PathBuf, profile: String },

    /// A schema is in an encoding that rosbag2 does not write (`ros2msg` or `ros2idl`).
    #[error(
        "{path}: topic {topic} has schema {schema:?} in encoding {encoding:?}; \
         only ros2msg and ros2idl schemas are supported"
    )]
    UnsupportedSchemaEncoding {
        path: PathBuf,
        topic: String,
        schema: String,
        encoding: String,
    },

    /// A channel carries messages in an encoding other than CDR.
    #[error("{path}: topic {topic} has message encoding {encoding:?}; only cdr is supported")]
    UnsupportedMessageEncoding {
        path: PathBuf,
        topic: String,
        encoding: String,
    },

    /// The file ends before the MCAP structure does: a writer was killed or a copy was cut.
    /// Open with [`ReadMode::Lenient`](crate::ReadMode::Lenient) to read the complete chunks.
    #[error(
        "{path}: truncated at byte {offset} of {file_size}: {detail} ({})",
        recover_hint(*.complete_chunks)
    )]
    Truncated {
        path: PathBuf,
        offset: u64,
        file_size: u64,
        detail: String,
        complete_chunks: usize,
    },

    /// The bytes are all there but do not form valid MCAP.
    #[error("{path}: corrupt at byte {offset}: {detail}")]
    Corrupt {
        path: PathBuf,
        offset: u64,
        detail: String,
    },

    /// A bag folder without `metadata.yaml`.
    #[error(
        "{dir}: no metadata.yaml in this folder, so it is not a rosbag2 bag \
         (open the .mcap file itself, or use lenient/recover mode)"
    )]
    MissingMetadata { dir: PathBuf },

    /// `metadata.yaml` could not be parsed as rosbag2 bag information.
    #[error("{path}: invalid rosbag2 metadata: {detail}")]
    BadMetadata { path: PathBuf, detail: String },

    /// `metadata.yaml` is of a version this crate does not know.
    #[error(
        "{path}: rosbag2 metadata version {version} is not supported (this reader knows 1 to 9)"
    )]
    UnsupportedMetadataVersion { path: PathBuf, version: i64 },

    /// The bag's storage or compression is one this crate does not read.
    #[error("{path}: {what} is not supported (this reader reads uncompressed-mode mcap bags)")]
    UnsupportedStorage { path: PathBuf, what: String },

    /// `metadata.yaml` lists a data file that is not there.
    #[error("{bag}: metadata.yaml lists {file:?}, which does not exist")]
    MissingBagFile { bag: PathBuf, file: String },

    /// `metadata.yaml` and the data file disagree.
    #[error("{metadata}: disagrees with {file}: {detail}")]
    MetadataMismatch {
        metadata: PathBuf,
        file: PathBuf,
        detail: String,
    },

    /// The MCAP library refused a write.
    #[error("{path}: MCAP write failed: {source}")]
    Mcap {
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },

    /// The writer's target folder exists and is not empty.
    #[error("{path}: already exists and is not empty; a bag is written into a new folder")]
    BagExists { path: PathBuf },

    /// A topic was added twice with different types, schemas or QoS.
    #[error("topic {topic} is already in the bag as {existing_type}; cannot add it as {new_type}")]
    TopicConflict {
        topic: String,
        existing_type: String,
        new_type: String,
    },

    /// A topic or type name the writer cannot record.
    #[error("invalid {what} {name:?}: {reason}")]
    InvalidName {
        what: &'static str,
        name: String,
        reason: &'static str,
    },

    /// A [`TopicId`](crate::TopicId) that this writer did not hand out.
    #[error("topic id {id} was not returned by this writer's add_topic")]
    UnknownTopic { id: usize },

    /// A topic filter names a topic the bag does not have.
    #[error("{path}: no topic {topic} in this bag (topics: {known})")]
    NoSuchTopic {
        path: PathBuf,
        topic: String,
        known: String,
    },

    /// The writer was used after [`BagWriter::finish`](crate::BagWriter::finish) or after a
    /// failed write.
    #[error("{path}: cannot reindex: {detail}")]
    CannotReindex { path: PathBuf, detail: String },

    #[error("{path}: the writer is closed (finished, or failed earlier)")]
    WriterClosed { path: PathBuf },
}

fn recover_hint(complete_chunks: usize) -> String {
    match complete_chunks {
        0 => "no complete chunk to recover".into(),
        n => format!("open in lenient/recover mode to read the {n} complete chunk(s)"),
    }
}

/// This crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub(crate) fn io(
        path: impl Into<PathBuf>,
        action: &'static str,
        source: std::io::Error,
    ) -> Self {
        Error::Io {
            path: path.into(),
            action,
            source,
        }
    }
}
