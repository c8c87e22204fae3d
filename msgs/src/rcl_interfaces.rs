//! `rcl_interfaces`: the log messages every node publishes on `/rosout`, mirrored so that
//! bags and the Foxglove bridge carry their schema (liayn's nodes publish them through
//! ros2-client's own type).

use crate::builtin_interfaces::Time;
use crate::ros_message;

/// `rcl_interfaces/msg/Log`.
pub const LOG_MSG: &str = "\
# One log line of a node, published on /rosout.
uint8 DEBUG=10
uint8 INFO=20
uint8 WARN=30
uint8 ERROR=40
uint8 FATAL=50

builtin_interfaces/Time stamp   # when the node logged it
uint8 level                     # one of the constants above
string name                     # the logger, e.g. w0.sim
string msg                      # the log line
string file                     # where in the source it was logged
string function
uint32 line
";

ros_message! {
    /// One log line of a node.
    pub struct Log("rcl_interfaces", "Log", LOG_MSG) {
        pub stamp: Time,
        pub level: u8,
        pub name: String,
        pub msg: String,
        pub file: String,
        pub function: String,
        pub line: u32,
    }
}
