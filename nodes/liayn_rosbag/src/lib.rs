//! The recorder and player nodes: DDS topics into rosbag2 MCAP bags and back, like
//! `ros2 bag record` and `ros2 bag play`, with the serialized bytes passed through.
//!
//! | module | what |
//! |---|---|
//! | [`record`] | the recorder node: subscribe, store with receive times and offered QoS |
//! | [`play`] | the player node: publish with the recorded QoS and timing, `/clock` |
//! | [`foxglove`] | the Foxglove bridge node: the graph's topics over the Foxglove WebSocket protocol |
//! | [`discovery`] | the topics of the graph, taken raw as their publishers appear (recorder, bridge) |
//! | [`bag`] | `liayn bag info` |
//! | [`qos`] | QoS from discovery into the bag and from the bag onto DDS |
//! | [`raw`] | rustdds readers and writers of serialized bytes; ROS names on the wire |
//!
//! Each node is a library entry point, `record::run(args, ros)` and `play::run(args, ros)`
//! (clap arguments and the `--ros-args` of the command line), or `run_node(setup)` for a
//! node set up some other way. The storage is [`liayn_bag`]; the ROS plumbing (names,
//! parameters, loopback DDS, signals) is [`liayn_ros`].
//!
//! The raw readers and writers are rustdds endpoints on the node's participant, not
//! ros2-client ones (whose adapters always decode a type), so they match any peer by topic
//! and type name but are not listed in the node's `ros_discovery_info` entry: `ros2 node
//! info` does not show them, `ros2 topic info` does.

// Start-up errors carry the key, the node and where a value came from (liayn_ros's
// error is large for that reason); they occur once per run, never per message.
#![allow(clippy::result_large_err)]

pub mod bag;
pub mod discovery;
mod error;
pub mod foxglove;
pub mod play;
pub mod qos;
pub mod raw;
pub mod record;

pub use error::{Error, Result};
