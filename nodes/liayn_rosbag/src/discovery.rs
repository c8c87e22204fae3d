//! The ROS topics of a graph, taken raw as their publishers appear: the part the recorder
//! and the Foxglove bridge share.
//!
//! [`Topics::discover`] looks at the publishers the node's participant has discovered. For
//! each wanted topic it has not seen, it takes the type from discovery, the schema from
//! `liayn_msgs`, the type hash from the publishers' user data, and a QoS that matches every
//! publisher present ([`crate::qos`]). [`Topics::take`] subscribes with a raw reader owned
//! by the node: the recorder at once, the bridge while a client watches the topic.
//! [`read_topic`] then passes each message to a [`TopicSink`], bytes untouched, with its
//! receive time (or the newest `/clock` under `use_sim_time`) and its publish time.

use std::cell::{Cell, RefCell};
use std::collections::{BTreeMap, BTreeSet};
use std::rc::Rc;

use futures::StreamExt;
use liayn_bag::TopicSpec;
use liayn_msgs::rosgraph_msgs::Clock;
use liayn_ros::names::to_ros2_name;
use liayn_ros::node::RosNode;
use ros2_client::MessageTypeName;
use rustdds::discovery::DiscoveredWriterData;

use crate::error::{Error, Result};
use crate::qos::{describe, offered_profile, recording_qos, with_override};
use crate::raw::{
    ros_topic_of, ros_type_of, split_ros_type, timestamp_ns, RawAdapter, RawMessage, RawReader,
};

/// What to do with a type whose definition liayn_msgs does not have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnknownTypes {
    Skip,
    EmptySchema,
}

/// Where the topics go: a bag (the recorder), Foxglove channels (the bridge).
pub trait TopicSink {
    /// A new topic. Returns its index for [`TopicSink::store`], or `None` when the sink no
    /// longer takes topics (it is being finished).
    fn add_topic(&mut self, spec: TopicSpec) -> Result<Option<usize>>;
    /// One message of topic `index`, serialized as a bag stores it.
    fn store(&mut self, index: usize, msg: &RawMessage, log_time: u64, publish_time: u64);
    /// The name of topic `index`, for warnings.
    fn topic_name(&self, index: usize) -> String;
}

/// Which topics to take, and what the log lines call taking one.
pub struct Wanted {
    /// Every ROS topic discovered, or only `names`.
    pub all: bool,
    /// Resolved topic names (ignored with `all`).
    pub names: BTreeSet<String>,
    pub unknown_types: UnknownTypes,
    /// Per-topic QoS policies that replace the chosen ones (`--qos-profile-overrides-path`).
    pub qos_overrides: BTreeMap<String, liayn_bag::QosOverride>,
    /// `recording`, `bridging`: the log lines say "recording /x", "not bridging /y".
    pub verb: &'static str,
    /// How to take a topic of an unknown type anyway, for the line that skips one
    /// (empty: there is no way).
    pub unknown_types_hint: &'static str,
}

/// A topic found on the graph: what a sink needs to know of it, and how to subscribe.
#[derive(Debug, Clone)]
pub struct Found {
    pub spec: TopicSpec,
    /// The QoS that matches every publisher seen ([`recording_qos`]).
    pub qos: ros2_client::QosProfile,
    pub publishers: usize,
}

/// What the node knows of one ROS topic it saw on the graph.
enum Seen {
    /// Subscribed, with the reader's reliability and durability.
    Taken {
        type_name: String,
        reliable: bool,
        latched: bool,
        writers: BTreeSet<rustdds::GUID>,
    },
    /// Not taken, and the reason was logged.
    Skipped,
}

/// The topics of the graph, grouped: (type name, writers' data).
fn graph_topics(
    participant: &rustdds::DomainParticipant,
) -> BTreeMap<String, Vec<(String, DiscoveredWriterData)>> {
    let mut topics: BTreeMap<String, Vec<(String, DiscoveredWriterData)>> = BTreeMap::new();
    for w in participant.discovered_writers() {
        let data = &w.publication_topic_data;
        if let Some(topic) = ros_topic_of(&data.topic_name) {
            let dds_type = data.type_name.clone();
            topics.entry(topic).or_default().push((dds_type, w));
        }
    }
    topics
}

/// The RIHS01 type hash that ROS 2 (Jazzy) middlewares put in an endpoint's user data as
/// `typehash=RIHS01_...;`.
pub(crate) fn type_hash(user_data: &[u8]) -> Option<String> {
    let text = std::str::from_utf8(user_data).ok()?;
    text.split(';')
        .find_map(|kv| kv.trim().strip_prefix("typehash="))
        .filter(|h| h.starts_with("RIHS01_"))
        .map(str::to_owned)
}

/// The node's DDS side: where to subscribe, what to take, what it has seen.
pub struct Topics<'a> {
    node: &'a mut RosNode,
    participant: rustdds::DomainParticipant,
    subscriber: rustdds::Subscriber,
    wanted: Wanted,
    seen: BTreeMap<String, Seen>,
    /// Topics seen and not taken, with why.
    pub skipped: Vec<(String, String)>,
}

impl<'a> Topics<'a> {
    /// The topics `wanted` on the graph of `node`'s participant.
    pub fn new(
        node: &'a mut RosNode,
        participant: rustdds::DomainParticipant,
        wanted: Wanted,
    ) -> Result<Self> {
        let subscriber = participant
            .create_subscriber(&rustdds::QosPolicyBuilder::new().build())
            .map_err(|e| Error::Create {
                what: "a DDS subscriber".into(),
                source: e.into(),
            })?;
        Ok(Topics {
            node,
            participant,
            subscriber,
            wanted,
            seen: BTreeMap::new(),
            skipped: Vec::new(),
        })
    }

    fn skip(&mut self, topic: &str, reason: String, requested: bool) {
        let verb = self.wanted.verb;
        if requested {
            tracing::warn!("not {verb} {topic}: {reason}");
        } else {
            tracing::info!("not {verb} {topic}: {reason}");
        }
        self.skipped.push((topic.to_owned(), reason));
        self.seen.insert(topic.to_owned(), Seen::Skipped);
    }

    /// The schema for `type_name` on `topic`, or `None` when the topic is skipped for it.
    fn schema_of(&mut self, topic: &str, type_name: &str, requested: bool) -> Option<String> {
        match liayn_msgs::find_message(type_name) {
            Some(spec) => Some((spec.schema_text)()),
            None if self.wanted.unknown_types == UnknownTypes::EmptySchema => {
                tracing::warn!(
                    "{topic}: liayn_msgs does not define {type_name}; {} it with an empty \
                     schema (readers that decode by schema cannot decode it)",
                    self.wanted.verb
                );
                Some(String::new())
            }
            None => {
                self.skip(
                    topic,
                    format!(
                        "liayn_msgs does not define {type_name}, so there is no schema to give \
                         for it{}",
                        self.wanted.unknown_types_hint
                    ),
                    requested,
                );
                None
            }
        }
    }

    /// The wanted topics that have appeared since the last call, each with the QoS to take
    /// it with. Nothing is subscribed yet: [`Topics::take`] does that.
    pub fn discover(&mut self) -> Vec<Found> {
        let mut new = Vec::new();
        for (topic, writers) in graph_topics(&self.participant) {
            let requested = self.wanted.names.contains(&topic);
            if !self.wanted.all && !requested {
                continue;
            }
            if let Some(seen) = self.seen.get_mut(&topic) {
                if let Seen::Taken {
                    type_name,
                    reliable,
                    latched,
                    writers: known,
                } = seen
                {
                    check_late_writers(&topic, type_name, *reliable, *latched, known, &writers);
                }
                continue;
            }
            let dds_type = &writers[0].0;
            let Some(type_name) = ros_type_of(dds_type) else {
                self.skip(
                    &topic,
                    format!("DDS type {dds_type} is not a ROS 2 message type"),
                    requested,
                );
                continue;
            };
            if writers.iter().any(|(t, _)| t != dds_type) {
                tracing::warn!(
                    "{topic}: publishers of several types; {} those of {type_name}",
                    self.wanted.verb
                );
            }
            let writers: Vec<&DiscoveredWriterData> = writers
                .iter()
                .filter(|(t, _)| t == dds_type)
                .map(|(_, w)| w)
                .collect();
            let Some(schema) = self.schema_of(&topic, &type_name, requested) else {
                continue;
            };
            let offers: Vec<_> = writers
                .iter()
                .map(|w| offered_profile(&w.publication_topic_data))
                .collect();
            let qos = match self.wanted.qos_overrides.get(&topic) {
                Some(o) => with_override(recording_qos(&offers), o),
                None => recording_qos(&offers),
            };
            self.seen.insert(
                topic.clone(),
                Seen::Taken {
                    type_name: type_name.clone(),
                    reliable: matches!(
                        qos.reliability,
                        ros2_client::qos::Reliability::Reliable { .. }
                    ),
                    latched: qos.durability == ros2_client::qos::Durability::TransientLocal,
                    writers: writers
                        .iter()
                        .map(|w| w.publication_topic_data.key)
                        .collect(),
                },
            );
            let spec = TopicSpec {
                name: topic,
                type_name: type_name.clone(),
                schema,
                offered_qos_profiles: offers,
                // What the publishers announce, else the hash of liayn's mirror of the
                // type (the schema given is that mirror's definition too).
                type_description_hash: writers
                    .iter()
                    .find_map(|w| type_hash(&w.user_data))
                    .or_else(|| liayn_msgs::find_message(&type_name).map(|m| (m.type_hash)()))
                    .unwrap_or_default(),
            };
            new.push(Found {
                spec,
                qos,
                publishers: writers.len(),
            });
        }
        new
    }

    /// Subscribes to a topic [`Topics::discover`] found, with a raw reader that is the
    /// node's subscription (as rosbag2's and foxglove_bridge's are).
    pub fn take(&mut self, found: &Found) -> Result<RawReader> {
        let reader = self.subscribe(&found.spec.name, &found.spec.type_name, &found.qos)?;
        self.node.register_reader(rustdds::RTPSEntity::guid(&reader));
        tracing::info!(
            "{} {} ({}): {} publisher(s), subscribed {}",
            self.wanted.verb,
            found.spec.name,
            found.spec.type_name,
            found.publishers,
            describe(&found.qos)
        );
        Ok(reader)
    }

    /// Takes a reader of [`Topics::take`] off the node's graph entry; the caller drops it.
    pub fn release(&mut self, reader: rustdds::GUID) {
        self.node.unregister_reader(reader);
    }

    fn subscribe(
        &self,
        topic: &str,
        type_name: &str,
        qos: &ros2_client::QosProfile,
    ) -> Result<RawReader> {
        let create = |source| Error::Create {
            what: format!("a subscription to {topic}"),
            source,
        };
        let (pkg, ty) = split_ros_type(type_name).ok_or_else(|| Error::Create {
            what: format!("a subscription to {topic}"),
            source: ros2_client::CreateError::BadParameter {
                reason: format!("type {type_name} is not pkg/msg/Type"),
            },
        })?;
        let dds_topic = self
            .node
            .inner()
            .create_topic(&to_ros2_name(topic)?, MessageTypeName::new(pkg, ty), qos)
            .map_err(create)?;
        self.subscriber
            .create_simple_datareader_no_key::<RawMessage, RawAdapter>(&dds_topic, Some(qos.into()))
            .map_err(|e| create(e.into()))
    }
}

/// Warns once about each publisher that joined a taken topic and that the subscription
/// cannot match (or that publishes another type).
fn check_late_writers(
    topic: &str,
    type_name: &str,
    reliable: bool,
    latched: bool,
    known: &mut BTreeSet<rustdds::GUID>,
    writers: &[(String, DiscoveredWriterData)],
) {
    for (dds_type, w) in writers {
        let data = &w.publication_topic_data;
        if !known.insert(data.key) {
            continue;
        }
        let offer = offered_profile(data);
        let problem = if ros_type_of(dds_type).as_deref() != Some(type_name) {
            Some(format!("it publishes {dds_type}"))
        } else if reliable && offer.reliability == liayn_bag::qos::Reliability::BestEffort {
            Some("it is best effort and the subscription reliable".to_owned())
        } else if latched && offer.durability == liayn_bag::qos::Durability::Volatile {
            Some("it is volatile and the subscription transient local".to_owned())
        } else {
            None
        };
        match problem {
            Some(p) => tracing::warn!(
                "{topic}: a publisher joined whose messages are not taken: {p} \
                 (the subscription was made for the publishers present when it was created)"
            ),
            None => tracing::info!("{topic}: another publisher joined"),
        }
    }
}

/// The node's time with `use_sim_time`: the newest `/clock` heard.
pub struct SimClock {
    clock: ros2_client::Subscription<Clock>,
    now_ns: Cell<u64>,
}

impl SimClock {
    /// Subscribes `node` to `/clock`.
    pub fn new(node: &mut RosNode) -> Result<SimClock> {
        let (clock, name) = node.subscription::<Clock>("/clock", liayn_ros::qos::clock())?;
        tracing::info!("use_sim_time: log times are the simulated time of {name}");
        Ok(SimClock {
            clock,
            now_ns: Cell::new(0),
        })
    }

    /// The newest `/clock` (every sample the subscription holds is taken first, so a
    /// message that follows its step's clock on the wire gets that step's time).
    pub fn now_ns(&self) -> u64 {
        while let Ok(Some((msg, _))) = self.clock.take() {
            let t = msg.clock;
            let ns = u64::try_from(t.sec).unwrap_or(0) * 1_000_000_000 + u64::from(t.nanosec);
            self.now_ns.set(self.now_ns.get().max(ns));
        }
        self.now_ns.get()
    }
}

/// Passes every message that arrives on `reader` to `sink` as topic `index`.
pub async fn read_topic<S: TopicSink>(
    reader: RawReader,
    index: usize,
    sink: Rc<RefCell<S>>,
    sim_clock: Option<Rc<SimClock>>,
) {
    let stream = reader.as_async_stream();
    futures::pin_mut!(stream);
    let mut errors = 0u64;
    while let Some(received) = stream.next().await {
        match received {
            Ok(change) => {
                let received = timestamp_ns(change.receive_instant);
                let log_time = sim_clock.as_ref().map_or(received, |c| c.now_ns());
                let publish_time = change
                    .source_timestamp()
                    .filter(|t| *t != rustdds::Timestamp::INVALID)
                    .map_or(received, timestamp_ns);
                let msg = change.into_value();
                sink.borrow_mut().store(index, &msg, log_time, publish_time);
            }
            Err(e) => {
                errors += 1;
                if errors.is_power_of_two() {
                    let topic = sink.borrow().topic_name(index);
                    tracing::warn!("{topic}: a sample could not be read ({errors} so far): {e}");
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_hashes_come_from_user_data() {
        let h = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
        assert_eq!(
            type_hash(format!("typehash={h};").as_bytes()).as_deref(),
            Some(h)
        );
        assert_eq!(type_hash(b"other=1;"), None);
        assert_eq!(type_hash(b"typehash=md5;"), None);
        assert_eq!(type_hash(&[0xff, 0xfe]), None);
    }
}
