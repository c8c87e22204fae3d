//! The QoS profiles a topic's publishers offered, as rosbag2 records them.
//!
//! rosbag2 stores these so that `ros2 bag play` can offer the same QoS again. Two places hold
//! them, in two shapes:
//!
//! - `metadata.yaml`, version 9 (Jazzy): `offered_qos_profiles` is a YAML *sequence* of maps whose
//!   policies are names (`keep_last`, `reliable`, ...). Versions 4 to 8 stored a YAML *string*
//!   whose policies were the rmw enum integers.
//! - the MCAP channel's metadata key `offered_qos_profiles`: always a string (MCAP metadata is a
//!   string map), holding the same sequence serialised as YAML.
//!
//! [`QosProfile`] writes the version-9 form and reads all of them.

use serde::Serialize;
use serde_yaml_ng::Value;

/// A QoS duration as rmw stores it: whole seconds plus nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct QosTime {
    pub sec: u64,
    pub nsec: u64,
}

impl QosTime {
    /// `RMW_DURATION_INFINITE` (`INT64_MAX` nanoseconds), the default for deadline, lifespan and
    /// liveliness lease duration.
    pub const INFINITE: QosTime = QosTime {
        sec: 9_223_372_036,
        nsec: 854_775_807,
    };
    /// `RMW_DURATION_UNSPECIFIED`.
    pub const UNSPECIFIED: QosTime = QosTime { sec: 0, nsec: 0 };

    // The "infinite" values older rmw implementations reported (Foxy era); rosbag2 maps them to
    // RMW_DURATION_INFINITE on read, and so do we.
    fn normalised(self) -> QosTime {
        match (self.sec, self.nsec) {
            (0x7FFF_FFFF, 0xFFFF_FFFF) | (0x7FFF_FFFF, 0x7FFF_FFFF) => QosTime::INFINITE,
            _ => self,
        }
    }
}

macro_rules! policy_enum {
    ($(#[$doc:meta])* $name:ident { $($variant:ident = $int:literal, $text:literal;)+ }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum $name { $($variant),+ }

        impl $name {
            /// The rmw name used by metadata version 9 (`rmw_qos_*_policy_to_str`).
            pub fn as_str(self) -> &'static str {
                match self { $($name::$variant => $text),+ }
            }
            /// The rmw enum value used by metadata versions 4 to 8.
            pub fn as_int(self) -> i64 {
                match self { $($name::$variant => $int),+ }
            }
            fn from_value(value: &Value) -> Option<Self> {
                match value {
                    Value::Number(n) => match n.as_i64()? { $($int => Some($name::$variant),)+ _ => None },
                    Value::String(s) => match s.as_str() { $($text => Some($name::$variant),)+ _ => None },
                    _ => None,
                }
            }
        }

        impl Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.as_str())
            }
        }
    };
}

policy_enum!(
    /// History policy.
    History {
        SystemDefault = 0, "system_default";
        KeepLast = 1, "keep_last";
        KeepAll = 2, "keep_all";
        Unknown = 3, "unknown";
    }
);
policy_enum!(
    /// Reliability policy.
    Reliability {
        SystemDefault = 0, "system_default";
        Reliable = 1, "reliable";
        BestEffort = 2, "best_effort";
        Unknown = 3, "unknown";
        BestAvailable = 4, "best_available";
    }
);
policy_enum!(
    /// Durability policy.
    Durability {
        SystemDefault = 0, "system_default";
        TransientLocal = 1, "transient_local";
        Volatile = 2, "volatile";
        Unknown = 3, "unknown";
        BestAvailable = 4, "best_available";
    }
);
policy_enum!(
    /// Liveliness policy.
    Liveliness {
        SystemDefault = 0, "system_default";
        Automatic = 1, "automatic";
        ManualByNode = 2, "manual_by_node";
        ManualByTopic = 3, "manual_by_topic";
        Unknown = 4, "unknown";
        BestAvailable = 5, "best_available";
    }
);

/// One offered QoS profile, with its fields in the order rosbag2 writes them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct QosProfile {
    pub history: History,
    pub depth: u64,
    pub reliability: Reliability,
    pub durability: Durability,
    pub deadline: QosTime,
    pub lifespan: QosTime,
    pub liveliness: Liveliness,
    pub liveliness_lease_duration: QosTime,
    pub avoid_ros_namespace_conventions: bool,
}

impl Default for QosProfile {
    /// rclcpp's default publisher profile: keep last 10, reliable, volatile, no deadline,
    /// lifespan or lease limits.
    fn default() -> Self {
        QosProfile {
            history: History::KeepLast,
            depth: 10,
            reliability: Reliability::Reliable,
            durability: Durability::Volatile,
            deadline: QosTime::INFINITE,
            lifespan: QosTime::INFINITE,
            liveliness: Liveliness::Automatic,
            liveliness_lease_duration: QosTime::INFINITE,
            avoid_ros_namespace_conventions: false,
        }
    }
}

impl QosProfile {
    /// The profile of `/clock`, `/tf_static`-like latched topics: keep last 1, transient local.
    pub fn latched() -> Self {
        QosProfile {
            depth: 1,
            durability: Durability::TransientLocal,
            ..QosProfile::default()
        }
    }

    /// rclcpp's sensor-data profile: keep last 5, best effort.
    pub fn sensor_data() -> Self {
        QosProfile {
            depth: 5,
            reliability: Reliability::BestEffort,
            ..QosProfile::default()
        }
    }
}

/// Serialises profiles as the YAML text rosbag2 puts in the MCAP channel metadata (version-9
/// form). No profiles give the empty string, as rosbag2 writes for a topic without publishers.
pub fn qos_profiles_to_yaml(profiles: &[QosProfile]) -> String {
    if profiles.is_empty() {
        return String::new();
    }
    // Serialising a plain struct of strings, integers and booleans cannot fail.
    match serde_yaml_ng::to_string(profiles) {
        Ok(text) => text.trim_end().to_string(),
        Err(_) => String::new(),
    }
}

/// Parses `offered_qos_profiles` in any of the forms rosbag2 has written: a YAML sequence
/// (metadata version 9), or a string holding YAML (versions 4 to 8, and MCAP channel metadata),
/// with policies as names or as rmw integers. Returns a description of the first problem.
pub fn parse_qos_profiles(value: &Value) -> Result<Vec<QosProfile>, String> {
    match value {
        Value::Null => Ok(Vec::new()),
        Value::String(text) => parse_qos_profiles_text(text),
        Value::Sequence(items) => items.iter().map(parse_one).collect(),
        other => Err(format!(
            "expected a sequence or a string, found {}",
            kind(other)
        )),
    }
}

/// Parses the string form (MCAP channel metadata, metadata.yaml versions 4 to 8).
pub fn parse_qos_profiles_text(text: &str) -> Result<Vec<QosProfile>, String> {
    if text.trim().is_empty() {
        return Ok(Vec::new());
    }
    let value: Value = serde_yaml_ng::from_str(text).map_err(|e| format!("not YAML: {e}"))?;
    match value {
        Value::String(_) => Err("a string inside the string, expected a sequence".into()),
        other => parse_qos_profiles(&other),
    }
}

fn kind(v: &Value) -> &'static str {
    match v {
        Value::Null => "null",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Sequence(_) => "a sequence",
        Value::Mapping(_) => "a mapping",
        Value::Tagged(_) => "a tagged value",
    }
}

/// A QoS duration `{sec, nsec}` (key `key`, for the error).
fn qos_time(key: &str, v: &Value) -> Result<QosTime, String> {
    let sec = v.get("sec").and_then(Value::as_u64);
    let nsec = v.get("nsec").and_then(Value::as_u64);
    match (sec, nsec) {
        (Some(sec), Some(nsec)) => Ok(QosTime { sec, nsec }.normalised()),
        _ => Err(format!("{key:?} must have unsigned integer sec and nsec")),
    }
}

fn parse_one(item: &Value) -> Result<QosProfile, String> {
    let map = item
        .as_mapping()
        .ok_or_else(|| format!("a profile must be a mapping, found {}", kind(item)))?;
    let field = |key: &str| {
        map.get(key)
            .ok_or_else(|| format!("profile has no {key:?}"))
    };
    let time = |key: &str| qos_time(key, field(key)?);
    let bad = |key: &str| format!("unknown {key} value {:?}", map.get(key));
    Ok(QosProfile {
        history: History::from_value(field("history")?).ok_or_else(|| bad("history"))?,
        depth: field("depth")?
            .as_u64()
            .ok_or_else(|| "\"depth\" must be an unsigned integer".to_string())?,
        reliability: Reliability::from_value(field("reliability")?)
            .ok_or_else(|| bad("reliability"))?,
        durability: Durability::from_value(field("durability")?)
            .ok_or_else(|| bad("durability"))?,
        deadline: time("deadline")?,
        lifespan: time("lifespan")?,
        liveliness: Liveliness::from_value(field("liveliness")?)
            .ok_or_else(|| bad("liveliness"))?,
        liveliness_lease_duration: time("liveliness_lease_duration")?,
        avoid_ros_namespace_conventions: field("avoid_ros_namespace_conventions")?
            .as_bool()
            .ok_or_else(|| "\"avoid_ros_namespace_conventions\" must be a boolean".to_string())?,
    })
}

/// One topic's entry of a QoS overrides file (`ros2 bag record|play
/// --qos-profile-overrides-path`): the policies it sets; the others stay as the recorder or
/// player would choose them.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct QosOverride {
    pub history: Option<History>,
    pub depth: Option<u64>,
    pub reliability: Option<Reliability>,
    pub durability: Option<Durability>,
    pub deadline: Option<QosTime>,
    pub lifespan: Option<QosTime>,
    pub liveliness: Option<Liveliness>,
    pub liveliness_lease_duration: Option<QosTime>,
}

/// The keys an override entry may have (rosbag2's, minus `avoid_ros_namespace_conventions`,
/// which a subscription of an existing topic cannot change).
const OVERRIDE_KEYS: [&str; 8] = [
    "history",
    "depth",
    "reliability",
    "durability",
    "deadline",
    "lifespan",
    "liveliness",
    "liveliness_lease_duration",
];

/// Parses a QoS overrides file as rosbag2 reads one: a mapping from topic names to
/// profiles whose policies are names (`keep_last`, `reliable`, `transient_local`, ...) or
/// rmw integers, durations as `{sec, nsec}`. Every problem names the topic and the key.
pub fn parse_qos_overrides(text: &str) -> Result<std::collections::BTreeMap<String, QosOverride>, String> {
    let value: Value = serde_yaml_ng::from_str(text).map_err(|e| format!("not YAML: {e}"))?;
    let map = match &value {
        Value::Null => return Ok(Default::default()),
        Value::Mapping(m) => m,
        other => return Err(format!("expected a mapping of topic names, found {}", kind(other))),
    };
    let mut out = std::collections::BTreeMap::new();
    for (topic, entry) in map {
        let topic = topic
            .as_str()
            .filter(|t| t.starts_with('/'))
            .ok_or_else(|| format!("{topic:?}: a topic name must be a string starting with /"))?;
        let o = parse_override(entry).map_err(|e| format!("{topic}: {e}"))?;
        out.insert(topic.to_owned(), o);
    }
    Ok(out)
}

fn parse_override(entry: &Value) -> Result<QosOverride, String> {
    let map = entry
        .as_mapping()
        .ok_or_else(|| format!("expected a mapping of QoS policies, found {}", kind(entry)))?;
    for key in map.keys() {
        let key = key.as_str().unwrap_or("");
        if !OVERRIDE_KEYS.contains(&key) {
            return Err(format!("unknown key {key:?} (known: {})", OVERRIDE_KEYS.join(", ")));
        }
    }
    let bad = |key: &str| format!("unknown {key} value {:?}", map.get(key));
    let time = |key: &str| map.get(key).map(|v| qos_time(key, v)).transpose();
    Ok(QosOverride {
        history: map
            .get("history")
            .map(|v| History::from_value(v).ok_or_else(|| bad("history")))
            .transpose()?,
        depth: map
            .get("depth")
            .map(|v| v.as_u64().ok_or_else(|| "\"depth\" must be an unsigned integer".to_string()))
            .transpose()?,
        reliability: map
            .get("reliability")
            .map(|v| Reliability::from_value(v).ok_or_else(|| bad("reliability")))
            .transpose()?,
        durability: map
            .get("durability")
            .map(|v| Durability::from_value(v).ok_or_else(|| bad("durability")))
            .transpose()?,
        deadline: time("deadline")?,
        lifespan: time("lifespan")?,
        liveliness: map
            .get("liveliness")
            .map(|v| Liveliness::from_value(v).ok_or_else(|| bad("liveliness")))
            .transpose()?,
        liveliness_lease_duration: time("liveliness_lease_duration")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn v9_text_round_trips() {
        let profiles = vec![QosProfile::default(), QosProfile::latched()];
        let text = qos_profiles_to_yaml(&profiles);
        assert!(text.starts_with("- history: keep_last\n  depth: 10\n  reliability: reliable\n"));
        assert!(text.contains("  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"));
        assert_eq!(parse_qos_profiles_text(&text).unwrap(), profiles);
    }

    #[test]
    fn v8_integer_form_and_foxy_infinity_are_read() {
        // As a Humble/Iron recorder wrote it: rmw integers, Fast DDS's old "infinite".
        let text = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    \
                    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 0\n    nsec: 0\n  \
                    liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  \
                    avoid_ros_namespace_conventions: false";
        let p = &parse_qos_profiles_text(text).unwrap()[0];
        assert_eq!(p.history, History::Unknown);
        assert_eq!(p.reliability, Reliability::Reliable);
        assert_eq!(p.durability, Durability::Volatile);
        assert_eq!(p.deadline, QosTime::INFINITE);
        assert_eq!(p.lifespan, QosTime::UNSPECIFIED);
    }

    #[test]
    fn empty_and_bad_input() {
        assert!(parse_qos_profiles_text("").unwrap().is_empty());
        assert_eq!(qos_profiles_to_yaml(&[]), "");
        let err = parse_qos_profiles_text("- history: sometimes").unwrap_err();
        assert!(err.contains("history"), "{err}");
        assert!(parse_qos_profiles_text("[unclosed")
            .unwrap_err()
            .contains("not YAML"));
    }

    #[test]
    fn overrides_are_partial_profiles_per_topic() {
        let text = "/chatter:\n  reliability: best_effort\n  depth: 5\n/clock:\n  durability: 1\n  \
                    deadline: {sec: 2, nsec: 0}\n";
        let o = parse_qos_overrides(text).unwrap();
        assert_eq!(o["/chatter"].reliability, Some(Reliability::BestEffort));
        assert_eq!(o["/chatter"].depth, Some(5));
        assert_eq!(o["/chatter"].history, None);
        assert_eq!(o["/clock"].durability, Some(Durability::TransientLocal));
        assert_eq!(o["/clock"].deadline, Some(QosTime { sec: 2, nsec: 0 }));
        assert!(parse_qos_overrides("").unwrap().is_empty());
        let e = parse_qos_overrides("/a:\n  reliablity: reliable\n").unwrap_err();
        assert!(e.contains("/a") && e.contains("reliablity") && e.contains("known"), "{e}");
        let e = parse_qos_overrides("/a:\n  durability: sometimes\n").unwrap_err();
        assert!(e.contains("/a") && e.contains("durability"), "{e}");
        let e = parse_qos_overrides("chatter:\n  depth: 1\n").unwrap_err();
        assert!(e.contains("starting with /"), "{e}");
        assert!(parse_qos_overrides("- a\n").unwrap_err().contains("mapping"));
    }
}
