//! A ROS 2 node as liayn's nodes use it: its name after remapping, its parameters
//! declared to ROS (read-only while it runs, except those declared live, which the node
//! takes from [`LiveParams`] and applies at a point of its loop), topics resolved and
//! remapped like rcl does, log records mirrored to `/rosout`, the parameter services served
//! from a thread of their own.

use std::collections::BTreeMap;

use liayn_msgs::RosMessage;
use ros2_client::log::LogLevel;
use ros2_client::rosout::RosoutRaw;
use ros2_client::{
    Context, MessageTypeName, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};

use crate::error::{Error, Result};
use crate::names::{resolve_topic_name, to_ros2_name};
use crate::params::{ParamValue, Params};
use crate::ros_args::{RemapRule, RosArgs};

/// A node with its resolved name and the remap rules that apply to its topics.
pub struct RosNode {
    node: ros2_client::Node,
    name: NodeName,
    /// This process's DDS participant, to tell its own discovery info from others'.
    participant: ros2_client::Gid,
    original_name: String,
    remaps: Vec<RemapRule>,
    rosout: bool,
    live: LiveParams,
}

/// The accepted sets of a node's live parameters not yet applied, shared between the
/// parameter services (the spinner's thread) and the node's loop.
#[derive(Clone, Default)]
pub struct LiveParams {
    pending: std::sync::Arc<std::sync::Mutex<Vec<(String, ParamValue)>>>,
}

impl LiveParams {
    fn push(&self, name: &str, value: ParamValue) {
        self.lock().push((name.to_owned(), value));
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<(String, ParamValue)>> {
        // A panic while holding the lock leaves a Vec that is still whole.
        self.pending.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// The sets accepted since the last call, oldest first (a parameter set twice
    /// appears twice; apply them in order).
    pub fn take(&self) -> Vec<(String, ParamValue)> {
        std::mem::take(&mut *self.lock())
    }

    /// The one way a node applies its live parameters: each set accepted since the last
    /// call, oldest first, goes to `apply`, which says whether it took it (and logs what
    /// changed); one it did not take is logged and ignored.
    pub fn apply(&self, mut apply: impl FnMut(&str, &ParamValue) -> bool) {
        for (name, value) in self.take() {
            if !apply(&name, &value) {
                tracing::warn!("parameter {name} = {value} is not live here; ignored");
            }
        }
    }
}

impl RosNode {
    /// Creates node `name` (its original base name `original_name` is what `node:`
    /// prefixes of rules refer to) and declares `params` to ROS.
    pub fn new(
        context: &Context,
        name: NodeName,
        original_name: &str,
        ros: &RosArgs,
        params: &Params,
    ) -> Result<RosNode> {
        let declared: BTreeMap<String, ros2_client::ParameterValue> = params
            .iter()
            .map(|(k, v)| (k.to_owned(), v.to_ros2()))
            .collect();
        let live_checks = params.live();
        let live = LiveParams::default();
        let mut options = NodeOptions::new().enable_rosout(ros.rosout_logs);
        for (k, v) in &declared {
            options = options.declare_parameter(k, v.clone());
        }
        let live_names = live_checks.keys().copied().collect::<Vec<_>>().join(", ");
        let checks = live_checks.clone();
        let options = options.parameter_validator(Box::new(move |name, value| {
            let Some(current) = declared.get(name) else {
                return Err(format!("no parameter `{name}`"));
            };
            let Some(check) = checks.get(name) else {
                if current == value {
                    return Ok(());
                }
                let live = if live_names.is_empty() {
                    "this node has none that can".to_owned()
                } else {
                    format!("those that can: {live_names}")
                };
                return Err(format!(
                    "parameter `{name}` is read-only while the node runs ({live}); restart it \
                     with --ros-args -p {name}:=VALUE"
                ));
            };
            let (Some(new), Some(old)) = (ParamValue::from_ros2(value), ParamValue::from_ros2(current))
            else {
                return Err(format!("parameter `{name}`: unsupported value type"));
            };
            if new.param_type() != old.param_type() {
                return Err(format!("parameter `{name}` is {}, not {}", old.param_type(), new.param_type()));
            }
            check(&new).map_err(|reason| format!("parameter `{name}` {reason}"))
        }));
        let pending = live.clone();
        // Only a change is passed on: ros2-client also runs this action for each declared
        // value as the node starts, which the node would otherwise log as a set.
        let latest_lock: std::sync::Mutex<BTreeMap<String, ParamValue>> = std::sync::Mutex::new(
            params
                .iter()
                .filter(|(k, _)| live_checks.contains_key(k))
                .map(|(k, v)| (k.to_owned(), v.clone()))
                .collect(),
        );
        let options = options.parameter_set_action(Box::new(move |name, value| {
            if live_checks.contains_key(name) {
                if let Some(v) = ParamValue::from_ros2(value) {
                    let mut latest = latest_lock.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
                    if latest.get(name) != Some(&v) {
                        latest.insert(name.to_owned(), v.clone());
                        pending.push(name, v);
                    }
                }
            }
            Ok(())
        }));
        let fqn = name.fully_qualified_name();
        let node = context
            .new_node(name.clone(), options)
            .map_err(|e| Error::Node {
                node: fqn,
                reason: format!("{e:?}"),
            })?;
        if ros.rosout_logs {
            crate::rosout::attach(
                crate::rosout::logger_name(&name.fully_qualified_name()),
                node.rosout_writer(),
            );
        }
        Ok(RosNode {
            node,
            participant: rustdds::RTPSEntity::guid(&context.domain_participant()).into(),
            name,
            original_name: original_name.to_owned(),
            remaps: ros.remaps.clone(),
            rosout: ros.rosout_logs,
            live,
        })
    }

    /// The values set over the parameter services for this node's live parameters
    /// ([`crate::params::ParamDecl::live`]), for its loop to take and apply.
    pub fn live_parameters(&self) -> LiveParams {
        self.live.clone()
    }

    pub fn name(&self) -> &NodeName {
        &self.name
    }

    pub fn fully_qualified_name(&self) -> String {
        self.name.fully_qualified_name()
    }

    /// The fully qualified name topic `topic` has for this node, after remapping.
    pub fn resolve(&self, topic: &str) -> Result<String> {
        Ok(resolve_topic_name(
            topic,
            &self.name,
            &self.original_name,
            &self.remaps,
        )?)
    }

    fn topic<M: RosMessage>(
        &self,
        topic: &str,
        qos: &QosProfile,
    ) -> Result<(rustdds::Topic, String)> {
        let fqn = self.resolve(topic)?;
        let name = to_ros2_name(&fqn)?;
        let topic = self
            .node
            .create_topic(&name, MessageTypeName::new(M::PACKAGE, M::NAME), qos)
            .map_err(|source| Error::Create {
                what: format!("topic {fqn}"),
                source,
            })?;
        Ok((topic, fqn))
    }

    /// A publisher of `M` on `topic` (resolved and remapped); also returns the final name.
    pub fn publisher<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> Result<(Publisher<M>, String)> {
        let (dds_topic, fqn) = self.topic::<M>(topic, &qos)?;
        let publisher = self
            .node
            .create_publisher(&dds_topic, Some(qos))
            .map_err(|source| Error::Create {
                what: format!("publisher on {fqn}"),
                source,
            })?;
        Ok((publisher, fqn))
    }

    /// A subscription to `M` on `topic` (resolved and remapped); also returns the final
    /// name.
    pub fn subscription<M: RosMessage>(
        &mut self,
        topic: &str,
        qos: QosProfile,
    ) -> Result<(Subscription<M>, String)> {
        let (dds_topic, fqn) = self.topic::<M>(topic, &qos)?;
        let subscription = self
            .node
            .create_subscription(&dds_topic, Some(qos))
            .map_err(|source| Error::Create {
                what: format!("subscription to {fqn}"),
                source,
            })?;
        Ok((subscription, fqn))
    }

    /// Starts the node's background task (discovery, graph events, parameter services) on
    /// a thread of its own, so that the parameter services answer at once however long the
    /// node's own work holds its thread (a learner in its gradient steps). The node's own
    /// async work then runs on the returned [`Spinning`]'s runtime.
    pub fn start_spinner(&mut self) -> Result<Spinning> {
        let spinner = self.node.spinner().map_err(|source| Error::Create {
            what: "the node's spinner".to_owned(),
            source,
        })?;
        let namesakes = self
            .node
            .status_receiver()
            .map(|events| warn_of_namesakes(events, self.name.clone(), self.participant));
        let node_failure = |reason: String| Error::Node {
            node: self.fully_qualified_name(),
            reason,
        };
        let runtime = current_thread_runtime()
            .map_err(|e| node_failure(format!("cannot start its async runtime: {e}")))?;
        let spinner_runtime = current_thread_runtime()
            .map_err(|e| node_failure(format!("cannot start its spinner's runtime: {e}")))?;
        // The spinner thread logs as the node does (its records reach the node's /rosout).
        let rosout = self.rosout.then(|| {
            (
                crate::rosout::logger_name(&self.fully_qualified_name()),
                self.node.rosout_writer(),
            )
        });
        let thread = std::thread::Builder::new()
            .name(format!("spin {}", self.fully_qualified_name()))
            .spawn(move || {
                let logger = rosout.map(|(logger, writer)| {
                    crate::rosout::attach(logger.clone(), writer);
                    logger
                });
                spinner_runtime.block_on(async move {
                    let watch = namesakes.map(tokio::task::spawn);
                    if let Err(e) = spinner.spin().await {
                        tracing::warn!("node spinner stopped: {e:?}");
                    }
                    if let Some(watch) = watch {
                        watch.abort();
                    }
                });
                // The `/rosout` writer goes before the thread's locals are torn down
                // (dropping it then would log into a thread-local already gone).
                if let Some(logger) = logger {
                    crate::rosout::detach(&logger);
                }
            })
            .map_err(|e| node_failure(format!("cannot start its spinner thread: {e}")))?;
        Ok(Spinning {
            runtime,
            spinner: thread,
        })
    }

    /// Lists `reader`, a DataReader made on this node's participant without ros2-client
    /// (of a type known only at run time), as this node's subscription in the ROS graph.
    pub fn register_reader(&mut self, reader: rustdds::GUID) {
        self.node.register_reader(reader);
    }

    /// Takes a reader of [`RosNode::register_reader`] off the node's graph entry (once it
    /// is dropped).
    pub fn unregister_reader(&mut self, reader: rustdds::GUID) {
        self.node.unregister_reader(reader);
    }

    /// The ros2-client node, for what this wrapper does not cover.
    pub fn inner(&self) -> &ros2_client::Node {
        &self.node
    }

    pub(crate) fn inner_mut(&mut self) -> &mut ros2_client::Node {
        &mut self.node
    }

    /// Logs `msg` to stderr and, unless `--disable-rosout-logs`, to `/rosout` (through
    /// [`crate::rosout`], as every record of the node's thread).
    pub fn log(&self, level: LogLevel, msg: &str) {
        match level {
            LogLevel::Fatal | LogLevel::Error => tracing::error!("{msg}"),
            LogLevel::Warn => tracing::warn!("{msg}"),
            LogLevel::Info => tracing::info!("{msg}"),
            LogLevel::Debug => tracing::debug!("{msg}"),
        }
    }
}

impl Drop for RosNode {
    fn drop(&mut self) {
        if self.rosout {
            crate::rosout::detach(&crate::rosout::logger_name(&self.name.fully_qualified_name()));
        }
    }
}

/// Warns, once per other participant, when a node of another process has this node's exact
/// name and namespace: their topics, parameter services and `/rosout` logger would mix (two
/// simulators of one name answer each other's agents). `ros2 node list` warns the same way.
async fn warn_of_namesakes(
    events: async_channel::Receiver<ros2_client::NodeEvent>,
    name: NodeName,
    own_participant: ros2_client::Gid,
) {
    let mut warned = std::collections::BTreeSet::new();
    while let Ok(event) = events.recv().await {
        let ros2_client::NodeEvent::ParticipantEntities(info) = event else {
            continue;
        };
        if info.gid() == own_participant || warned.contains(&format!("{:?}", info.gid())) {
            continue;
        }
        let namesake = info
            .nodes()
            .iter()
            .any(|n| n.namespace() == name.namespace() && n.name() == name.base_name());
        if namesake {
            warned.insert(format!("{:?}", info.gid()));
            tracing::warn!(
                "another node named {} is on the graph (DDS participant {:?}): nodes of one name \
                 mix their topics and services; rename one (--ros-args -r __node:=NAME) or give \
                 it a namespace (-r __ns:=/NS)",
                name.fully_qualified_name(),
                info.gid()
            );
        }
    }
}

/// A runtime for one thread: the node's work, or its spinner. Timers only: the DDS side
/// has its own threads (rustdds), which wake the node's futures.
fn current_thread_runtime() -> std::io::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
}

/// How long [`Spinning::finish`] waits for the spinner to stop.
const SPINNER_STOP_BOUND: std::time::Duration = std::time::Duration::from_secs(2);

/// A node's spinner on its own thread, and the runtime of the node's own async work.
pub struct Spinning {
    runtime: tokio::runtime::Runtime,
    spinner: std::thread::JoinHandle<()>,
}

impl Spinning {
    /// Runs `work` to completion on the node's runtime (on this thread).
    pub fn run<F: std::future::Future>(&self, work: F) -> F::Output {
        self.runtime.block_on(work)
    }

    /// Drops `node` (which tells the spinner to stop and the graph that the node left),
    /// then waits up to 2 s for the spinner to finish. Drop the node's publishers and
    /// subscriptions before, and its context after.
    pub fn finish(self, node: RosNode) {
        let name = node.fully_qualified_name();
        drop(node);
        let deadline = std::time::Instant::now() + SPINNER_STOP_BOUND;
        while !self.spinner.is_finished() && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        if self.spinner.is_finished() {
            let _ = self.spinner.join();
        } else {
            tracing::debug!("{name}: the spinner did not stop within {SPINNER_STOP_BOUND:?}; left behind");
        }
    }
}
