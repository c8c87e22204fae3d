//! `std_msgs`: the message header.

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
