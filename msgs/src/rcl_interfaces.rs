//! `rcl_interfaces`: the log messages every node publishes on `/rosout` and the parameter
//! changes on `/parameter_events`, mirrored so that bags and the Foxglove bridge carry their
//! schemas (liayn's nodes publish them through ros2-client's own types).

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

/// `rcl_interfaces/msg/ParameterValue`.
pub const PARAMETER_VALUE_MSG: &str = "\
# A parameter's value: `type` says which one of the fields holds it (rcl_interfaces'
# ParameterType: 0 not set, 1 bool, 2 integer, 3 double, 4 string, 5 byte array,
# 6 bool array, 7 integer array, 8 double array, 9 string array).
uint8 type
bool bool_value
int64 integer_value
float64 double_value
string string_value
byte[] byte_array_value
bool[] bool_array_value
int64[] integer_array_value
float64[] double_array_value
string[] string_array_value
";

/// `rcl_interfaces/msg/Parameter`.
pub const PARAMETER_MSG: &str = "\
# A parameter's name and value.
string name
ParameterValue value
";

/// `rcl_interfaces/msg/ParameterEvent`.
pub const PARAMETER_EVENT_MSG: &str = "\
# The parameters one node declared, changed or undeclared, published on /parameter_events.
builtin_interfaces/Time stamp
string node                      # the node's fully qualified name
Parameter[] new_parameters
Parameter[] changed_parameters
Parameter[] deleted_parameters
";

ros_message! {
    /// A parameter's value, in the field `type` names.
    pub struct ParameterValue("rcl_interfaces", "ParameterValue", PARAMETER_VALUE_MSG) {
        pub r#type: u8,
        pub bool_value: bool,
        pub integer_value: i64,
        pub double_value: f64,
        pub string_value: String,
        pub byte_array_value: Vec<u8>,
        pub bool_array_value: Vec<bool>,
        pub integer_array_value: Vec<i64>,
        pub double_array_value: Vec<f64>,
        pub string_array_value: Vec<String>,
    }
}

ros_message! {
    /// A parameter's name and value.
    pub struct Parameter("rcl_interfaces", "Parameter", PARAMETER_MSG) {
        pub name: String,
        pub value: ParameterValue,
    }
}

ros_message! {
    /// One node's parameter changes.
    pub struct ParameterEvent("rcl_interfaces", "ParameterEvent", PARAMETER_EVENT_MSG) {
        pub stamp: Time,
        pub node: String,
        pub new_parameters: Vec<Parameter>,
        pub changed_parameters: Vec<Parameter>,
        pub deleted_parameters: Vec<Parameter>,
    }
}
