//! The recorder node: DDS topics into a rosbag2 MCAP bag, like `ros2 bag record -s mcap`.
//!
//! The node subscribes to the topics it is given (resolved against its namespace and
//! remapped, as any node's topics) or, with `all`, to every ROS topic it discovers, once a
//! publisher of the topic is discovered: the type comes from discovery, the publishers'
//! QoS become the topic's `offered_qos_profiles` and shape the subscription
//! ([`crate::qos`]). Messages are stored as they arrive, serialized bytes untouched
//! ([`crate::raw`]), with the log time the time DDS received them and the publish time the
//! publisher's source timestamp. With `use_sim_time` (as `ros2 bag record --use-sim-time`)
//! the log time is the newest `/clock` instead (0 before the first), so the bag plays at
//! the speed of the simulated robot, not at the speed the recorder happened to run.
//!
//! The schema of each type comes from `liayn_msgs`. A type it does not define is not
//! recorded (a warning names the topic and the type) unless `unknown_types` is
//! `empty_schema`: then it is recorded with an empty schema, which keeps the bytes, the
//! type name and the QoS, and which `ros2 bag play` and this crate's player replay, but
//! which tools that decode messages from the bag's schemas cannot decode.
//!
//! A signal (SIGINT, SIGTERM) stops the node and finishes the bag. A recorder killed
//! outright leaves its complete chunks readable: the bag writer closes a chunk at least
//! every second of log time ([`liayn_bag::writer`]), and the node closes the open chunk once
//! its first message is a second old even when no message follows, so a kill loses at most
//! the last ~1.1 s. `liayn bag reindex` makes such a bag whole for every reader.

use std::cell::RefCell;
use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures::FutureExt;
use liayn_bag::{BagWriter, ChunkCompression, TopicId, TopicSpec, WriterOptions};
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use liayn_ros::ros_args::RosArgs;
use liayn_ros::shutdown::Shutdown;

pub use crate::discovery::UnknownTypes;
use crate::discovery::{read_topic, SimClock, TopicSink, Topics, Wanted};
use crate::error::Result;
use crate::raw::RawMessage;

/// The node's name before remapping.
pub const NODE_NAME: &str = "recorder";

/// How often the node looks for new publishers.
const DISCOVERY_PERIOD: Duration = Duration::from_millis(100);

pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.extend([
        ParamDecl::new(
            "output",
            ParamValue::String(String::new()),
            "the bag folder to create (empty: rosbag2_YYYY_MM_DD-HH_MM_SS, UTC, here)",
        ),
        ParamDecl::new(
            "topics",
            ParamValue::StringArray(Vec::new()),
            "topics to record, resolved against the node's namespace and remapped",
        ),
        ParamDecl::new(
            "all",
            ParamValue::Bool(false),
            "record every ROS topic discovered (instead of `topics`)",
        ),
        ParamDecl::new(
            "unknown_types",
            ParamValue::String("skip".into()),
            "a type liayn_msgs does not define: `skip` it or record it with an `empty_schema`",
        ),
        ParamDecl::new(
            "custom_data",
            ParamValue::StringArray(Vec::new()),
            "KEY=VALUE pairs stored as custom_data in metadata.yaml (ros2 bag record --custom-data)",
        ),
        ParamDecl::new(
            "compression",
            ParamValue::String("zstd".into()),
            "MCAP chunk compression: zstd, lz4 or none",
        ),
        ParamDecl::new(
            "progress_period",
            ParamValue::Double(2.0),
            "seconds between progress lines (0: none)",
        ),
        ParamDecl::new(
            "max_bag_size",
            ParamValue::Integer(0),
            "go on in the next file (<bag>_1.mcap, ...) once one holds this many bytes (ros2 bag record -b; 0: one file)",
        ),
        ParamDecl::new(
            "max_bag_duration",
            ParamValue::Double(0.0),
            "go on in the next file once one spans this many seconds of log time (ros2 bag record -d; 0: no bound)",
        ),
        crate::qos::overrides_declaration(),
    ]);
    d
}

/// The parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordConfig {
    pub output: PathBuf,
    /// Topic names as given (before resolution); empty with `all`.
    pub topics: Vec<String>,
    pub all: bool,
    pub unknown_types: UnknownTypes,
    pub compression: ChunkCompression,
    pub progress_period: f64,
    pub custom_data: BTreeMap<String, String>,
    /// Split bounds of each file: bytes and nanoseconds of log time.
    pub max_file_size: Option<u64>,
    pub max_file_duration_ns: Option<u64>,
    /// Per-topic QoS policies that replace the chosen ones.
    pub qos_overrides: BTreeMap<String, liayn_bag::QosOverride>,
}

/// The value of a string-array parameter.
pub(crate) fn string_array(p: &Params, key: &str) -> Vec<String> {
    p.iter()
        .find_map(|(k, v)| match v {
            ParamValue::StringArray(items) if k == key => Some(items.clone()),
            _ => None,
        })
        .unwrap_or_default()
}

impl RecordConfig {
    pub fn from_params(p: &Params) -> Result<RecordConfig, ParamError> {
        let topics = string_array(p, "topics");
        let all = p.get_bool("all");
        if topics.is_empty() && !all {
            return Err(p.invalid(
                "topics",
                "name the topics to record, or record all of them (`all`, --all)",
            ));
        }
        if !topics.is_empty() && all {
            return Err(p.invalid("all", "give either topics or `all`, not both"));
        }
        let unknown_types = match p.get_str("unknown_types") {
            "skip" => UnknownTypes::Skip,
            "empty_schema" => UnknownTypes::EmptySchema,
            _ => return Err(p.invalid("unknown_types", "must be `skip` or `empty_schema`")),
        };
        let compression = match p.get_str("compression") {
            "zstd" => ChunkCompression::Zstd,
            "lz4" => ChunkCompression::Lz4,
            "none" => ChunkCompression::None,
            _ => return Err(p.invalid("compression", "must be `zstd`, `lz4` or `none`")),
        };
        let progress_period = p.get_f64("progress_period");
        if !(progress_period.is_finite() && progress_period >= 0.0) {
            return Err(p.invalid("progress_period", "must be a finite number >= 0"));
        }
        let max_file_size = match p.get_i64("max_bag_size") {
            0 => None,
            n if n > 0 => Some(n as u64),
            _ => return Err(p.invalid("max_bag_size", "must be a number of bytes >= 0")),
        };
        let seconds = p.get_f64("max_bag_duration");
        if !(seconds.is_finite() && seconds >= 0.0) {
            return Err(p.invalid("max_bag_duration", "must be a finite number of seconds >= 0"));
        }
        let max_file_duration_ns = (seconds > 0.0).then(|| (seconds * 1e9) as u64);
        let output = match p.get_str("output") {
            "" => PathBuf::from(default_bag_name(std::time::SystemTime::now())),
            path => PathBuf::from(path),
        };
        let mut custom_data = BTreeMap::new();
        for pair in string_array(p, "custom_data") {
            match pair.split_once('=') {
                Some((k, v)) if !k.is_empty() => {
                    custom_data.insert(k.to_owned(), v.to_owned());
                }
                _ => {
                    return Err(p.invalid(
                        "custom_data",
                        format!("`{pair}` is not KEY=VALUE"),
                    ))
                }
            }
        }
        Ok(RecordConfig {
            qos_overrides: crate::qos::overrides_from_params(p)?,
            custom_data,
            output,
            topics,
            all,
            unknown_types,
            compression,
            progress_period,
            max_file_size,
            max_file_duration_ns,
        })
    }
}

/// `rosbag2_YYYY_MM_DD-HH_MM_SS` for `now` in UTC, the name `ros2 bag record` gives a bag.
pub fn default_bag_name(now: std::time::SystemTime) -> String {
    let secs = now
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    let (year, month, day) = liayn_bag::info::civil_date(days);
    format!(
        "rosbag2_{year:04}_{month:02}_{day:02}-{:02}_{:02}_{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// One recorded topic in the summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicCount {
    pub name: String,
    pub type_name: String,
    pub messages: u64,
}

/// What a recording did.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSummary {
    pub bag: PathBuf,
    pub topics: Vec<TopicCount>,
    /// Topics seen but not recorded, with why.
    pub skipped: Vec<(String, String)>,
    /// Wall-clock seconds from the start to the stop.
    pub seconds: f64,
}

impl RecordSummary {
    pub fn messages(&self) -> u64 {
        self.topics.iter().map(|t| t.messages).sum()
    }

    /// `summary: ...` and a `topic: ...` line per topic, `key=value` pairs for scripts.
    pub fn report(&self) -> String {
        let mut out = format!(
            "summary: bag={} messages={} topics={} seconds={:.3}\n",
            self.bag.display(),
            self.messages(),
            self.topics.len(),
            self.seconds
        );
        for t in &self.topics {
            out.push_str(&format!(
                "topic: {} type={} messages={}\n",
                t.name, t.type_name, t.messages
            ));
        }
        out
    }
}

/// The bag and the counts, shared by the topic tasks.
struct Recording {
    bag: Option<BagWriter>,
    topics: Vec<(TopicId, TopicCount)>,
    /// The first write error; it stops the recording.
    failed: Option<liayn_bag::Error>,
    shutdown: Shutdown,
    /// Messages written so far, for a caller in the same process that waits for them.
    written: Option<Arc<AtomicU64>>,
}

impl TopicSink for Recording {
    fn add_topic(&mut self, spec: TopicSpec) -> Result<Option<usize>> {
        let Some(bag) = self.bag.as_mut() else {
            // Only after the run, when the bag is being finished.
            return Ok(None);
        };
        let count = TopicCount {
            name: spec.name.clone(),
            type_name: spec.type_name.clone(),
            messages: 0,
        };
        let id = bag.add_topic(spec)?;
        self.topics.push((id, count));
        Ok(Some(self.topics.len() - 1))
    }

    fn topic_name(&self, index: usize) -> String {
        self.topics
            .get(index)
            .map(|(_, t)| t.name.clone())
            .unwrap_or_default()
    }

    fn store(&mut self, index: usize, msg: &RawMessage, log_time: u64, publish_time: u64) {
        if self.failed.is_some() {
            return;
        }
        let (Some(bag), Some((id, count))) = (self.bag.as_mut(), self.topics.get_mut(index)) else {
            return;
        };
        match bag.write_with_publish_time(*id, log_time, publish_time, &msg.to_cdr()) {
            Ok(()) => {
                count.messages += 1;
                if let Some(w) = &self.written {
                    w.fetch_add(1, Ordering::Relaxed);
                }
            }
            Err(e) => {
                tracing::error!("recording stops: {e}");
                self.failed = Some(e);
                self.shutdown.request();
            }
        }
    }

}

impl Recording {
    /// Closes the open chunk once it is a chunk period old, so a kill loses at most that much
    /// of a topic that went quiet (the writer closes chunks on writes; this is the timer).
    fn flush_quiet_chunk(&mut self) {
        if self.failed.is_some() {
            return;
        }
        let Some(bag) = self.bag.as_mut() else { return };
        if let Err(e) = bag.flush_if_open_too_long() {
            tracing::error!("recording stops: {e}");
            self.failed = Some(e);
            self.shutdown.request();
        }
    }

    fn progress(&self) -> String {
        let total: u64 = self.topics.iter().map(|(_, t)| t.messages).sum();
        let per_topic: Vec<String> = self
            .topics
            .iter()
            .map(|(_, t)| format!("{} {}", t.name, t.messages))
            .collect();
        format!("{total} messages: {}", per_topic.join(", "))
    }
}

/// Runs the recorder until a signal asks it to stop (or writing the bag fails).
pub fn run_node(setup: NodeSetup) -> Result<RecordSummary> {
    record(setup, None)
}

/// [`run_node`], counting the messages written into `written` as they land, so that a
/// caller composing it with the publishers can stop it once everything is in the bag.
pub fn run_node_counting(setup: NodeSetup, written: Arc<AtomicU64>) -> Result<RecordSummary> {
    record(setup, Some(written))
}

fn record(setup: NodeSetup, written: Option<Arc<AtomicU64>>) -> Result<RecordSummary> {
    let config = RecordConfig::from_params(&setup.params)?;
    let options = WriterOptions {
        compression: config.compression,
        custom_data: config.custom_data.clone(),
        max_file_size: config.max_file_size,
        max_file_duration_ns: config.max_file_duration_ns,
        ..WriterOptions::default()
    };
    // The bag first: a folder that exists fails before anything joins the graph.
    let bag = BagWriter::create(&config.output, options)?;
    let bag_path = bag.path().to_path_buf();
    let (context, mut node) = setup.create_node()?;
    let wanted = config
        .topics
        .iter()
        .map(|t| node.resolve(t))
        .collect::<Result<BTreeSet<_>, _>>()?;
    let sim_clock = if setup.params.get_bool("use_sim_time") {
        Some(Rc::new(SimClock::new(&mut node)?))
    } else {
        None
    };
    let participant = context.domain_participant();
    let recording = Rc::new(RefCell::new(Recording {
        bag: Some(bag),
        topics: Vec::new(),
        failed: None,
        shutdown: setup.shutdown.clone(),
        written,
    }));
    tracing::info!(
        "{} on {} (domain {}): recording {} into {}",
        NODE_NAME,
        node.fully_qualified_name(),
        context.domain_id(),
        if config.all {
            "every topic".to_owned()
        } else {
            wanted.iter().cloned().collect::<Vec<_>>().join(", ")
        },
        bag_path.display()
    );
    let spinning = node.start_spinner()?;
    let wanted = Wanted {
        all: config.all,
        names: wanted,
        unknown_types: config.unknown_types,
        qos_overrides: config.qos_overrides.clone(),
        verb: "recording",
        unknown_types_hint: " (record it anyway with unknown_types:=empty_schema, \
                             --unknown-types empty_schema)",
    };
    let mut graph = Topics::new(&mut node, participant, wanted)?;

    let started = Instant::now();
    // The readers are tasks of this thread (they share the recording); dropping the set
    // cancels them.
    let readers = tokio::task::LocalSet::new();
    let shutdown = setup.shutdown.clone();
    let result: Result<()> = spinning.run(readers.run_until(async {
        let stop = shutdown.wait().fuse();
        futures::pin_mut!(stop);
        let mut last_progress = Instant::now();
        loop {
            for found in graph.discover() {
                // None: the bag is being finished.
                let Some(index) = recording.borrow_mut().add_topic(found.spec.clone())? else {
                    break;
                };
                let reader = graph.take(&found)?;
                tokio::task::spawn_local(read_topic(reader, index, recording.clone(), sim_clock.clone()));
            }
            recording.borrow_mut().flush_quiet_chunk();
            if recording.borrow().failed.is_some() {
                return Ok(());
            }
            let period = config.progress_period;
            if period > 0.0 && last_progress.elapsed().as_secs_f64() >= period {
                tracing::info!("{}", recording.borrow().progress());
                last_progress = Instant::now();
            }
            futures::select! {
                () = stop => return Ok(()),
                _ = FutureExt::fuse(tokio::time::sleep(DISCOVERY_PERIOD)) => {}
            }
        }
    }));
    // The readers go first, then the bag is finished, then the node and the participant.
    drop(readers);
    let seconds = started.elapsed().as_secs_f64();
    let skipped = std::mem::take(&mut graph.skipped);
    drop(graph);
    let mut rec = recording.borrow_mut();
    let finished = rec.bag.take().map(BagWriter::finish);
    let failed = rec.failed.take();
    let topics: Vec<TopicCount> = rec.topics.iter().map(|(_, t)| t.clone()).collect();
    drop(rec);
    tracing::info!("stopped: {}", recording.borrow().progress());
    drop(sim_clock);
    spinning.finish(node);
    drop(context);
    result?;
    if let Some(e) = failed {
        return Err(e.into());
    }
    if let Some(finished) = finished {
        finished?;
    }
    Ok(RecordSummary {
        bag: bag_path,
        topics,
        skipped,
        seconds,
    })
}

/// Command-line arguments of `liayn record`: shorthands for the node's parameters.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Topics to record (parameter `topics`).
    pub topics: Vec<String>,
    /// Record every topic discovered (parameter `all`).
    #[arg(short = 'a', long)]
    pub all: bool,
    /// The bag folder to create (parameter `output`; default rosbag2_<date>-<time>).
    #[arg(short = 'o', long)]
    pub output: Option<String>,
    /// `skip` types liayn_msgs does not define, or record them with an `empty_schema`
    /// (parameter `unknown_types`).
    #[arg(long)]
    pub unknown_types: Option<String>,
    /// MCAP chunk compression: zstd, lz4 or none (parameter `compression`).
    #[arg(long)]
    pub compression: Option<String>,
    /// KEY=VALUE stored as custom_data in metadata.yaml; repeatable (parameter `custom_data`).
    #[arg(long, value_name = "KEY=VALUE")]
    pub custom_data: Vec<String>,
    /// Go on in the next file once one holds this many bytes (parameter `max_bag_size`).
    #[arg(short = 'b', long, value_name = "BYTES")]
    pub max_bag_size: Option<i64>,
    /// Go on in the next file once one spans this many seconds (parameter `max_bag_duration`).
    #[arg(short = 'd', long, value_name = "SECONDS")]
    pub max_bag_duration: Option<f64>,
    /// Stamp messages with the newest /clock (parameter `use_sim_time`).
    #[arg(long)]
    pub use_sim_time: bool,
    /// A YAML file of per-topic QoS policies to subscribe with (parameter
    /// `qos_profile_overrides_path`).
    #[arg(long, value_name = "FILE")]
    pub qos_profile_overrides_path: Option<String>,
}

/// Runs the recorder with command-line arguments `args` and the ROS arguments `ros`.
pub fn run(args: Args, ros: RosArgs) -> Result<RecordSummary> {
    let mut flags = Vec::new();
    if !args.topics.is_empty() {
        flags.push(("topics", "TOPICS", ParamValue::StringArray(args.topics)));
    }
    if args.all {
        flags.push(("all", "--all", ParamValue::Bool(true)));
    }
    if let Some(output) = args.output {
        flags.push(("output", "--output", ParamValue::String(output)));
    }
    if let Some(u) = args.unknown_types {
        flags.push(("unknown_types", "--unknown-types", ParamValue::String(u)));
    }
    if let Some(c) = args.compression {
        flags.push(("compression", "--compression", ParamValue::String(c)));
    }
    if let Some(b) = args.max_bag_size {
        flags.push(("max_bag_size", "--max-bag-size", ParamValue::Integer(b)));
    }
    if let Some(d) = args.max_bag_duration {
        flags.push(("max_bag_duration", "--max-bag-duration", ParamValue::Double(d)));
    }
    if args.use_sim_time {
        flags.push(("use_sim_time", "--use-sim-time", ParamValue::Bool(true)));
    }
    if let Some(path) = args.qos_profile_overrides_path {
        flags.push((crate::qos::OVERRIDES_KEY, "--qos-profile-overrides-path", ParamValue::String(path)));
    }
    if !args.custom_data.is_empty() {
        flags.push((
            "custom_data",
            "--custom-data",
            ParamValue::StringArray(args.custom_data),
        ));
    }
    let setup = NodeSetup::new(NODE_NAME, declarations(), ros, &flags)?;
    run_node(setup)
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_ros::ros_args::split_ros_args;

    fn config(extra: &str) -> Result<RecordConfig, ParamError> {
        let (_, ros) = split_ros_args(format!("--ros-args {extra}").split_whitespace()).unwrap();
        let p = Params::resolve("/recorder", NODE_NAME, declarations(), &ros, &[])?;
        RecordConfig::from_params(&p)
    }

    #[test]
    fn parameters_are_checked_with_the_key_named() {
        let c = config("-p all:=true -p output:=/tmp/x").unwrap();
        assert!(c.all && c.topics.is_empty());
        assert_eq!(c.output, PathBuf::from("/tmp/x"));
        assert_eq!(c.unknown_types, UnknownTypes::Skip);
        assert_eq!(c.compression, ChunkCompression::Zstd);
        let c = config("-p topics:=[/a,b] -p compression:=none -p unknown_types:=empty_schema")
            .unwrap();
        assert_eq!(c.topics, ["/a", "b"]);
        assert_eq!(c.compression, ChunkCompression::None);
        assert_eq!(c.unknown_types, UnknownTypes::EmptySchema);
        assert!(c.output.to_string_lossy().starts_with("rosbag2_"));
        for (args, key) in [
            ("", "`topics`"),
            ("-p all:=true -p topics:=[/a]", "`all`"),
            ("-p all:=true -p compression:=brotli", "`compression`"),
            ("-p all:=true -p unknown_types:=guess", "`unknown_types`"),
            ("-p all:=true -p progress_period:=-1.0", "`progress_period`"),
        ] {
            let err = config(args).unwrap_err().to_string();
            assert!(err.contains(key), "{args}: {err}");
        }
    }

    #[test]
    fn bag_names_are_dated_like_ros2_bag() {
        let t = std::time::UNIX_EPOCH + Duration::from_secs(1_709_210_096); // 2024-02-29T12:34:56Z
        assert_eq!(default_bag_name(t), "rosbag2_2024_02_29-12_34_56");
        assert_eq!(
            default_bag_name(std::time::UNIX_EPOCH),
            "rosbag2_1970_01_01-00_00_00"
        );
    }
}
