//! The publish/subscribe interface the nodes are written against.

use std::time::{Duration, Instant};

use liayn_msgs::RosMessage;

use crate::qos::QosKind;

/// A message type the transports carry.
pub trait Message: RosMessage + Send {}
impl<M: RosMessage + Send> Message for M {}

/// Why an endpoint cannot be created.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Boxed: liayn_ros's error is large and endpoint creation is rare.
    #[error(transparent)]
    Ros(Box<liayn_ros::Error>),
    #[error(transparent)]
    Name(#[from] liayn_ros::names::NameError),
    #[error("{topic} carries {existing}; cannot open it for {requested}")]
    TypeMismatch {
        topic: String,
        existing: &'static str,
        requested: &'static str,
    },
    #[error("{topic} is a {existing:?} topic; cannot open it as {requested:?}")]
    QosMismatch {
        topic: String,
        existing: QosKind,
        requested: QosKind,
    },
}

impl From<liayn_ros::Error> for Error {
    fn from(e: liayn_ros::Error) -> Error {
        Error::Ros(Box::new(e))
    }
}

/// A message that was not published; the message comes back with the error.
#[derive(Debug, thiserror::Error)]
pub enum PublishError<M> {
    /// A reader stayed behind for `waited`: nothing was sent (to anyone), try again or
    /// slow down.
    #[error(
        "{topic}: back-pressure, a subscriber had no room for {waited:?}; the message was not sent"
    )]
    Backpressure {
        topic: String,
        waited: Duration,
        message: M,
    },
    /// The middleware failed (DDS only).
    #[error("{topic}: publishing failed: {reason}")]
    Failed { topic: String, reason: String },
}

impl<M> PublishError<M> {
    /// The message, to send again (none when the middleware kept it).
    pub fn into_message(self) -> Option<M> {
        match self {
            PublishError::Backpressure { message, .. } => Some(message),
            PublishError::Failed { .. } => None,
        }
    }
}

/// A message that could not be received.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RecvError {
    /// Stream topics only: `missed` messages of one publisher were overwritten before
    /// this subscriber took them. The next receive returns the message after the gap.
    #[error(
        "{topic}: {missed} message(s) from publisher {publisher} lost before sequence number {sequence} (the subscriber fell behind)"
    )]
    Lost {
        topic: String,
        publisher: String,
        sequence: i64,
        missed: u64,
    },
    /// A sample that does not decode (DDS only).
    #[error("{topic}: unreadable message: {reason}")]
    Read { topic: String, reason: String },
}

/// One transport as a node sees it: typed endpoints on ROS topic names, resolved
/// against the node's name and namespace and remapped as rcl does.
pub trait Transport {
    /// The fully qualified name `topic` has for this node.
    fn resolve(&self, topic: &str) -> Result<String, Error>;
    /// The node's fully qualified name (`/namespace/name`).
    fn node_name(&self) -> String;
    /// A publisher of `M` on `topic`.
    fn publisher<M: Message>(&mut self, topic: &str, kind: QosKind) -> Result<Publisher<M>, Error>;
    /// A subscription to `M` on `topic`.
    fn subscription<M: Message>(
        &mut self,
        topic: &str,
        kind: QosKind,
    ) -> Result<Subscription<M>, Error>;
    /// A subscription to a [`QosKind::Stream`] topic that `publishers` publishers feed
    /// (the workers of `/transitions`): it holds [`crate::qos::STREAM_DEPTH`] untaken
    /// messages per publisher, so that no publisher's burst overwrites another's while the
    /// node is busy (an evaluation). In-process every publisher already waits for room.
    fn stream_subscription<M: Message>(
        &mut self,
        topic: &str,
        publishers: usize,
    ) -> Result<Subscription<M>, Error> {
        let _ = publishers;
        self.subscription(topic, QosKind::Stream)
    }
    /// Waits `duration`, letting the transport do its background work meanwhile (DDS:
    /// the node's discovery and parameter services).
    fn idle(&self, duration: Duration);
    /// The node's live parameters as `ros2 param set` changes them (DDS); `None` where the
    /// transport has no ROS node (the in-process bus).
    fn live_parameters(&self) -> Option<liayn_ros::node::LiveParams> {
        None
    }

    /// A `std_srvs/srv/Trigger` service of this node at `name` (the simulator's `~/reset`):
    /// over DDS a ROS 2 service that `ros2 service call` reaches; `None` where the
    /// transport has no services (the in-process bus, whose nodes reach each other by
    /// topics).
    fn trigger_service(&mut self, _name: &str) -> Result<Option<liayn_ros::service::TriggerServer>, Error> {
        Ok(None)
    }
    /// A `std_srvs/srv/Trigger` client of the service `name` (a robot's reset); `None`
    /// where the transport has no services.
    fn trigger_client(&mut self, _name: &str) -> Result<Option<liayn_ros::service::TriggerClient>, Error> {
        Ok(None)
    }
}

/// What a transport implements for a publisher.
pub(crate) trait PublishBackend<M> {
    fn publish(&self, topic: &str, msg: M) -> Result<(), PublishError<M>>;
    fn subscription_count(&self) -> usize;
    /// Waits up to `timeout` until every matched reader has what was published.
    fn delivered(&self, timeout: Duration) -> bool;
    fn idle(&self, duration: Duration);
}

/// What a transport implements for a subscription.
pub(crate) trait SubscribeBackend<M> {
    fn try_recv(&mut self, topic: &str) -> Result<Option<M>, RecvError>;
    /// The next message with when its publisher wrote it (wall clock, ns since the Unix
    /// epoch; DDS: the sample's source timestamp), `None` where the transport has no stamp.
    fn try_recv_stamped(&mut self, topic: &str) -> Result<Option<(M, Option<i64>)>, RecvError> {
        Ok(self.try_recv(topic)?.map(|m| (m, None)))
    }
    fn recv_timeout(&mut self, topic: &str, timeout: Duration) -> Result<Option<M>, RecvError>;
    fn publisher_count(&self) -> usize;
    fn idle(&self, duration: Duration);
}

/// Polls `ready` every 10 ms, idling the transport in between, until it holds or
/// `timeout` passes.
fn wait_until(timeout: Duration, idle: impl Fn(Duration), ready: impl Fn() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    loop {
        if ready() {
            return true;
        }
        let now = Instant::now();
        if now >= deadline {
            return false;
        }
        idle((deadline - now).min(Duration::from_millis(10)));
    }
}

/// A typed publisher on one topic.
pub struct Publisher<M> {
    topic: String,
    kind: QosKind,
    backend: Box<dyn PublishBackend<M>>,
}

impl<M> Publisher<M> {
    pub(crate) fn new(topic: String, kind: QosKind, backend: Box<dyn PublishBackend<M>>) -> Self {
        Publisher {
            topic,
            kind,
            backend,
        }
    }

    /// The fully qualified topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    pub fn kind(&self) -> QosKind {
        self.kind
    }

    /// Publishes `msg` (see [`crate::qos`] for what each kind does when a reader is
    /// behind). A stream publisher may wait up to [`crate::qos::STREAM_WAIT`] and then
    /// returns [`PublishError::Backpressure`] with the message: it is never dropped
    /// without the caller knowing.
    pub fn publish(&self, msg: M) -> Result<(), PublishError<M>> {
        self.backend.publish(&self.topic, msg)
    }

    /// The subscriptions matched now (DDS: as discovery knows them).
    pub fn subscription_count(&self) -> usize {
        self.backend.subscription_count()
    }

    /// Waits up to `timeout` until every matched reader has all that was published (DDS:
    /// acknowledged it; in-process it is in their queues already); false, with a warning,
    /// on time-out. A node calls it after its last weights, before it leaves: a
    /// participant that closes at once loses the samples it has not sent yet, and its
    /// peers would wait for them in vain.
    pub fn flush(&self, timeout: Duration) -> bool {
        let delivered = self.backend.delivered(timeout);
        if !delivered {
            tracing::warn!("{}: not every reader acknowledged the last message within {timeout:?}", self.topic);
        }
        delivered
    }

    /// Waits until at least `n` subscriptions are matched; false on time-out.
    pub fn wait_for_subscribers(&self, n: usize, timeout: Duration) -> bool {
        wait_until(
            timeout,
            |d| self.backend.idle(d),
            || self.subscription_count() >= n,
        )
    }
}

/// A typed subscription to one topic.
pub struct Subscription<M> {
    topic: String,
    kind: QosKind,
    backend: Box<dyn SubscribeBackend<M>>,
}

impl<M> Subscription<M> {
    pub(crate) fn new(topic: String, kind: QosKind, backend: Box<dyn SubscribeBackend<M>>) -> Self {
        Subscription {
            topic,
            kind,
            backend,
        }
    }

    /// The fully qualified topic name.
    pub fn topic(&self) -> &str {
        &self.topic
    }

    pub fn kind(&self) -> QosKind {
        self.kind
    }

    /// The next message if one is waiting.
    pub fn try_recv(&mut self) -> Result<Option<M>, RecvError> {
        self.backend.try_recv(&self.topic)
    }

    /// The next message, waiting up to `timeout` for one.
    pub fn recv_timeout(&mut self, timeout: Duration) -> Result<Option<M>, RecvError> {
        self.backend.recv_timeout(&self.topic, timeout)
    }

    /// The next message if one is waiting, with when its publisher wrote it (wall clock, ns
    /// since the Unix epoch; DDS: the sample's source timestamp; `None` in-process).
    pub fn try_recv_stamped(&mut self) -> Result<Option<(M, Option<i64>)>, RecvError> {
        self.backend.try_recv_stamped(&self.topic)
    }

    /// The publishers matched now (DDS: as discovery knows them).
    pub fn publisher_count(&self) -> usize {
        self.backend.publisher_count()
    }

    /// Waits until at least `n` publishers are matched; false on time-out.
    pub fn wait_for_publishers(&self, n: usize, timeout: Duration) -> bool {
        wait_until(
            timeout,
            |d| self.backend.idle(d),
            || self.publisher_count() >= n,
        )
    }
}
