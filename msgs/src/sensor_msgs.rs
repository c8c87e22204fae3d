//! `sensor_msgs`: joint states.

use crate::ros_message;
use crate::std_msgs::Header;

/// `sensor_msgs/msg/JointState`.
pub const JOINT_STATE_MSG: &str = "\
# The state of a set of joints. All arrays are either empty or as long as `name`;
# position in rad or m, velocity in rad/s or m/s, effort in N*m or N.
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
";

ros_message! {
    /// Names, positions, velocities and efforts of joints (parallel arrays).
    pub struct JointState("sensor_msgs", "JointState", JOINT_STATE_MSG) {
        pub header: Header,
        pub name: Vec<String>,
        pub position: Vec<f64>,
        pub velocity: Vec<f64>,
        pub effort: Vec<f64>,
    }
}
