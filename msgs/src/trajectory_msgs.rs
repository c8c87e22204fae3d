//! `trajectory_msgs`: joint trajectories, as ros2_control's joint trajectory controller takes.

use crate::builtin_interfaces::Duration;
use crate::ros_message;
use crate::std_msgs::Header;

/// `trajectory_msgs/msg/JointTrajectoryPoint`.
pub const JOINT_TRAJECTORY_POINT_MSG: &str = "\
# Each trajectory point specifies either positions[, velocities[, accelerations]]
# or positions[, effort] for the trajectory to be executed.
# All specified values are in the same order as the joint names in JointTrajectory.msg.

float64[] positions
float64[] velocities
float64[] accelerations
float64[] effort
builtin_interfaces/Duration time_from_start
";

/// `trajectory_msgs/msg/JointTrajectory`.
pub const JOINT_TRAJECTORY_MSG: &str = "\
# The header is used to specify the coordinate frame and the reference time for
# the trajectory durations
std_msgs/Header header

# The names of the active joints in each trajectory point. These names are
# ordered and must correspond to the values in each trajectory point.
string[] joint_names

# Array of trajectory points, which describe the positions, velocities,
# accelerations and/or efforts of the joints at each time point.
JointTrajectoryPoint[] points
";

ros_message! {
    /// One point of a trajectory, its values in the order of the trajectory's `joint_names`.
    pub struct JointTrajectoryPoint("trajectory_msgs", "JointTrajectoryPoint", JOINT_TRAJECTORY_POINT_MSG) {
        pub positions: Vec<f64>,
        pub velocities: Vec<f64>,
        pub accelerations: Vec<f64>,
        pub effort: Vec<f64>,
        pub time_from_start: Duration,
    }
}

ros_message! {
    /// Named joints and the points they should pass through.
    pub struct JointTrajectory("trajectory_msgs", "JointTrajectory", JOINT_TRAJECTORY_MSG) {
        pub header: Header,
        pub joint_names: Vec<String>,
        pub points: Vec<JointTrajectoryPoint>,
    }
}
