//! The DDS transport: one ROS 2 node ([`liayn_ros::node::RosNode`]) per [`Dds`], its
//! topics resolved and remapped by that node, on the participant of
//! [`liayn_ros::context`] (loopback only unless asked otherwise), so ROS 2 tools see
//! every topic.
//!
//! The node's spinner (discovery, graph events, parameter services) runs on a thread of its
//! own ([`liayn_ros::node::RosNode::start_spinner`]), so the node answers `ros2 param` while
//! it computes; data flows on rustdds's own threads. Waits (in
//! [`Subscription::recv_timeout`], the `wait_for_*` calls and [`Transport::idle`]) run on
//! the node's tokio runtime.
//!
//! The endpoints share the node: they are neither `Send` nor `Sync`, and live on the
//! thread that created the transport, as in a single-threaded ROS 2 executor.

use std::cell::RefCell;
use std::collections::HashMap;
use std::rc::Rc;
use std::time::Duration;

use liayn_ros::node::{RosNode, Spinning};
use ros2_client::Gid;
use ros2_client::{MessageInfo, WriteError};

use crate::qos::QosKind;
use crate::transport::{
    Error, Message, PublishBackend, PublishError, Publisher, RecvError, SubscribeBackend,
    Subscription, Transport,
};

struct Shared {
    node: RefCell<RosNode>,
    spinning: Spinning,
}

impl Shared {
    fn idle(&self, duration: Duration) {
        self.spinning.run(async move { tokio::time::sleep(duration).await });
    }
}

/// The DDS transport of one node.
pub struct Dds {
    shared: Rc<Shared>,
}

impl Dds {
    /// Takes `node` (made with [`liayn_ros::launch::NodeSetup::create_node`]; keep its
    /// context alive longer than this transport) and starts its spinner.
    pub fn new(mut node: RosNode) -> Result<Dds, Error> {
        let spinning = node.start_spinner()?;
        Ok(Dds {
            shared: Rc::new(Shared {
                node: RefCell::new(node),
                spinning,
            }),
        })
    }

    /// The node's fully qualified name.
    pub fn fully_qualified_name(&self) -> String {
        self.shared.node.borrow().fully_qualified_name()
    }

    /// Runs `work` with the node's spinner alongside (async work of the node itself).
    pub fn run<F: std::future::Future>(&self, work: F) -> F::Output {
        self.shared.spinning.run(work)
    }

    /// Leaves the graph: drops the node (peers learn it left) and lets the spinner
    /// finish. Drop every publisher and subscription first; a transport that still has
    /// endpoints is just dropped.
    pub fn finish(self) {
        match Rc::try_unwrap(self.shared) {
            Ok(shared) => shared.spinning.finish(shared.node.into_inner()),
            Err(_) => tracing::warn!("DDS transport finished with endpoints still open"),
        }
    }
}

impl Transport for Dds {
    fn resolve(&self, topic: &str) -> Result<String, Error> {
        Ok(self.shared.node.borrow().resolve(topic)?)
    }

    fn node_name(&self) -> String {
        self.fully_qualified_name()
    }

    fn publisher<M: Message>(&mut self, topic: &str, kind: QosKind) -> Result<Publisher<M>, Error> {
        let (publisher, name) = self
            .shared
            .node
            .borrow_mut()
            .publisher::<M>(topic, kind.profile())?;
        let waited = kind.wait();
        Ok(Publisher::new(
            name,
            kind,
            Box::new(DdsPublisher {
                publisher,
                waited,
                shared: self.shared.clone(),
            }),
        ))
    }

    fn subscription<M: Message>(
        &mut self,
        topic: &str,
        kind: QosKind,
    ) -> Result<Subscription<M>, Error> {
        self.subscription_with(topic, kind, kind.profile())
    }

    fn stream_subscription<M: Message>(
        &mut self,
        topic: &str,
        publishers: usize,
    ) -> Result<Subscription<M>, Error> {
        // RustDDS acknowledges a sample once it is in the reader's cache, and a keyless
        // topic's keep-last history counts the samples of all its writers together: with
        // 16 workers and the learner evaluating, a cache of 256 overwrote hundreds of
        // batches (the writers never waited). A workers' lead is bounded by its
        // `max_lead_steps` (~50 batches by default), far below 256 each.
        let depth = crate::qos::STREAM_DEPTH * publishers.max(1);
        let profile = QosKind::Stream.profile().history(ros2_client::qos::History::KeepLast { depth });
        self.subscription_with(topic, QosKind::Stream, profile)
    }

    fn idle(&self, duration: Duration) {
        self.shared.idle(duration);
    }

    fn live_parameters(&self) -> Option<liayn_ros::node::LiveParams> {
        Some(self.shared.node.borrow().live_parameters())
    }

    fn trigger_service(&mut self, name: &str) -> Result<Option<liayn_ros::service::TriggerServer>, Error> {
        Ok(Some(self.shared.node.borrow_mut().trigger_server(name)?))
    }

    fn trigger_client(&mut self, name: &str) -> Result<Option<liayn_ros::service::TriggerClient>, Error> {
        Ok(Some(self.shared.node.borrow_mut().trigger_client(name)?))
    }
}

impl Dds {
    fn subscription_with<M: Message>(
        &mut self,
        topic: &str,
        kind: QosKind,
        profile: ros2_client::QosProfile,
    ) -> Result<Subscription<M>, Error> {
        let (subscription, name) = self
            .shared
            .node
            .borrow_mut()
            .subscription::<M>(topic, profile)?;
        Ok(Subscription::new(
            name,
            kind,
            Box::new(DdsSubscription {
                subscription,
                check_gaps: kind == QosKind::Stream,
                last_sequence: HashMap::new(),
                after_gap: None,
                shared: self.shared.clone(),
            }),
        ))
    }
}

struct DdsPublisher<M: Message> {
    publisher: ros2_client::Publisher<M>,
    /// What the QoS lets rustdds wait before it reports a full window.
    waited: Duration,
    shared: Rc<Shared>,
}

impl<M: Message> PublishBackend<M> for DdsPublisher<M> {
    fn publish(&self, topic: &str, msg: M) -> Result<(), PublishError<M>> {
        match self.publisher.publish(msg) {
            Ok(()) => Ok(()),
            Err(WriteError::WouldBlock { data }) => Err(PublishError::Backpressure {
                topic: topic.to_owned(),
                waited: self.waited,
                message: data,
            }),
            Err(e) => Err(PublishError::Failed {
                topic: topic.to_owned(),
                reason: e.to_string(),
            }),
        }
    }

    fn subscription_count(&self) -> usize {
        self.publisher
            .get_subscription_count(self.shared.node.borrow().inner())
    }

    fn delivered(&self, timeout: Duration) -> bool {
        self.publisher.wait_for_acknowledgments(timeout).unwrap_or(false)
    }

    fn idle(&self, duration: Duration) {
        self.shared.idle(duration);
    }
}

struct DdsSubscription<M: Message> {
    subscription: ros2_client::Subscription<M>,
    /// Stream topics: report gaps in each publisher's sequence numbers.
    check_gaps: bool,
    last_sequence: HashMap<Gid, i64>,
    /// The message right after a reported gap, returned by the next receive.
    after_gap: Option<M>,
    shared: Rc<Shared>,
}

impl<M: Message> DdsSubscription<M> {
    fn accept(&mut self, topic: &str, msg: M, info: &MessageInfo) -> Result<Option<M>, RecvError> {
        if !self.check_gaps {
            return Ok(Some(msg));
        }
        let (publisher, sequence) = (info.publisher_gid(), info.sequence_number());
        match self.last_sequence.insert(publisher, sequence) {
            Some(last) if sequence > last + 1 => {
                self.after_gap = Some(msg);
                let missed = (sequence - last - 1) as u64;
                tracing::error!(
                    "{topic}: {missed} message(s) lost before sequence number {sequence}"
                );
                Err(RecvError::Lost {
                    topic: topic.to_owned(),
                    publisher: format!("{publisher:?}"),
                    sequence,
                    missed,
                })
            }
            _ => Ok(Some(msg)),
        }
    }

    fn read_error(topic: &str, e: impl std::fmt::Debug) -> RecvError {
        RecvError::Read {
            topic: topic.to_owned(),
            reason: format!("{e:?}"),
        }
    }
}

impl<M: Message> SubscribeBackend<M> for DdsSubscription<M> {
    fn try_recv(&mut self, topic: &str) -> Result<Option<M>, RecvError> {
        if let Some(msg) = self.after_gap.take() {
            return Ok(Some(msg));
        }
        match self.subscription.take() {
            Ok(Some((msg, info))) => self.accept(topic, msg, &info),
            Ok(None) => Ok(None),
            Err(e) => Err(Self::read_error(topic, e)),
        }
    }

    fn try_recv_stamped(&mut self, topic: &str) -> Result<Option<(M, Option<i64>)>, RecvError> {
        if let Some(msg) = self.after_gap.take() {
            return Ok(Some((msg, None)));
        }
        match self.subscription.take() {
            Ok(Some((msg, info))) => {
                let stamp = info.source_timestamp().map(|t| t.to_nanos());
                Ok(self.accept(topic, msg, &info)?.map(|m| (m, stamp)))
            }
            Ok(None) => Ok(None),
            Err(e) => Err(Self::read_error(topic, e)),
        }
    }

    fn recv_timeout(&mut self, topic: &str, timeout: Duration) -> Result<Option<M>, RecvError> {
        if let Some(msg) = self.try_recv(topic)? {
            return Ok(Some(msg));
        }
        let received = {
            let take = self.subscription.async_take();
            // The timer is made on the runtime (tokio's timers need its context).
            self.shared.spinning.run(async {
                tokio::select! {
                    r = take => Some(r),
                    () = tokio::time::sleep(timeout) => None,
                }
            })
        };
        match received {
            None => Ok(None),
            Some(Ok((msg, info))) => self.accept(topic, msg, &info),
            Some(Err(e)) => Err(Self::read_error(topic, e)),
        }
    }

    fn publisher_count(&self) -> usize {
        self.subscription
            .get_publisher_count(self.shared.node.borrow().inner())
    }

    fn idle(&self, duration: Duration) {
        self.shared.idle(duration);
    }
}
