//! `rosgraph_msgs`: the simulated clock.

use crate::builtin_interfaces::Time;
use crate::ros_message;

/// `rosgraph_msgs/msg/Clock`.
pub const CLOCK_MSG: &str = "\
# The current time of a simulated clock, published on /clock. Nodes started with
# use_sim_time:=true take their time from it.
builtin_interfaces/Time clock
";

ros_message! {
    /// The simulated time, published on `/clock`.
    pub struct Clock("rosgraph_msgs", "Clock", CLOCK_MSG) {
        pub clock: Time,
    }
}
