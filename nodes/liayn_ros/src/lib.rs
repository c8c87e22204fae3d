//! ROS 2 plumbing for liayn, shared by every node. No MuJoCo and no env here: the
//! simulator node is `liayn_nodes::sim_node`.
//!
//! | module | what |
//! |---|---|
//! | [`ros_args`] | `--ros-args` as rcl parses them: remaps, `-p`, `--params-file`, `--log-level` |
//! | [`params`] | parameter declarations, ROS 2 parameter files, typed values |
//! | [`names`] | node and topic names: expansion and remapping |
//! | [`context`] | the DDS participant: `ROS_DOMAIN_ID`, loopback only by default |
//! | [`qos`] | QoS profiles by what a topic carries |
//! | [`type_hashes`] | the REP 2011 type hash of every endpoint, announced in discovery |
//! | [`node`] | a node: remapped topics, parameters declared to ROS, `/rosout` |
//! | [`service`] | `std_srvs/srv/Trigger` servers (the simulator's `~/reset`) |
//! | [`shutdown`] | SIGINT / SIGTERM |
//! | [`logging`] | tracing output with `--log-level` |
//! | [`entry`] | the `main` of every executable: arguments, logging, errors, exit codes, allocator |
//! | [`launch`] | the start-up every node binary shares |
//! | [`agent`] | the agent side of lock-step, for any policy |

// The errors carry the key, the node and where a value came from, so a person can fix the
// command line from the message alone; they occur at start-up, never per message.
#![allow(clippy::result_large_err)]

pub mod agent;
pub mod context;
pub mod entry;
pub mod error;
pub mod launch;
pub mod logging;
pub mod names;
pub mod node;
pub mod params;
pub mod qos;
pub mod ros_args;
pub mod rosout;
pub mod service;
pub mod shutdown;
pub mod type_hashes;

pub use error::{Error, Result};
