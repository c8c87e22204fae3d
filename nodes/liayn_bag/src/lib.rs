//! rosbag2 MCAP bags, written and read: the storage layer for expert demonstrations.
//!
//! A bag is what `ros2 bag record -s mcap` (Jazzy) makes: a folder holding `metadata.yaml`
//! (rosbag2 bag information, version 9) and one `.mcap` file (profile `ros2`, `ros2msg`
//! schemas, CDR messages, zstd chunks, a summary with statistics). Bags written here open in
//! `ros2 bag`, Foxglove, the Python `mcap` and `rosbags` readers; bags from those open here.
//!
//! ```no_run
//! use liayn_bag::{ros2msg_schema, BagReader, BagWriter, ReadMode, TopicSpec, WriterOptions};
//!
//! # fn main() -> liayn_bag::Result<()> {
//! let mut bag = BagWriter::create("demos/episode_0", WriterOptions::default())?;
//! let chatter = bag.add_topic(TopicSpec::new(
//!     "/chatter",
//!     "std_msgs/msg/String",
//!     ros2msg_schema("string data", &[]),
//! ))?;
//! let cdr = liayn_bag::cdr::CdrWriter::new().string("hello").finish();
//! bag.write(chatter, 1_717_000_000_000_000_000, &cdr)?;
//! bag.finish()?;
//!
//! let bag = BagReader::open("demos/episode_0", ReadMode::Strict)?;
//! println!("{}", bag.info());
//! for msg in bag.messages() {
//!     let msg = msg?;
//!     println!("{} {} {} bytes", msg.log_time, msg.topic_name(), msg.data.len());
//! }
//! # Ok(())
//! # }
//! ```
//!
//! | module | purpose |
//! | --- | --- |
//! | [`writer`] | [`BagWriter`]: crash-safe writing (complete chunks survive a kill) |
//! | [`reader`] | [`BagReader`]: strict or lenient (recovering) reading, log-time order |
//! | [`reindex`] | [`reindex()`](reindex::reindex): a killed recording made whole for every reader |
//! | [`info`] | [`BagInfo`]: `ros2 bag info`-like summary |
//! | [`metadata`] | `metadata.yaml` (de)serialisation |
//! | [`qos`] | offered QoS profiles in rosbag2's YAML forms |
//! | [`schema`] | building the `ros2msg` schema text |
//! | [`cdr`] | minimal CDR encoding for tests and samples |
//!
//! No DDS here: recorder, player and demo loader nodes build on this crate.

pub mod cdr;
pub mod convert;
pub mod demos;
mod error;
pub mod info;
pub mod metadata;
pub mod qos;
pub mod reader;
mod records;
pub mod reindex;
pub mod schema;
pub mod writer;

pub use demos::{
    DemoBagWriter, DemoEpisode, DemoError, DemoOptions, DemoSet, DemoTransition, DemoWriterOptions,
    DimensionMismatch, EpisodeEnd, EpisodeRecord,
};
pub use error::{Error, Result};
pub use info::BagInfo;
pub use metadata::BagMetadata;
pub use qos::{QosOverride, QosProfile};
pub use reader::{
    BagMessage, BagReader, FileSummary, Messages, ReadMode, Schema, Topic, Truncation,
};
pub use schema::ros2msg_schema;
pub use writer::{BagWriter, ChunkCompression, TopicId, TopicSpec, WriterOptions};
