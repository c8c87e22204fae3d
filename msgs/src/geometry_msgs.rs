//! `geometry_msgs`: the poses and twists of a robot's base, as `nav_msgs/Odometry` carries them.

use std::fmt;

use serde::de::{self, SeqAccess, Visitor};
use serde::ser::SerializeTuple;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{ros_message, RosField, RosType};

pub const POINT_MSG: &str = "\
# This contains the position of a point in free space
float64 x
float64 y
float64 z
";

pub const QUATERNION_MSG: &str = "\
# This represents an orientation in free space in quaternion form.

float64 x 0
float64 y 0
float64 z 0
float64 w 1
";

pub const VECTOR3_MSG: &str = "\
# This represents a vector in free space.

# This is semantically different than a point.
# A vector is always anchored at the origin.
# When a transform is applied to a vector, only the rotational component is applied.

float64 x
float64 y
float64 z
";

pub const POSE_MSG: &str = "\
# A representation of pose in free space, composed of position and orientation.

Point position
Quaternion orientation
";

pub const TWIST_MSG: &str = "\
# This expresses velocity in free space broken into its linear and angular parts.

Vector3  linear
Vector3  angular
";

pub const POSE_WITH_COVARIANCE_MSG: &str = "\
# This represents a pose in free space with uncertainty.

Pose pose

# Row-major representation of the 6x6 covariance matrix
# The orientation parameters use a fixed-axis representation.
# In order, the parameters are:
# (x, y, z, rotation about X axis, rotation about Y axis, rotation about Z axis)
float64[36] covariance
";

pub const TWIST_WITH_COVARIANCE_MSG: &str = "\
# This expresses velocity in free space with uncertainty.

Twist twist

# Row-major representation of the 6x6 covariance matrix
# The orientation parameters use a fixed-axis representation.
# In order, the parameters are:
# (x, y, z, rotation about X axis, rotation about Y axis, rotation about Z axis)
float64[36] covariance
";

ros_message! {
    /// A point in free space (m).
    pub struct Point("geometry_msgs", "Point", POINT_MSG) {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }
}

ros_message! {
    /// An orientation as a quaternion, `w` last (ROS's order; MuJoCo's is `w` first).
    pub struct Quaternion("geometry_msgs", "Quaternion", QUATERNION_MSG) {
        pub x: f64,
        pub y: f64,
        pub z: f64,
        pub w: f64,
    }
}

ros_message! {
    /// A free vector.
    pub struct Vector3("geometry_msgs", "Vector3", VECTOR3_MSG) {
        pub x: f64,
        pub y: f64,
        pub z: f64,
    }
}

ros_message! {
    /// A position and an orientation.
    pub struct Pose("geometry_msgs", "Pose", POSE_MSG) {
        pub position: Point,
        pub orientation: Quaternion,
    }
}

ros_message! {
    /// Linear (m/s) and angular (rad/s) velocity.
    pub struct Twist("geometry_msgs", "Twist", TWIST_MSG) {
        pub linear: Vector3,
        pub angular: Vector3,
    }
}

ros_message! {
    /// A pose with its 6x6 covariance.
    pub struct PoseWithCovariance("geometry_msgs", "PoseWithCovariance", POSE_WITH_COVARIANCE_MSG) {
        pub pose: Pose,
        pub covariance: Covariance,
    }
}

ros_message! {
    /// A twist with its 6x6 covariance.
    pub struct TwistWithCovariance("geometry_msgs", "TwistWithCovariance", TWIST_WITH_COVARIANCE_MSG) {
        pub twist: Twist,
        pub covariance: Covariance,
    }
}

/// `float64[36]`, a row-major 6x6 covariance. Its own type because serde and `Default`
/// stop at arrays of 32; on the wire it is 36 doubles with no length, as any fixed array.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Default for Covariance {
    fn default() -> Self {
        Covariance([0.0; 36])
    }
}

impl RosField for Covariance {
    fn ros_type() -> RosType {
        <[f64; 36] as RosField>::ros_type()
    }
}

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut t = serializer.serialize_tuple(36)?;
        for x in &self.0 {
            t.serialize_element(x)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Doubles;
        impl<'de> Visitor<'de> for Doubles {
            type Value = Covariance;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("36 doubles")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Covariance, A::Error> {
                let mut out = [0.0; 36];
                for (i, x) in out.iter_mut().enumerate() {
                    *x = seq.next_element()?.ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(out))
            }
        }
        deserializer.deserialize_tuple(36, Doubles)
    }
}
