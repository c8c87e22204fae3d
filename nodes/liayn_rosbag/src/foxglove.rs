//! The Foxglove bridge node: the graph's topics over the Foxglove WebSocket protocol, so
//! Foxglove (or Lichtblick, or any client of the protocol) shows a training live with no
//! ROS install, the job foxglove_bridge does in a ROS workspace.
//!
//! The node takes the topics as the recorder does ([`crate::discovery`]): every ROS topic
//! it discovers (or the ones it is given), with a QoS that matches every publisher, bytes
//! untouched. Each topic becomes a channel of the Foxglove SDK's WebSocket server with
//! schema encoding `ros2msg` (the type's definition with its dependencies, from
//! `liayn_msgs`, as in a bag) and message encoding `cdr` (the message with its
//! encapsulation header), so `liayn_msgs` types decode in Foxglove as the standard ones do.
//! A channel's metadata carries the topic's type hash (`type_description_hash`). A type
//! `liayn_msgs` does not define has no schema to send and is skipped (a log line says so).
//!
//! The server listens on loopback unless `address` says otherwise, as liayn's DDS does. It
//! negotiates the WebSocket subprotocol `foxglove.sdk.v1`, which is the published protocol
//! `foxglove.websocket.v1` under the name that foxglove_bridge 3 and current Foxglove and
//! Lichtblick use. With `use_sim_time` the message timestamps are the newest `/clock`, and
//! the server sends it to clients as the server time (the protocol's `time` capability).
//! No other liayn node opens a port.

use std::cell::RefCell;
use std::collections::BTreeSet;
use std::rc::Rc;
use std::sync::Arc;
use std::time::{Duration, Instant};

use foxglove::websocket::Capability;
use foxglove::{PartialMetadata, RawChannel, Schema};
use futures::FutureExt;
use liayn_bag::TopicSpec;
use liayn_ros::launch::NodeSetup;
use liayn_ros::params::{common_decls, ParamDecl, ParamError, ParamValue, Params};
use liayn_ros::ros_args::RosArgs;

use crate::discovery::{read_topic, Found, SimClock, TopicSink, Topics, UnknownTypes, Wanted};
use crate::error::{Error, Result};
use crate::raw::RawMessage;
use crate::record::{string_array, TopicCount};

/// The node's name before remapping.
pub const NODE_NAME: &str = "foxglove_bridge";

/// The port Foxglove's connection dialog offers, and foxglove_bridge's default.
pub const DEFAULT_PORT: u16 = 8765;

/// How often the node looks for new publishers.
const DISCOVERY_PERIOD: Duration = Duration::from_millis(100);

pub fn declarations() -> Vec<ParamDecl> {
    let mut d = common_decls();
    d.extend([
        ParamDecl::new(
            "address",
            ParamValue::String("127.0.0.1".into()),
            "the address the WebSocket server listens on (0.0.0.0: every interface)",
        ),
        ParamDecl::new(
            "port",
            ParamValue::Integer(i64::from(DEFAULT_PORT)),
            "the port the WebSocket server listens on (0: a free one, printed)",
        ),
        ParamDecl::new(
            "topics",
            ParamValue::StringArray(Vec::new()),
            "topics to bridge, resolved against the node's namespace (empty: every topic)",
        ),
        ParamDecl::new(
            "progress_period",
            ParamValue::Double(10.0),
            "seconds between progress lines (0: none)",
        ),
    ]);
    d
}

/// The parameters, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    pub address: String,
    pub port: u16,
    /// Topic names as given (empty: every topic).
    pub topics: Vec<String>,
    pub progress_period: f64,
}

impl BridgeConfig {
    pub fn from_params(p: &Params) -> Result<BridgeConfig, ParamError> {
        let address = p.get_str("address").to_owned();
        if address.parse::<std::net::IpAddr>().is_err() && address != "localhost" {
            return Err(p.invalid("address", "must be an IP address, e.g. 127.0.0.1 or 0.0.0.0"));
        }
        let port = u16::try_from(p.get_i64("port"))
            .map_err(|_| p.invalid("port", "must be a port number, 0 to 65535"))?;
        let progress_period = p.get_f64("progress_period");
        if !(progress_period.is_finite() && progress_period >= 0.0) {
            return Err(p.invalid("progress_period", "must be a finite number >= 0"));
        }
        Ok(BridgeConfig {
            address,
            port,
            topics: string_array(p, "topics"),
            progress_period,
        })
    }
}

/// What a bridge did.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeSummary {
    /// The port it listened on.
    pub port: u16,
    pub topics: Vec<TopicCount>,
    pub skipped: Vec<(String, String)>,
    pub seconds: f64,
}

impl BridgeSummary {
    /// `summary: ...` and a `topic: ...` line per topic, `key=value` pairs for scripts.
    pub fn report(&self) -> String {
        let messages: u64 = self.topics.iter().map(|t| t.messages).sum();
        let mut out = format!(
            "summary: port={} messages={messages} topics={} seconds={:.3}\n",
            self.port,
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

/// The server's channels, one per bridged topic, with the messages each took.
struct Channels {
    context: Arc<foxglove::Context>,
    channels: Vec<(Arc<RawChannel>, TopicCount)>,
}

impl TopicSink for Channels {
    fn add_topic(&mut self, spec: TopicSpec) -> Result<Option<usize>> {
        let channel = self
            .context
            .channel_builder(spec.name.clone())
            .message_encoding("cdr")
            .schema(Schema::new(
                spec.type_name.clone(),
                "ros2msg",
                spec.schema.into_bytes(),
            ))
            .add_metadata("type_description_hash", &spec.type_description_hash)
            .build_raw()
            .map_err(|e| Error::Foxglove {
                what: format!("a channel for {}", spec.name),
                reason: e.to_string(),
            })?;
        self.channels.push((
            channel,
            TopicCount {
                name: spec.name,
                type_name: spec.type_name,
                messages: 0,
            },
        ));
        Ok(Some(self.channels.len() - 1))
    }

    /// The protocol's message data carries one timestamp: the log time.
    fn store(&mut self, index: usize, msg: &RawMessage, log_time: u64, _publish_time: u64) {
        let Some((channel, count)) = self.channels.get_mut(index) else {
            return;
        };
        let meta = PartialMetadata {
            log_time: Some(log_time),
        };
        channel.log_with_meta(&msg.to_cdr(), meta);
        count.messages += 1;
    }

    fn topic_name(&self, index: usize) -> String {
        self.channels
            .get(index)
            .map(|(_, t)| t.name.clone())
            .unwrap_or_default()
    }
}

impl Channels {
    fn progress(&self, clients: usize) -> String {
        let total: u64 = self.channels.iter().map(|(_, t)| t.messages).sum();
        format!(
            "{clients} client(s), {} topic(s), {total} messages taken",
            self.channels.len()
        )
    }
}

/// The WebSocket server on a runtime of its own (one worker thread), so it serves clients
/// whatever the node's thread is doing.
fn start_server(
    config: &BridgeConfig,
    context: &Arc<foxglove::Context>,
    sim_time: bool,
) -> Result<(tokio::runtime::Runtime, foxglove::WebSocketServerHandle)> {
    let failed = |reason: String| Error::Foxglove {
        what: format!("the WebSocket server on {}:{}", config.address, config.port),
        reason,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name("foxglove-ws")
        .enable_all()
        .build()
        .map_err(|e| failed(e.to_string()))?;
    let mut server = foxglove::WebSocketServer::new()
        .name("liayn")
        .context(context)
        .bind(config.address.clone(), config.port)
        .supported_encodings(["cdr"])
        .tokio_runtime(runtime.handle());
    if sim_time {
        server = server.capabilities([Capability::Time]);
    }
    let handle = server.start_blocking().map_err(|e| failed(e.to_string()))?;
    Ok((runtime, handle))
}

/// Runs the bridge until a signal asks it to stop.
pub fn run_node(setup: NodeSetup) -> Result<BridgeSummary> {
    let config = BridgeConfig::from_params(&setup.params)?;
    let sim_time = setup.params.get_bool("use_sim_time");
    let context = foxglove::Context::new();
    // The port first: one in use fails before anything joins the graph.
    let (runtime, server) = start_server(&config, &context, sim_time)?;
    let port = server.port();
    let (dds, mut node) = setup.create_node()?;
    let names = config
        .topics
        .iter()
        .map(|t| node.resolve(t))
        .collect::<Result<BTreeSet<_>, _>>()?;
    let sim_clock = if sim_time {
        Some(Rc::new(SimClock::new(&mut node)?))
    } else {
        None
    };
    tracing::info!(
        "{} on {} (domain {}): listening on ws://{}:{port} (Foxglove: open connection, \
         Foxglove WebSocket), bridging {}",
        NODE_NAME,
        node.fully_qualified_name(),
        dds.domain_id(),
        config.address,
        if names.is_empty() {
            "every topic".to_owned()
        } else {
            names.iter().cloned().collect::<Vec<_>>().join(", ")
        },
    );
    let participant = dds.domain_participant();
    let channels = Rc::new(RefCell::new(Channels {
        context: context.clone(),
        channels: Vec::new(),
    }));
    let spinning = node.start_spinner()?;
    let wanted = Wanted {
        all: names.is_empty(),
        names,
        unknown_types: UnknownTypes::Skip,
        qos_overrides: Default::default(),
        verb: "bridging",
        unknown_types_hint: "",
    };
    let mut graph = Topics::new(&mut node, participant, wanted)?;

    let started = Instant::now();
    // Each advertised topic, and its reader's task while a client watches it.
    type Reading = Option<(rustdds::GUID, tokio::task::JoinHandle<()>)>;
    let mut watched: Vec<(Found, Reading)> = Vec::new();
    let readers = tokio::task::LocalSet::new();
    let shutdown = setup.shutdown.clone();
    let result: Result<()> = spinning.run(readers.run_until(async {
        let stop = shutdown.wait().fuse();
        futures::pin_mut!(stop);
        let mut last_progress = Instant::now();
        let mut last_time = 0;
        loop {
            for found in graph.discover() {
                channels.borrow_mut().add_topic(found.spec.clone())?;
                watched.push((found, None));
            }
            // A topic is subscribed on DDS only while a client subscribes to its channel.
            for (index, (found, reading)) in watched.iter_mut().enumerate() {
                let wanted = channels.borrow().channels[index].0.has_sinks();
                match reading.take() {
                    None if wanted => {
                        let reader = graph.take(&found)?;
                        let guid = rustdds::RTPSEntity::guid(&reader);
                        let task = tokio::task::spawn_local(read_topic(
                            reader,
                            index,
                            channels.clone(),
                            sim_clock.clone(),
                        ));
                        *reading = Some((guid, task));
                    }
                    Some((guid, task)) if !wanted => {
                        task.abort();
                        graph.release(guid);
                        tracing::info!("{}: no client watches it; unsubscribed", found.spec.name);
                    }
                    kept => *reading = kept,
                }
            }
            if let Some(clock) = &sim_clock {
                let now = clock.now_ns();
                if now != last_time {
                    server.broadcast_time(now);
                    last_time = now;
                }
            }
            let period = config.progress_period;
            if period > 0.0 && last_progress.elapsed().as_secs_f64() >= period {
                tracing::info!("{}", channels.borrow().progress(server.client_count()));
                last_progress = Instant::now();
            }
            futures::select! {
                () = stop => return Ok(()),
                _ = FutureExt::fuse(tokio::time::sleep(DISCOVERY_PERIOD)) => {}
            }
        }
    }));
    drop(readers);
    drop(watched);
    let seconds = started.elapsed().as_secs_f64();
    let skipped = std::mem::take(&mut graph.skipped);
    drop(graph);
    tracing::info!("stopped: {}", channels.borrow().progress(server.client_count()));
    server.stop().wait_blocking();
    drop(runtime);
    drop(sim_clock);
    spinning.finish(node);
    drop(dds);
    result?;
    let topics = channels.borrow().channels.iter().map(|(_, t)| t.clone()).collect();
    Ok(BridgeSummary {
        port,
        topics,
        skipped,
        seconds,
    })
}

/// Command-line arguments of `liayn foxglove`: shorthands for the node's parameters.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Topics to bridge (parameter `topics`; none: every topic).
    pub topics: Vec<String>,
    /// The address to listen on (parameter `address`; default 127.0.0.1, loopback only).
    #[arg(long)]
    pub address: Option<String>,
    /// The port to listen on (parameter `port`; default 8765; 0: a free one).
    #[arg(short = 'p', long)]
    pub port: Option<i64>,
    /// Time messages with the newest /clock and send it as the server time (parameter
    /// `use_sim_time`).
    #[arg(long)]
    pub use_sim_time: bool,
}

/// Runs the bridge with command-line arguments `args` and the ROS arguments `ros`.
pub fn run(args: Args, ros: RosArgs) -> Result<BridgeSummary> {
    let mut flags = Vec::new();
    if !args.topics.is_empty() {
        flags.push(("topics", "TOPICS", ParamValue::StringArray(args.topics)));
    }
    if let Some(address) = args.address {
        flags.push(("address", "--address", ParamValue::String(address)));
    }
    if let Some(port) = args.port {
        flags.push(("port", "--port", ParamValue::Integer(port)));
    }
    if args.use_sim_time {
        flags.push(("use_sim_time", "--use-sim-time", ParamValue::Bool(true)));
    }
    let setup = NodeSetup::new(NODE_NAME, declarations(), ros, &flags)?;
    run_node(setup)
}

#[cfg(test)]
mod tests {
    use super::*;
    use liayn_ros::ros_args::split_ros_args;

    fn config(extra: &str) -> Result<BridgeConfig, ParamError> {
        let (_, ros) = split_ros_args(format!("--ros-args {extra}").split_whitespace()).unwrap();
        let p = Params::resolve("/foxglove_bridge", NODE_NAME, declarations(), &ros, &[])?;
        BridgeConfig::from_params(&p)
    }

    #[test]
    fn the_bridge_listens_on_loopback_unless_asked() {
        let c = config("").unwrap();
        assert_eq!((c.address.as_str(), c.port), ("127.0.0.1", DEFAULT_PORT));
        assert!(c.topics.is_empty());
        let c = config("-p address:=0.0.0.0 -p port:=0").unwrap();
        assert_eq!((c.address.as_str(), c.port), ("0.0.0.0", 0));
    }

    #[test]
    fn bad_addresses_and_ports_name_their_key() {
        let e = config("-p address:=my-laptop").unwrap_err().to_string();
        assert!(e.contains("address"), "{e}");
        let e = config("-p port:=70000").unwrap_err().to_string();
        assert!(e.contains("port") && e.contains("65535"), "{e}");
        let e = config("-p port:=-1").unwrap_err().to_string();
        assert!(e.contains("port"), "{e}");
    }
}
