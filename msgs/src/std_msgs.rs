//! `std_msgs`: the message header, multi-arrays, Bool.

use crate::builtin_interfaces::Time;
use crate::ros_message;

/// `std_msgs/msg/Header`.
pub const HEADER_MSG: &str = "\
# Standard metadata for stamped data: when it was true and in which coordinate frame.
builtin_interfaces/Time stamp
string frame_id
";

ros_message! {
    /// When (`stamp`) and in which frame (`frame_id`) the data of a message holds.
    pub struct Header("std_msgs", "Header", HEADER_MSG) {
        pub stamp: Time,
        pub frame_id: String,
    }
}

impl Header {
    /// A header with this stamp and no frame.
    pub fn stamped(stamp: Time) -> Header {
        Header {
            stamp,
            frame_id: String::new(),
        }
    }
}

/// `std_msgs/msg/MultiArrayDimension`.
pub const MULTI_ARRAY_DIMENSION_MSG: &str = "\
string label   # label of given dimension
uint32 size    # size of given dimension (in type units)
uint32 stride  # stride of given dimension
";

/// `std_msgs/msg/MultiArrayLayout`.
pub const MULTI_ARRAY_LAYOUT_MSG: &str = "\
MultiArrayDimension[] dim # Array of dimension properties
uint32 data_offset        # padding elements at front of data
";

/// `std_msgs/msg/Float64MultiArray`.
pub const FLOAT64_MULTI_ARRAY_MSG: &str = "\
# Please look at the MultiArrayLayout message definition for
# documentation on all multiarrays.

MultiArrayLayout  layout        # specification of data layout
float64[]         data          # array of data
";

ros_message! {
    /// One dimension of a multi-array's layout.
    pub struct MultiArrayDimension("std_msgs", "MultiArrayDimension", MULTI_ARRAY_DIMENSION_MSG) {
        pub label: String,
        pub size: u32,
        pub stride: u32,
    }
}

ros_message! {
    /// A multi-array's shape (empty for a plain vector, as ros2_control's controllers send).
    pub struct MultiArrayLayout("std_msgs", "MultiArrayLayout", MULTI_ARRAY_LAYOUT_MSG) {
        pub dim: Vec<MultiArrayDimension>,
        pub data_offset: u32,
    }
}

ros_message! {
    /// What ros2_control's forward command controllers (position, velocity, effort) take on
    /// `<controller>/commands`: one value per configured joint, in the controller's order.
    pub struct Float64MultiArray("std_msgs", "Float64MultiArray", FLOAT64_MULTI_ARRAY_MSG) {
        pub layout: MultiArrayLayout,
        pub data: Vec<f64>,
    }
}

/// `std_msgs/msg/Bool`.
pub const BOOL_MSG: &str = "\
bool data
";

ros_message! {
    /// One flag (an e-stop's state: `ros2 topic pub /estop std_msgs/msg/Bool "{data: true}"`).
    pub struct Bool("std_msgs", "Bool", BOOL_MSG) {
        pub data: bool,
    }
}
