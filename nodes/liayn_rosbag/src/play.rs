//! The player node: a rosbag2 MCAP bag back onto DDS, like `ros2 bag play`.
//!
//! Any rosbag2 MCAP bag the reader of [`liayn_bag`] opens plays: ours, `ros2 bag record`'s,
//! `rosbags`'. Each topic (all, or those of `topics`) gets a publisher of its type with the
//! QoS its original publishers offered ([`crate::qos::playback_qos`]), on its name after
//! remapping (`-r from:=to`, `--remap`). Messages go out in log-time order, each when the
//! wall clock has moved on from the start by its log time's distance from the bag's
//! start, divided by `rate`; their bytes are sent as stored ([`crate::raw`]), the message
//! types need not be known. With `clock_frequency` above 0 the node also publishes
//! `rosgraph_msgs/Clock` on `/clock` at that rate: the bag time that playback has reached.
//!
//! Before playing, the node can wait until every topic has a matched subscription
//! (`wait_for_subscribers`, followed by [`DISCOVERY_GRACE`]) and then for `delay` seconds,
//! so that subscribers started together with it do not miss the first messages of a
//! volatile topic: a reader that a writer has matched may not yet have matched the writer. After the last message it
//! waits (up to a second per topic) for reliable subscribers to acknowledge, then stays
//! half a second more (`LINGER` says why).
//!
//! A bag that cannot be opened or read (missing, empty, truncated, not MCAP, corrupt) is an
//! error that names the file and what is wrong with it, before anything joins the graph;
//! with `recover` a truncated bag plays its complete chunks.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use futures::future::FusedFuture;
use futures::FutureExt;
use liayn_bag::{BagReader, ReadMode};
use liayn_msgs::builtin_interfaces::Time;

/// How long the player waits after every topic has matched a subscriber. Matching is
/// one-sided: our writer has seen the reader, but the reader's participant may not yet
/// have processed our writer's announcement, and a volatile reader (Cyclone DDS's, seen in
/// CI) then drops the samples sent before it did. Discovery on loopback settles well
/// within this.
pub const DISCOVERY_GRACE: Duration = Duration::from_millis(500);
use liayn_msgs::rosgraph_msgs::Clock;
use liayn_ros::launch::NodeSetup;
use liayn_ros::names::to_ros2_name;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use liayn_ros::qos as node_qos;
use liayn_ros::ros_args::{RemapRule, RosArgs};
use ros2_client::{MessageTypeName, Publisher};

use crate::error::{Error, Result};
use crate::qos::{describe, playback_qos, with_override};
use crate::raw::{split_ros_type, RawMessage, RawWriter, WriteFailure};
use crate::record::string_array;

/// The node's name before remapping.
pub const NODE_NAME: &str = "player";

/// How long the node waits, after the last message, for each reliable topic's readers to
/// acknowledge.
const ACK_WAIT: Duration = Duration::from_secs(1);

/// How long the node then stays on the graph. A rustdds reader stops handing out the
/// samples of a writer that has left, even those it received and acknowledged but was not
/// asked for yet; this gives readers that poll time to take the last messages.
const LINGER: Duration = Duration::from_millis(500);

pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.extend([
        ParamDecl::new(
            "bag",
            ParamValue::String(String::new()),
            "the bag to play: a bag folder, its metadata.yaml, or an .mcap file",
        ),
        ParamDecl::new(
            "rate",
            ParamValue::Double(1.0),
            "playback speed: 1.0 is as recorded, 2.0 twice as fast",
        ),
        ParamDecl::new(
            "loop",
            ParamValue::Bool(false),
            "start again from the beginning after the last message",
        ),
        ParamDecl::new(
            "clock_frequency",
            ParamValue::Double(0.0),
            "publish the bag time on /clock this many times per second (0: not at all)",
        ),
        ParamDecl::new(
            "topics",
            ParamValue::StringArray(Vec::new()),
            "play only these topics of the bag (empty: all)",
        ),
        ParamDecl::new(
            "delay",
            ParamValue::Double(0.0),
            "seconds to wait before the first message",
        ),
        ParamDecl::new(
            "wait_for_subscribers",
            ParamValue::Bool(false),
            "before playing, wait until every topic has a matched subscription",
        ),
        ParamDecl::new(
            "recover",
            ParamValue::Bool(false),
            "play the complete chunks of a truncated bag (a killed recording)",
        ),
        crate::qos::overrides_declaration(),
    ]);
    d
}

/// The parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct PlayConfig {
    pub bag: PathBuf,
    pub rate: f64,
    pub looped: bool,
    pub clock_frequency: f64,
    pub topics: Vec<String>,
    pub delay: f64,
    pub wait_for_subscribers: bool,
    pub mode: ReadMode,
    /// Per-topic QoS policies that replace the recorded ones (bag topic names).
    pub qos_overrides: std::collections::BTreeMap<String, liayn_bag::QosOverride>,
}

impl PlayConfig {
    pub fn from_params(p: &Params) -> Result<PlayConfig, ParamError> {
        let bag = p.get_str("bag");
        if bag.is_empty() {
            return Err(p.invalid("bag", "name the bag to play"));
        }
        let rate = p.get_f64("rate");
        if !(rate.is_finite() && rate > 0.0) {
            return Err(p.invalid("rate", "must be a finite number > 0"));
        }
        let non_negative = |key: &str| p.get_non_negative(key);
        Ok(PlayConfig {
            bag: PathBuf::from(bag),
            rate,
            looped: p.get_bool("loop"),
            clock_frequency: non_negative("clock_frequency")?,
            topics: string_array(p, "topics"),
            delay: non_negative("delay")?,
            wait_for_subscribers: p.get_bool("wait_for_subscribers"),
            mode: if p.get_bool("recover") {
                ReadMode::Lenient
            } else {
                ReadMode::Strict
            },
            qos_overrides: crate::qos::overrides_from_params(p)?,
        })
    }
}

/// One played topic in the summary.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PlayedTopic {
    /// The name in the bag.
    pub name: String,
    /// The name it was published on, after remapping.
    pub published_as: String,
    pub type_name: String,
    pub messages: u64,
}

/// What a playback did.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaySummary {
    pub topics: Vec<PlayedTopic>,
    /// Passes over the bag that reached its end.
    pub loops: u64,
    pub clock_ticks: u64,
    /// Wall-clock seconds from the first message to the end.
    pub seconds: f64,
    /// Whether a signal stopped playback before the end.
    pub interrupted: bool,
}

impl PlaySummary {
    pub fn messages(&self) -> u64 {
        self.topics.iter().map(|t| t.messages).sum()
    }

    /// `summary: ...` and a `topic: ...` line per topic, `key=value` pairs for scripts.
    pub fn report(&self) -> String {
        let mut out = format!(
            "summary: messages={} loops={} clock_ticks={} seconds={:.3} interrupted={}\n",
            self.messages(),
            self.loops,
            self.clock_ticks,
            self.seconds,
            self.interrupted
        );
        for t in &self.topics {
            out.push_str(&format!(
                "topic: {} published_as={} type={} messages={}\n",
                t.name, t.published_as, t.type_name, t.messages
            ));
        }
        out
    }
}

/// A played topic: its writer and counts.
struct Output {
    writer: RawWriter,
    reliable: bool,
    played: PlayedTopic,
}

/// `/clock` while playing: the bag time reached, every `period`.
struct ClockOut {
    publisher: Publisher<Clock>,
    period: Duration,
    next: Instant,
    ticks: u64,
}

/// The bag time (ns) that playback started at `start` at `rate` from `bag_start` has
/// reached at `now`.
fn bag_time_at(bag_start: u64, start: Instant, rate: f64, now: Instant) -> u64 {
    let wall = now.saturating_duration_since(start).as_nanos() as f64;
    bag_start.saturating_add((wall * rate) as u64)
}

/// When a message logged at `log_time` is due.
fn due_at(bag_start: u64, start: Instant, rate: f64, log_time: u64) -> Instant {
    let offset = log_time.saturating_sub(bag_start) as f64 / rate;
    start + Duration::from_nanos(offset as u64)
}

/// Where a pass over the bag is: its start in bag time and on the wall clock.
struct Pass {
    bag_start: u64,
    bag_end: u64,
    start: Instant,
    rate: f64,
}

impl ClockOut {
    fn tick(&mut self, pass: &Pass, now: Instant) {
        let t = bag_time_at(pass.bag_start, pass.start, pass.rate, now).min(pass.bag_end);
        let clock = Clock {
            clock: Time::from_nanos(i64::try_from(t).unwrap_or(i64::MAX)),
        };
        // A slow /clock reader must not hold playback up: a tick it misses is replaced by
        // the next one.
        if self.publisher.publish(clock).is_ok() {
            self.ticks += 1;
        }
        self.next += self.period;
        if self.next < now {
            self.next = now + self.period;
        }
    }
}

/// Waits until `due`, publishing clock ticks on the way; false if asked to stop first.
async fn wait_until<S>(
    due: Instant,
    clock: &mut Option<ClockOut>,
    pass: &Pass,
    mut stop: &mut S,
) -> bool
where
    S: FusedFuture<Output = ()> + Unpin,
{
    loop {
        let now = Instant::now();
        if let Some(c) = clock.as_mut() {
            if c.next <= now {
                c.tick(pass, now);
            }
        }
        if now >= due {
            return true;
        }
        let wake = clock.as_ref().map_or(due, |c| c.next.min(due));
        futures::select! {
            _ = FutureExt::fuse(tokio::time::sleep_until(wake.into())) => {}
            () = stop => return false,
        }
    }
}

/// Sends `msg`; a reliable topic waits for room as long as it takes (or until a stop).
fn publish(out: &mut Output, msg: RawMessage, stop_requested: &dyn Fn() -> bool) -> Result<bool> {
    let mut msg = msg;
    let mut waited = 0u32;
    loop {
        match out.writer.write(msg, rustdds::Timestamp::now()) {
            Ok(()) => {
                out.played.messages += 1;
                return Ok(true);
            }
            Err(WriteFailure::WouldBlock(back)) if out.reliable && !stop_requested() => {
                waited += 1;
                if waited == 10 {
                    tracing::warn!(
                        "{}: a reliable subscriber has not acknowledged for a second; waiting",
                        out.played.published_as
                    );
                }
                msg = back;
            }
            // A best-effort writer does not block; a stop gives up the message.
            Err(WriteFailure::WouldBlock(_)) => return Ok(false),
            Err(WriteFailure::Failed(reason)) => {
                return Err(Error::Publish {
                    topic: out.played.published_as.clone(),
                    reason,
                })
            }
        }
    }
}

/// The bag of `config`, its warnings and truncations logged, and the topics to play (the
/// names checked now; the message iterator is made for each pass).
fn open_bag(config: &PlayConfig) -> Result<(BagReader, Vec<String>)> {
    let bag = BagReader::open(&config.bag, config.mode)?;
    for w in bag.warnings() {
        tracing::warn!("{w}");
    }
    for t in bag.truncations() {
        tracing::warn!(
            "{}: truncated at byte {} of {}; playing the {} complete chunk(s)",
            t.file.display(),
            t.offset,
            t.file_size,
            t.complete_chunks
        );
    }
    let selected: Vec<String> = if config.topics.is_empty() {
        bag.topics().iter().map(|t| t.name.clone()).collect()
    } else {
        let wanted: Vec<&str> = config.topics.iter().map(String::as_str).collect();
        drop(bag.messages_on(&wanted)?);
        config.topics.clone()
    };
    Ok((bag, selected))
}

/// The writer of one bag topic, on its resolved name, with the QoS its recording offered.
fn output_for(
    topic: &liayn_bag::reader::Topic,
    node: &mut liayn_ros::node::RosNode,
    publisher: &rustdds::Publisher,
    config: &PlayConfig,
) -> Result<Output> {
    let unplayable = |reason: String| Error::Unplayable {
        bag: config.bag.clone(),
        topic: topic.name.clone(),
        reason,
    };
    let (pkg, ty) = split_ros_type(&topic.type_name)
        .ok_or_else(|| unplayable(format!("type {} is not pkg/msg/Type", topic.type_name)))?;
    let published_as = node
        .resolve(&topic.name)
        .map_err(|e| unplayable(e.to_string()))?;
    let (qos, notes) = playback_qos(&topic.offered_qos_profiles);
    let qos = match config.qos_overrides.get(&topic.name) {
        Some(o) => with_override(qos, o),
        None => qos,
    };
    for n in notes {
        tracing::warn!("{}: {n}", topic.name);
    }
    let dds_topic = node
        .inner()
        .create_topic(
            &to_ros2_name(&published_as)?,
            MessageTypeName::new(pkg, ty),
            &qos,
        )
        .map_err(|source| Error::Create {
            what: format!("topic {published_as}"),
            source,
        })?;
    let writer = RawWriter::new(publisher.clone(), dds_topic, (&qos).into()).map_err(|source| Error::Create {
        what: format!("a publisher on {published_as}"),
        source,
    })?;
    tracing::info!(
        "{} -> {published_as} ({}): {} messages, offered {}",
        topic.name,
        topic.type_name,
        topic.message_count,
        describe(&qos)
    );
    Ok(Output {
        writer,
        reliable: matches!(qos.reliability, ros2_client::qos::Reliability::Reliable { .. }),
        played: PlayedTopic {
            name: topic.name.clone(),
            published_as,
            type_name: topic.type_name.clone(),
            messages: 0,
        },
    })
}

/// What a play did; a finished one first waits (briefly) for its reliable subscribers to
/// acknowledge the last messages.
fn summary_of(outputs: &[Output], clock: Option<&ClockOut>, loops: u64, seconds: f64, finished: bool) -> PlaySummary {
    if finished {
        for o in outputs.iter().filter(|o| o.reliable) {
            if !o.writer.wait_for_acknowledgments(ACK_WAIT) {
                tracing::warn!(
                    "{}: not every subscriber acknowledged the last messages",
                    o.played.published_as
                );
            }
        }
        std::thread::sleep(LINGER);
    }
    let summary = PlaySummary {
        topics: outputs.iter().map(|o| o.played.clone()).collect(),
        loops,
        clock_ticks: clock.map_or(0, |c| c.ticks),
        seconds,
        interrupted: !finished,
    };
    tracing::info!(
        "played {} messages in {seconds:.3} s{}",
        summary.messages(),
        if finished { "" } else { " (stopped)" }
    );
    summary
}

/// Plays the bag until its end (every pass, with `loop`) or a signal.
pub fn run_node(setup: NodeSetup) -> Result<PlaySummary> {
    let config = PlayConfig::from_params(&setup.params)?;
    // The bag first: a bad one fails before anything joins the graph.
    let (bag, selected) = open_bag(&config)?;
    let wanted: Vec<&str> = config.topics.iter().map(String::as_str).collect();
    let Some((bag_start, bag_end)) = bag.time_range() else {
        tracing::warn!(
            "{}: the bag has no messages; nothing to play",
            config.bag.display()
        );
        return Ok(PlaySummary {
            topics: Vec::new(),
            loops: 0,
            clock_ticks: 0,
            seconds: 0.0,
            interrupted: false,
        });
    };

    let (context, mut node) = setup.create_node()?;
    let publisher = context
        .domain_participant()
        .create_publisher(&rustdds::QosPolicyBuilder::new().build())
        .map_err(|e| Error::Create {
            what: "a DDS publisher".into(),
            source: e.into(),
        })?;
    let mut outputs: Vec<Output> = Vec::new();
    let mut by_name: HashMap<String, usize> = HashMap::new();
    for topic in bag.topics().iter().filter(|t| selected.contains(&t.name)) {
        by_name.insert(topic.name.clone(), outputs.len());
        outputs.push(output_for(topic, &mut node, &publisher, &config)?);
    }
    let mut clock = if config.clock_frequency > 0.0 {
        let (publisher, _) = node.publisher::<Clock>("/clock", node_qos::clock())?;
        Some(ClockOut {
            publisher,
            period: Duration::from_secs_f64(1.0 / config.clock_frequency),
            next: Instant::now(),
            ticks: 0,
        })
    } else {
        None
    };

    let spinning = node.start_spinner()?;
    let shutdown = setup.shutdown.clone();
    let mut loops = 0u64;
    let mut first_message: Option<Instant> = None;
    let result: Result<bool> = spinning.run(async {
        let stop = shutdown.wait().fuse();
        futures::pin_mut!(stop);
        if config.wait_for_subscribers {
            tracing::info!("waiting for a subscriber on every topic");
            while outputs
                .iter()
                .any(|o| o.writer.matched_subscriptions() == 0)
            {
                futures::select! {
                    _ = FutureExt::fuse(tokio::time::sleep(Duration::from_millis(20))) => {}
                    () = stop => return Ok(false),
                }
            }
            futures::select! {
                _ = FutureExt::fuse(tokio::time::sleep(DISCOVERY_GRACE)) => {}
                () = stop => return Ok(false),
            }
        }
        if config.delay > 0.0 {
            futures::select! {
                _ = FutureExt::fuse(tokio::time::sleep(Duration::from_secs_f64(config.delay))) => {}
                () = stop => return Ok(false),
            }
        }
        tracing::info!(
            "playing {} at rate {}{}",
            config.bag.display(),
            config.rate,
            if config.looped { ", looping" } else { "" }
        );
        loop {
            let pass = Pass {
                bag_start,
                bag_end,
                start: Instant::now(),
                rate: config.rate,
            };
            first_message.get_or_insert(pass.start);
            if let Some(c) = clock.as_mut() {
                c.next = pass.start;
            }
            let messages = if wanted.is_empty() {
                bag.messages()
            } else {
                bag.messages_on(&wanted)?
            };
            for (index, m) in messages.enumerate() {
                let m = m?;
                let Some(&i) = by_name.get(&m.topic.name) else {
                    continue;
                };
                let msg = RawMessage::from_cdr(&m.data).map_err(|e| Error::BadMessage {
                    bag: config.bag.clone(),
                    topic: m.topic.name.clone(),
                    index: index as u64,
                    log_time: m.log_time,
                    reason: e.to_string(),
                })?;
                let due = due_at(pass.bag_start, pass.start, pass.rate, m.log_time);
                if !wait_until(due, &mut clock, &pass, &mut stop).await {
                    return Ok(false);
                }
                publish(&mut outputs[i], msg, &|| shutdown.requested())?;
                if shutdown.requested() {
                    return Ok(false);
                }
            }
            loops += 1;
            if !config.looped {
                return Ok(true);
            }
            // Let the spinner run between passes of a short bag.
            tokio::task::yield_now().await;
        }
    });
    let seconds = first_message.map_or(0.0, |t| t.elapsed().as_secs_f64());
    let summary = summary_of(&outputs, clock.as_ref(), loops, seconds, matches!(result, Ok(true)));
    // Endpoints first, then the node (and its spinner), then the participant.
    drop((outputs, clock, publisher));
    spinning.finish(node);
    drop(context);
    result.map(|_| summary)
}

/// Command-line arguments of `liayn play`: shorthands for the node's parameters.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The bag: a bag folder, its metadata.yaml, or an .mcap file (parameter `bag`).
    pub bag: String,
    /// Playback speed, 1.0 as recorded (parameter `rate`).
    #[arg(short = 'r', long)]
    pub rate: Option<f64>,
    /// Start again after the last message (parameter `loop`).
    #[arg(short = 'l', long = "loop")]
    pub looped: bool,
    /// Publish the bag time on /clock, HZ times a second (40 if no value is given;
    /// parameter `clock_frequency`).
    #[arg(long, value_name = "HZ", num_args = 0..=1, default_missing_value = "40")]
    pub clock: Option<f64>,
    /// Play only these topics (parameter `topics`).
    #[arg(long, num_args = 1..)]
    pub topics: Vec<String>,
    /// Publish topic FROM on TO: the same as `--ros-args -r FROM:=TO`.
    #[arg(short = 'm', long, value_name = "FROM:=TO")]
    pub remap: Vec<String>,
    /// Seconds to wait before the first message (parameter `delay`).
    #[arg(short = 'd', long)]
    pub delay: Option<f64>,
    /// Before playing, wait until every topic has a subscriber, then half a second for
    /// discovery to settle on the subscriber's side (parameter `wait_for_subscribers`).
    #[arg(long)]
    pub wait_for_subscribers: bool,
    /// Play the complete chunks of a truncated bag (parameter `recover`).
    #[arg(long)]
    pub recover: bool,
    /// A YAML file of per-topic QoS policies to publish with instead of the recorded ones
    /// (parameter `qos_profile_overrides_path`).
    #[arg(long, value_name = "FILE")]
    pub qos_profile_overrides_path: Option<String>,
}

/// `FROM:=TO` as a remap rule for every node.
fn remap_rule(text: &str) -> Result<RemapRule> {
    match text.split_once(":=") {
        Some((from, to)) if !from.is_empty() && !to.is_empty() => Ok(RemapRule {
            node: None,
            from: from.to_owned(),
            to: to.to_owned(),
        }),
        _ => Err(Error::Ros(liayn_ros::Error::RosArgs(
            liayn_ros::ros_args::RosArgsError::BadRule {
                flag: "--remap",
                value: text.to_owned(),
                problem: "expected FROM:=TO".to_owned(),
            },
        ))),
    }
}

/// Runs the player with command-line arguments `args` and the ROS arguments `ros`.
pub fn run(args: Args, ros: RosArgs) -> Result<PlaySummary> {
    let mut ros = ros;
    for r in &args.remap {
        ros.remaps.push(remap_rule(r)?);
    }
    let mut flags = vec![("bag", "BAG", ParamValue::String(args.bag))];
    if let Some(rate) = args.rate {
        flags.push(("rate", "--rate", ParamValue::Double(rate)));
    }
    if args.looped {
        flags.push(("loop", "--loop", ParamValue::Bool(true)));
    }
    if let Some(hz) = args.clock {
        flags.push(("clock_frequency", "--clock", ParamValue::Double(hz)));
    }
    if !args.topics.is_empty() {
        flags.push(("topics", "--topics", ParamValue::StringArray(args.topics)));
    }
    if let Some(delay) = args.delay {
        flags.push(("delay", "--delay", ParamValue::Double(delay)));
    }
    if args.wait_for_subscribers {
        flags.push((
            "wait_for_subscribers",
            "--wait-for-subscribers",
            ParamValue::Bool(true),
        ));
    }
    if args.recover {
        flags.push(("recover", "--recover", ParamValue::Bool(true)));
    }
    if let Some(path) = args.qos_profile_overrides_path {
        flags.push((crate::qos::OVERRIDES_KEY, "--qos-profile-overrides-path", ParamValue::String(path)));
    }
    let setup = NodeSetup::new(NODE_NAME, declarations(), ros, &flags)?;
    run_node(setup)
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_ros::ros_args::split_ros_args;

    fn config(extra: &str) -> Result<PlayConfig, ParamError> {
        let (_, ros) = split_ros_args(format!("--ros-args {extra}").split_whitespace()).unwrap();
        let p = Params::resolve("/player", NODE_NAME, declarations(), &ros, &[])?;
        PlayConfig::from_params(&p)
    }

    #[test]
    fn parameters_are_checked_with_the_key_named() {
        let c = config("-p bag:=b -p rate:=2 -p loop:=true -p clock_frequency:=10").unwrap();
        assert_eq!(c.bag, PathBuf::from("b"));
        assert_eq!((c.rate, c.looped, c.clock_frequency), (2.0, true, 10.0));
        assert_eq!(c.mode, ReadMode::Strict);
        assert_eq!(
            config("-p bag:=b -p recover:=true").unwrap().mode,
            ReadMode::Lenient
        );
        for (args, key) in [
            ("", "`bag`"),
            ("-p bag:=b -p rate:=0.0", "`rate`"),
            ("-p bag:=b -p rate:=-1.0", "`rate`"),
            ("-p bag:=b -p clock_frequency:=-1.0", "`clock_frequency`"),
            ("-p bag:=b -p delay:=-0.5", "`delay`"),
        ] {
            let err = config(args).unwrap_err().to_string();
            assert!(err.contains(key), "{args}: {err}");
        }
    }

    #[test]
    fn timing_follows_log_times_over_the_rate() {
        let start = Instant::now();
        let t0 = 1_000_000_000_000;
        assert_eq!(due_at(t0, start, 1.0, t0), start);
        assert_eq!(
            due_at(t0, start, 1.0, t0 + 500_000_000),
            start + Duration::from_millis(500)
        );
        assert_eq!(
            due_at(t0, start, 2.0, t0 + 500_000_000),
            start + Duration::from_millis(250)
        );
        // A message logged before the bag start (out of order) is due at once.
        assert_eq!(due_at(t0, start, 1.0, t0 - 5), start);
        let later = start + Duration::from_millis(300);
        assert_eq!(bag_time_at(t0, start, 2.0, later), t0 + 600_000_000);
        assert_eq!(bag_time_at(t0, later, 1.0, start), t0);
    }

    #[test]
    fn remap_flags_become_rules() {
        let r = remap_rule("/chatter:=/talk").unwrap();
        assert_eq!(
            (r.node, r.from.as_str(), r.to.as_str()),
            (None, "/chatter", "/talk")
        );
        for bad in ["/chatter", ":=/x", "/x:="] {
            let err = remap_rule(bad).unwrap_err().to_string();
            assert!(err.contains(bad) && err.contains("FROM:=TO"), "{err}");
        }
    }
}
