//! Rust mirrors of the `liayn_msgs` ROS 2 interface package (`msg/*.msg` beside this
//! crate) and of the standard ROS 2 messages liayn uses.
//!
//! The `.msg` text is the single source of truth. Each Rust type is declared with
//! [`ros_message!`], which takes the type's definition text (`include_str!` of the `.msg`
//! file for liayn's own types, a constant for the standard ones) and derives, from the
//! same tokens as the struct, the list of its fields. The crate's tests parse every
//! definition and check it against that list ([`definition::check_layout`]), and check the
//! CDR bytes of hand-encoded samples, so a Rust field out of order or of the wrong type
//! fails the build's tests rather than garbling messages on the wire.
//!
//! Serialization is serde, in declaration order: with a CDR serializer (what `rustdds`
//! uses) that is the ROS 2 wire format.
//!
//! | module | ROS 2 package |
//! |---|---|
//! | [`msg`] | `liayn_msgs` (this package) |
//! | [`builtin_interfaces`] | `builtin_interfaces` |
//! | [`std_msgs`] | `std_msgs` |
//! | [`sensor_msgs`] | `sensor_msgs` |
//! | [`rosgraph_msgs`] | `rosgraph_msgs` |
//! | [`diagnostic_msgs`] | `diagnostic_msgs` |
//! | [`geometry_msgs`] | `geometry_msgs` |
//! | [`nav_msgs`] | `nav_msgs` |
//!
//! [`definition`] parses `.msg` texts; [`type_hash`] computes the REP 2011 hash of each
//! type from them ([`RosMessage::type_hash`]).

// The macro names serde as `liayn_msgs::__serde`, which must resolve in this crate too.
extern crate self as liayn_msgs;

pub mod builtin_interfaces;
pub mod definition;
pub mod diagnostic_msgs;
pub mod geometry_msgs;
pub mod msg;
pub mod nav_msgs;
pub mod rcl_interfaces;
pub mod rosgraph_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod trajectory_msgs;
pub mod type_hash;

pub use definition::{Field, RosType};

/// A Rust type that mirrors one ROS 2 message.
pub trait RosMessage: serde::Serialize + serde::de::DeserializeOwned + Clone + 'static {
    /// The ROS 2 package, e.g. `sensor_msgs`.
    const PACKAGE: &'static str;
    /// The type's name in its package, e.g. `JointState`.
    const NAME: &'static str;
    /// The full ROS 2 type name, `pkg/msg/Type` (rosbag2 and MCAP use this).
    const TYPE_NAME: &'static str;
    /// The `.msg` definition text.
    const DEFINITION: &'static str;

    /// The fields of the Rust type, in declaration (= wire) order.
    fn fields() -> Vec<Field>;

    /// Calls `visit` with (full type name, definition) of every message this one
    /// contains, directly or not, depth first, each once per call path.
    fn visit_dependencies(visit: &mut dyn FnMut(&'static str, &'static str));

    /// The REP 2011 hash of this type (`RIHS01_...`), as ROS 2 announces it in discovery
    /// and rosbag2 stores it ([`type_hash`]).
    fn type_hash() -> String {
        let mut referenced: Vec<(&'static str, &'static str)> = Vec::new();
        Self::visit_dependencies(&mut |name, text| referenced.push((name, text)));
        type_hash::type_hash(Self::TYPE_NAME, Self::DEFINITION, &referenced)
            .unwrap_or_else(|e| panic!("the definition of {} does not parse: {e}", Self::TYPE_NAME))
    }

    /// The DDS type name ROS 2 uses on the wire, e.g. `sensor_msgs::msg::dds_::JointState_`.
    fn dds_type_name() -> String {
        format!("{}::msg::dds_::{}_", Self::PACKAGE, Self::NAME)
    }

    /// The self-contained definition that rosbag2 stores as an MCAP `ros2msg` schema:
    /// this type's `.msg` text, then each message it depends on (once, first use first),
    /// each after a line of 80 `=` and a line `MSG: pkg/Type`.
    fn schema_text() -> String {
        let mut deps: Vec<(&'static str, &'static str)> = Vec::new();
        Self::visit_dependencies(&mut |name, text| {
            if !deps.iter().any(|(n, _)| *n == name) {
                deps.push((name, text));
            }
        });
        let mut out = String::from(Self::DEFINITION.trim_end());
        out.push('\n');
        for (name, text) in deps {
            out.push_str(&"=".repeat(80));
            out.push_str("\nMSG: ");
            out.push_str(&definition::short_name(name));
            out.push('\n');
            out.push_str(text.trim_end());
            out.push('\n');
        }
        out
    }
}

/// A Rust type that can be the type of a field of a [`RosMessage`].
pub trait RosField {
    /// The field's type, as the `.msg` language spells it.
    fn ros_type() -> RosType;
    /// For message types: visit this type and its own dependencies (see
    /// [`RosMessage::visit_dependencies`]). Primitives have none.
    fn visit_message_types(_visit: &mut dyn FnMut(&'static str, &'static str)) {}
}

macro_rules! primitive_fields {
    ($($rust:ty => $ros:literal),* $(,)?) => {
        $(impl RosField for $rust {
            fn ros_type() -> RosType {
                RosType::Primitive($ros)
            }
        })*
    };
}

primitive_fields! {
    bool => "bool",
    i8 => "int8", u8 => "uint8",
    i16 => "int16", u16 => "uint16",
    i32 => "int32", u32 => "uint32",
    i64 => "int64", u64 => "uint64",
    f32 => "float32", f64 => "float64",
    String => "string",
}

impl<T: RosField> RosField for Vec<T> {
    fn ros_type() -> RosType {
        RosType::Sequence(Box::new(T::ros_type()))
    }
    fn visit_message_types(visit: &mut dyn FnMut(&'static str, &'static str)) {
        T::visit_message_types(visit)
    }
}

/// `T[N]`: serde writes arrays as tuples, which CDR encodes without a length, as ROS 2
/// does for fixed-size arrays.
impl<T: RosField, const N: usize> RosField for [T; N] {
    fn ros_type() -> RosType {
        RosType::Array(Box::new(T::ros_type()), N)
    }
    fn visit_message_types(visit: &mut dyn FnMut(&'static str, &'static str)) {
        T::visit_message_types(visit)
    }
}

/// Declares a Rust mirror of a ROS 2 message, `pub struct Name("pkg", "Name", DEFINITION)
/// { fields }`: the struct (serde, in field order) and its
/// [`RosMessage`] and [`RosField`] impls, whose field list comes from the same tokens.
///
/// ```
/// use liayn_msgs::{ros_message, RosMessage};
///
/// ros_message! {
///     /// A pair.
///     pub struct Pair("my_msgs", "Pair", "int32 a\nfloat64 b\n") {
///         pub a: i32,
///         pub b: f64,
///     }
/// }
/// assert_eq!(Pair::TYPE_NAME, "my_msgs/msg/Pair");
/// liayn_msgs::definition::check_layout(Pair::TYPE_NAME, Pair::DEFINITION, &Pair::fields())
///     .unwrap();
/// ```
#[macro_export]
macro_rules! ros_message {
    (
        $(#[$meta:meta])*
        pub struct $name:ident ($pkg:literal, $ty:literal, $definition:expr) {
            $( $(#[$fmeta:meta])* pub $field:ident : $fty:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Debug, Default, PartialEq, $crate::__serde::Serialize, $crate::__serde::Deserialize)]
        #[serde(crate = "liayn_msgs::__serde")]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $fty, )*
        }

        impl $crate::RosMessage for $name {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $ty;
            const TYPE_NAME: &'static str = concat!($pkg, "/msg/", $ty);
            const DEFINITION: &'static str = $definition;

            fn fields() -> Vec<$crate::Field> {
                vec![$(
                    $crate::Field {
                        // A field named as a Rust keyword is written `r#type`.
                        name: stringify!($field).trim_start_matches("r#").to_owned(),
                        ty: <$fty as $crate::RosField>::ros_type(),
                    },
                )*]
            }

            fn visit_dependencies(visit: &mut dyn FnMut(&'static str, &'static str)) {
                $( <$fty as $crate::RosField>::visit_message_types(visit); )*
            }
        }

        impl $crate::RosField for $name {
            fn ros_type() -> $crate::RosType {
                $crate::RosType::Message(<$name as $crate::RosMessage>::TYPE_NAME.to_owned())
            }
            fn visit_message_types(visit: &mut dyn FnMut(&'static str, &'static str)) {
                visit(
                    <$name as $crate::RosMessage>::TYPE_NAME,
                    <$name as $crate::RosMessage>::DEFINITION,
                );
                <$name as $crate::RosMessage>::visit_dependencies(visit);
            }
        }
    };
}

#[doc(hidden)]
pub use serde as __serde;

/// What the tests and the bag writer need to know of one message type, without naming it.
#[derive(Clone, Copy)]
pub struct MessageSpec {
    pub type_name: &'static str,
    pub definition: &'static str,
    pub fields: fn() -> Vec<Field>,
    pub schema_text: fn() -> String,
    pub type_hash: fn() -> String,
}

impl MessageSpec {
    pub fn of<M: RosMessage>() -> MessageSpec {
        MessageSpec {
            type_name: M::TYPE_NAME,
            definition: M::DEFINITION,
            fields: M::fields,
            schema_text: M::schema_text,
            type_hash: M::type_hash,
        }
    }
}

/// Every message type this crate mirrors.
pub fn all_messages() -> Vec<MessageSpec> {
    vec![
        MessageSpec::of::<builtin_interfaces::Time>(),
        MessageSpec::of::<builtin_interfaces::Duration>(),
        MessageSpec::of::<std_msgs::Header>(),
        MessageSpec::of::<std_msgs::MultiArrayDimension>(),
        MessageSpec::of::<std_msgs::MultiArrayLayout>(),
        MessageSpec::of::<std_msgs::Float64MultiArray>(),
        MessageSpec::of::<sensor_msgs::JointState>(),
        MessageSpec::of::<trajectory_msgs::JointTrajectoryPoint>(),
        MessageSpec::of::<trajectory_msgs::JointTrajectory>(),
        MessageSpec::of::<rosgraph_msgs::Clock>(),
        MessageSpec::of::<rcl_interfaces::Log>(),
        MessageSpec::of::<rcl_interfaces::ParameterValue>(),
        MessageSpec::of::<rcl_interfaces::Parameter>(),
        MessageSpec::of::<rcl_interfaces::ParameterEvent>(),
        MessageSpec::of::<diagnostic_msgs::KeyValue>(),
        MessageSpec::of::<diagnostic_msgs::DiagnosticStatus>(),
        MessageSpec::of::<diagnostic_msgs::DiagnosticArray>(),
        MessageSpec::of::<geometry_msgs::Point>(),
        MessageSpec::of::<geometry_msgs::Quaternion>(),
        MessageSpec::of::<geometry_msgs::Vector3>(),
        MessageSpec::of::<geometry_msgs::Pose>(),
        MessageSpec::of::<geometry_msgs::Twist>(),
        MessageSpec::of::<geometry_msgs::PoseWithCovariance>(),
        MessageSpec::of::<geometry_msgs::TwistWithCovariance>(),
        MessageSpec::of::<nav_msgs::Odometry>(),
        MessageSpec::of::<msg::EnvStep>(),
        MessageSpec::of::<msg::Action>(),
        MessageSpec::of::<msg::Reset>(),
        MessageSpec::of::<msg::Tensor>(),
        MessageSpec::of::<msg::Weights>(),
        MessageSpec::of::<msg::TransitionBatch>(),
        MessageSpec::of::<msg::Evaluation>(),
        MessageSpec::of::<msg::LipschitzDiagnostics>(),
    ]
}

/// Looks a mirrored type up by its full name (`pkg/msg/Type`).
pub fn find_message(type_name: &str) -> Option<MessageSpec> {
    all_messages()
        .into_iter()
        .find(|m| m.type_name == type_name)
}
