//! The transport layer of the liayn nodes: typed publish/subscribe on ROS topic names
//! (messages only: what they mean to the method, replay rows and networks, is `liayn_nodes`'s)
//! with two implementations, so that a node is written once and runs either composed in
//! one process or as its own process on DDS.
//!
//! | module | what |
//! |---|---|
//! | [`transport`] | the [`Transport`] trait, [`Publisher`], [`Subscription`], their errors |
//! | [`qos`] | [`QosKind`]: `Latest` (weights), `Stream` (transitions), `Events` (evaluations) |
//! | [`in_process`] | [`InProcess`] on a shared [`Bus`]: bounded queues, no serialisation |
//! | [`dds`] | [`Dds`]: ros2-client endpoints of a [`liayn_ros::node::RosNode`] |
//! | [`weights`] | the weights codec: [`WeightsEncoder`], the validating [`WeightsDecoder`] |
//! | [`checksum`] | FNV-1a 64 of a weight set, as `msgs/msg/Weights.msg` defines it |
//! | [`receiver`] | [`WeightsReceiver`]: a weights subscription that refuses bad messages and goes on |
//!
//! ```
//! use liayn_msgs::msg::Weights;
//! use liayn_transport::{Bus, InProcess, QosKind, Transport};
//! use ros2_client::NodeName;
//!
//! let bus = Bus::new();
//! let node = |name| InProcess::new(bus.clone(), NodeName::new("/", name).unwrap(), name, vec![]);
//! let (mut trainer, mut policy) = (node("trainer"), node("policy"));
//! let publisher = trainer.publisher::<Weights>("/weights/actor", QosKind::Latest).unwrap();
//! publisher.publish(Weights { version: 1, ..Weights::default() }).unwrap();
//! // A late subscriber gets the current value at once.
//! let mut sub = policy.subscription::<Weights>("/weights/actor", QosKind::Latest).unwrap();
//! assert_eq!(sub.try_recv().unwrap().unwrap().version, 1);
//! ```

pub mod checksum;
pub mod dds;
pub mod in_process;
pub mod qos;
pub mod receiver;
pub mod transport;
pub mod weights;

pub use dds::Dds;
pub use in_process::{Bus, InProcess};
pub use qos::QosKind;
pub use receiver::WeightsReceiver;
pub use transport::{Error, Message, PublishError, Publisher, RecvError, Subscription, Transport};
pub use weights::{
    Counters, Layout, NamedTensor, ReceivedWeights, WeightsDecoder, WeightsEncoder, WeightsError,
};
