//! The in-process transport: nodes composed in one process (like a ROS 2 component
//! container) exchange messages through a shared [`Bus`], without serialisation.
//!
//! Each subscription has its own bounded queue, so every subscriber sees every message
//! of a stream (as with DDS) and a slow one holds the publisher back rather than growing
//! a queue. Topic names resolve exactly as over DDS, so a node's remaps and namespace
//! mean the same in both modes.

use std::any::Any;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use liayn_ros::launch::NodeSetup;
use liayn_ros::names::resolve_topic_name;
use liayn_ros::ros_args::RemapRule;
use ros2_client::NodeName;

use crate::qos::{QosKind, STREAM_WAIT};
use crate::transport::{
    Error, Message, PublishBackend, PublishError, Publisher, RecvError, SubscribeBackend,
    Subscription, Transport,
};

/// The topics of one process, shared by its composed nodes. Cloning shares the bus.
#[derive(Clone, Default)]
pub struct Bus {
    topics: Arc<Mutex<HashMap<String, Entry>>>,
}

struct Entry {
    type_name: &'static str,
    kind: QosKind,
    topic: Arc<dyn Any + Send + Sync>,
}

impl Bus {
    pub fn new() -> Bus {
        Bus::default()
    }

    fn topic<M: Message>(&self, name: &str, kind: QosKind) -> Result<Arc<Topic<M>>, Error> {
        let mut topics = lock(&self.topics);
        let entry = topics.entry(name.to_owned()).or_insert_with(|| Entry {
            type_name: M::TYPE_NAME,
            kind,
            topic: Arc::new(Topic::<M>::new(kind)),
        });
        if entry.kind != kind {
            return Err(Error::QosMismatch {
                topic: name.to_owned(),
                existing: entry.kind,
                requested: kind,
            });
        }
        entry
            .topic
            .clone()
            .downcast::<Topic<M>>()
            .map_err(|_| Error::TypeMismatch {
                topic: name.to_owned(),
                existing: entry.type_name,
                requested: M::TYPE_NAME,
            })
    }
}

/// A poisoned lock only means another node panicked while holding it; the queues are
/// still consistent (every update is a single push or pop), so go on.
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

struct Topic<M> {
    kind: QosKind,
    state: Mutex<State<M>>,
    /// Signalled when a message is queued.
    data: Condvar,
    /// Signalled when a queue has room again (a take, or a subscriber left).
    room: Condvar,
}

struct State<M> {
    /// Latest kind: the current value, for subscribers that join later.
    latest: Option<M>,
    queues: BTreeMap<u64, VecDeque<M>>,
    next_id: u64,
    publishers: usize,
}

impl<M: Clone> Topic<M> {
    fn new(kind: QosKind) -> Self {
        Topic {
            kind,
            state: Mutex::new(State {
                latest: None,
                queues: BTreeMap::new(),
                next_id: 0,
                publishers: 0,
            }),
            data: Condvar::new(),
            room: Condvar::new(),
        }
    }

    fn publish(&self, topic: &str, msg: M) -> Result<(), PublishError<M>> {
        let depth = self.kind.depth();
        let mut state = lock(&self.state);
        match self.kind {
            QosKind::Latest => {
                for q in state.queues.values_mut() {
                    q.clear();
                    q.push_back(msg.clone());
                }
                state.latest = Some(msg);
            }
            QosKind::Events | QosKind::Control | QosKind::Monitor => {
                for q in state.queues.values_mut() {
                    if q.len() >= depth {
                        q.pop_front();
                    }
                    q.push_back(msg.clone());
                }
            }
            QosKind::Stream => {
                // All or nothing: wait until every subscriber has room, so that a retry
                // after back-pressure never duplicates a message for anyone.
                let deadline = Instant::now() + STREAM_WAIT;
                while state.queues.values().any(|q| q.len() >= depth) {
                    let now = Instant::now();
                    if now >= deadline {
                        return Err(PublishError::Backpressure {
                            topic: topic.to_owned(),
                            waited: STREAM_WAIT,
                            message: msg,
                        });
                    }
                    state = self
                        .room
                        .wait_timeout(state, deadline - now)
                        .unwrap_or_else(|e| e.into_inner())
                        .0;
                }
                for q in state.queues.values_mut() {
                    q.push_back(msg.clone());
                }
            }
        }
        drop(state);
        self.data.notify_all();
        Ok(())
    }

    fn subscribe(&self) -> u64 {
        let mut state = lock(&self.state);
        let id = state.next_id;
        state.next_id += 1;
        let queue = state.latest.iter().cloned().collect();
        state.queues.insert(id, queue);
        id
    }

    fn take(&self, id: u64, timeout: Duration) -> Option<M> {
        let deadline = Instant::now() + timeout;
        let mut state = lock(&self.state);
        loop {
            if let Some(msg) = state.queues.get_mut(&id).and_then(VecDeque::pop_front) {
                drop(state);
                self.room.notify_all();
                return Some(msg);
            }
            let now = Instant::now();
            if now >= deadline {
                return None;
            }
            state = self
                .data
                .wait_timeout(state, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }
}

struct InProcessPublisher<M> {
    topic: Arc<Topic<M>>,
}

impl<M: Message> PublishBackend<M> for InProcessPublisher<M> {
    fn publish(&self, topic: &str, msg: M) -> Result<(), PublishError<M>> {
        self.topic.publish(topic, msg)
    }
    fn subscription_count(&self) -> usize {
        lock(&self.topic.state).queues.len()
    }
    fn delivered(&self, _timeout: Duration) -> bool {
        true
    }
    fn idle(&self, duration: Duration) {
        std::thread::sleep(duration);
    }
}

impl<M> Drop for InProcessPublisher<M> {
    fn drop(&mut self) {
        lock(&self.topic.state).publishers -= 1;
    }
}

struct InProcessSubscription<M> {
    topic: Arc<Topic<M>>,
    id: u64,
}

impl<M: Message> SubscribeBackend<M> for InProcessSubscription<M> {
    fn try_recv(&mut self, _topic: &str) -> Result<Option<M>, RecvError> {
        Ok(self.topic.take(self.id, Duration::ZERO))
    }
    fn recv_timeout(&mut self, _topic: &str, timeout: Duration) -> Result<Option<M>, RecvError> {
        Ok(self.topic.take(self.id, timeout))
    }
    fn publisher_count(&self) -> usize {
        lock(&self.topic.state).publishers
    }
    fn idle(&self, duration: Duration) {
        std::thread::sleep(duration);
    }
}

impl<M> Drop for InProcessSubscription<M> {
    fn drop(&mut self) {
        lock(&self.topic.state).queues.remove(&self.id);
        // A publisher waiting for this subscriber's room must not wait any longer.
        self.topic.room.notify_all();
    }
}

/// One node's view of a [`Bus`]: its name and remaps, for resolving topic names.
pub struct InProcess {
    bus: Bus,
    node: NodeName,
    original_name: String,
    remaps: Vec<RemapRule>,
}

impl InProcess {
    /// Node `node` (originally named `original_name`, what `node:` remap prefixes refer
    /// to) with `remaps`, on `bus`.
    pub fn new(
        bus: Bus,
        node: NodeName,
        original_name: impl Into<String>,
        remaps: Vec<RemapRule>,
    ) -> InProcess {
        InProcess {
            bus,
            node,
            original_name: original_name.into(),
            remaps,
        }
    }

    /// The node of `setup` (its resolved name and its `--ros-args` remaps), on `bus`.
    pub fn for_setup(bus: Bus, setup: &NodeSetup) -> InProcess {
        InProcess::new(
            bus,
            setup.name.clone(),
            setup.original_name,
            setup.ros.remaps.clone(),
        )
    }

    pub fn node_name(&self) -> &NodeName {
        &self.node
    }
}

impl Transport for InProcess {
    fn node_name(&self) -> String {
        self.node.fully_qualified_name()
    }

    fn resolve(&self, topic: &str) -> Result<String, Error> {
        Ok(resolve_topic_name(
            topic,
            &self.node,
            &self.original_name,
            &self.remaps,
        )?)
    }

    fn publisher<M: Message>(&mut self, topic: &str, kind: QosKind) -> Result<Publisher<M>, Error> {
        let name = self.resolve(topic)?;
        let topic = self.bus.topic::<M>(&name, kind)?;
        lock(&topic.state).publishers += 1;
        Ok(Publisher::new(
            name,
            kind,
            Box::new(InProcessPublisher { topic }),
        ))
    }

    fn subscription<M: Message>(
        &mut self,
        topic: &str,
        kind: QosKind,
    ) -> Result<Subscription<M>, Error> {
        let name = self.resolve(topic)?;
        let topic = self.bus.topic::<M>(&name, kind)?;
        let id = topic.subscribe();
        Ok(Subscription::new(
            name,
            kind,
            Box::new(InProcessSubscription { topic, id }),
        ))
    }

    fn idle(&self, duration: Duration) {
        std::thread::sleep(duration);
    }
}
