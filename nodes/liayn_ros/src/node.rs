//! A ROS 2 node as liayn's nodes use it: its name after remapping, its parameters
//! declared to ROS (read-only while it runs), topics resolved and remapped like rcl does,
//! log records mirrored to `/rosout`.

use std::collections::BTreeMap;

use liayn_msgs::RosMessage;
use ros2_client::log::LogLevel;
use ros2_client::rosout::RosoutRaw;
use ros2_client::{
    Context, MessageTypeName, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};

use crate::error::{Error, Result};
use crate::names::{resolve_topic_name, to_ros2_name};
use crate::params::Params;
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
        let fixed: BTreeMap<String, ros2_client::ParameterValue> = params
            .iter()
            .map(|(k, v)| (k.to_owned(), v.to_ros2()))
            .collect();
        let mut options = NodeOptions::new().enable_rosout(ros.rosout_logs);
        for (k, v) in &fixed {
            options = options.declare_parameter(k, v.clone());
        }
        let options = options.parameter_validator(Box::new(move |name, value| {
            if fixed.get(name) == Some(value) {
                Ok(())
            } else {
                Err(format!(
                    "parameter `{name}` is read-only while the node runs; restart it with \
                     --ros-args -p {name}:=VALUE"
                ))
            }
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
        })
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

    /// Starts the node's background task (discovery, parameter services) on a local
    /// executor, on which the node's own work then runs.
    pub fn start_spinner(&mut self) -> Result<Spinning> {
        let spinner = self.node.spinner().map_err(|source| Error::Create {
            what: "the node's spinner".to_owned(),
            source,
        })?;
        let executor = smol::LocalExecutor::new();
        let task = executor.spawn(async move {
            if let Err(e) = spinner.spin().await {
                tracing::warn!("node spinner stopped: {e:?}");
            }
        });
        let watch = self.node.status_receiver().map(|events| {
            executor.spawn(warn_of_namesakes(
                events,
                self.name.clone(),
                self.participant,
            ))
        });
        Ok(Spinning {
            executor,
            task,
            _namesakes: watch,
        })
    }

    /// The ros2-client node, for what this wrapper does not cover.
    pub fn inner(&self) -> &ros2_client::Node {
        &self.node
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

/// A node's spinner running on a local executor.
pub struct Spinning {
    executor: smol::LocalExecutor<'static>,
    task: smol::Task<()>,
    _namesakes: Option<smol::Task<()>>,
}

impl Spinning {
    /// Runs `work` to completion, with the spinner alongside.
    pub fn run<F: std::future::Future>(&self, work: F) -> F::Output {
        smol::block_on(self.executor.run(work))
    }

    /// Drops `node` (which tells the spinner to stop and the graph that the node left),
    /// then lets the spinner finish. Drop the node's publishers and subscriptions
    /// before, and its context after.
    pub fn finish(self, node: RosNode) {
        drop(node);
        let Spinning {
            executor,
            task,
            _namesakes,
        } = self;
        drop(_namesakes);
        let deadline = smol::Timer::after(std::time::Duration::from_secs(2));
        smol::block_on(executor.run(futures::future::select(task, deadline)));
    }
}
