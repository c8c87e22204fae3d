//! `diagnostic_msgs`: node health reports on `/diagnostics`.

use crate::ros_message;
use crate::std_msgs::Header;

/// `diagnostic_msgs/msg/KeyValue`.
pub const KEY_VALUE_MSG: &str = "\
# One named value of a diagnostic status.
string key
string value
";

/// `diagnostic_msgs/msg/DiagnosticStatus`.
pub const DIAGNOSTIC_STATUS_MSG: &str = "\
# The health of one component.
byte OK=0
byte WARN=1
byte ERROR=2
byte STALE=3

byte level           # one of the constants above
string name          # what is being reported on
string message       # a short human-readable description of the state
string hardware_id   # which piece of hardware, if any
diagnostic_msgs/KeyValue[] values
";

/// `diagnostic_msgs/msg/DiagnosticArray`.
pub const DIAGNOSTIC_ARRAY_MSG: &str = "\
# Diagnostic statuses reported together.
std_msgs/Header header
diagnostic_msgs/DiagnosticStatus[] status
";

ros_message! {
    /// A key and its value, both strings.
    pub struct KeyValue("diagnostic_msgs", "KeyValue", KEY_VALUE_MSG) {
        pub key: String,
        pub value: String,
    }
}

ros_message! {
    /// The health (`level`) of one component, with named values.
    pub struct DiagnosticStatus("diagnostic_msgs", "DiagnosticStatus", DIAGNOSTIC_STATUS_MSG) {
        pub level: u8,
        pub name: String,
        pub message: String,
        pub hardware_id: String,
        pub values: Vec<KeyValue>,
    }
}

impl DiagnosticStatus {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const STALE: u8 = 3;
}

ros_message! {
    /// Statuses published together on `/diagnostics`.
    pub struct DiagnosticArray("diagnostic_msgs", "DiagnosticArray", DIAGNOSTIC_ARRAY_MSG) {
        pub header: Header,
        pub status: Vec<DiagnosticStatus>,
    }
}
