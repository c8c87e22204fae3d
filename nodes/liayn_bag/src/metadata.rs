//! `metadata.yaml`: the rosbag2 bag information that `ros2 bag info` reads.
//!
//! Written in version 9 (Jazzy), field for field in the order rosbag2's `yaml.hpp` encodes them.
//! Read from any version 1 to 9: fields a version did not have default, and
//! `offered_qos_profiles` is accepted both as the version-9 sequence and as the older string.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_yaml_ng::Value;

use crate::error::{Error, Result};
use crate::qos::{parse_qos_profiles, QosProfile};

/// The metadata version this crate writes (rosbag2 Jazzy).
pub const METADATA_VERSION: i64 = 9;

/// The file name of a bag's metadata inside the bag folder.
pub const METADATA_FILE: &str = "metadata.yaml";

/// A duration in nanoseconds, as `{nanoseconds: N}`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Nanoseconds {
    pub nanoseconds: u64,
}

/// A time since the Unix epoch, as `{nanoseconds_since_epoch: N}`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TimeSinceEpoch {
    pub nanoseconds_since_epoch: u64,
}

/// One topic's description.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicMetadata {
    pub name: String,
    /// `pkg/msg/Type`.
    #[serde(rename = "type")]
    pub type_name: String,
    pub serialization_format: String,
    #[serde(deserialize_with = "deserialize_qos", default)]
    pub offered_qos_profiles: Vec<QosProfile>,
    /// `RIHS01_<sha256>` of the type description, or empty when unknown.
    #[serde(default)]
    pub type_description_hash: String,
}

/// A topic and how many messages the bag holds on it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TopicWithMessageCount {
    pub topic_metadata: TopicMetadata,
    pub message_count: u64,
}

/// One data file of the bag.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileInformation {
    pub path: String,
    pub starting_time: TimeSinceEpoch,
    pub duration: Nanoseconds,
    pub message_count: u64,
}

/// The contents of `rosbag2_bagfile_information`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BagMetadata {
    pub version: i64,
    pub storage_identifier: String,
    pub duration: Nanoseconds,
    pub starting_time: TimeSinceEpoch,
    pub message_count: u64,
    pub topics_with_message_count: Vec<TopicWithMessageCount>,
    #[serde(default)]
    pub compression_format: String,
    #[serde(default)]
    pub compression_mode: String,
    pub relative_file_paths: Vec<String>,
    #[serde(default)]
    pub files: Vec<FileInformation>,
    #[serde(default, deserialize_with = "deserialize_custom_data")]
    pub custom_data: BTreeMap<String, String>,
    #[serde(default)]
    pub ros_distro: String,
}

#[derive(Serialize, Deserialize)]
struct MetadataFile {
    rosbag2_bagfile_information: BagMetadata,
}

fn deserialize_qos<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<QosProfile>, D::Error> {
    let value = Value::deserialize(d)?;
    parse_qos_profiles(&value)
        .map_err(|e| serde::de::Error::custom(format!("offered_qos_profiles: {e}")))
}

// rosbag2 writes `custom_data: ~` (or omits it) when there is none.
fn deserialize_custom_data<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> Result<BTreeMap<String, String>, D::Error> {
    Ok(Option::<BTreeMap<String, String>>::deserialize(d)?.unwrap_or_default())
}

impl BagMetadata {
    /// Serialises as the full `metadata.yaml` text.
    pub fn to_yaml(&self) -> String {
        let file = MetadataFile {
            rosbag2_bagfile_information: self.clone(),
        };
        // Plain strings, integers and maps: serialisation cannot fail.
        serde_yaml_ng::to_string(&file).unwrap_or_default()
    }

    /// Serialises the inner mapping only, as rosbag2 stores it in the MCAP `rosbag2` metadata
    /// record (`serialized_metadata`).
    pub fn to_inner_yaml(&self) -> String {
        serde_yaml_ng::to_string(self).unwrap_or_default()
    }

    /// Parses `metadata.yaml` text; `path` is only used in the error.
    pub fn from_yaml(text: &str, path: &Path) -> Result<BagMetadata> {
        let bad = |detail: String| Error::BadMetadata {
            path: path.to_path_buf(),
            detail,
        };
        let value: Value = serde_yaml_ng::from_str(text).map_err(|e| bad(e.to_string()))?;
        let inner = value
            .get("rosbag2_bagfile_information")
            .ok_or_else(|| bad("no top-level key rosbag2_bagfile_information".into()))?;
        // Check the version before the shape, so a future version's new layout is reported
        // as "unsupported version" rather than as a confusing field error.
        let version = inner
            .get("version")
            .and_then(Value::as_i64)
            .ok_or_else(|| {
                bad("rosbag2_bagfile_information.version is missing or not an integer".into())
            })?;
        if !(1..=METADATA_VERSION).contains(&version) {
            return Err(Error::UnsupportedMetadataVersion {
                path: path.to_path_buf(),
                version,
            });
        }
        BagMetadata::deserialize(inner.clone()).map_err(|e| bad(e.to_string()))
    }

    /// Reads and parses a `metadata.yaml` file.
    pub fn read(path: &Path) -> Result<BagMetadata> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, "read", e))?;
        BagMetadata::from_yaml(&text, path)
    }

    /// Writes `metadata.yaml` into `dir` atomically: a temporary file renamed over the old one,
    /// so a reader (or a crash) never sees half a file.
    pub fn write_atomically(&self, dir: &Path) -> Result<()> {
        let path = dir.join(METADATA_FILE);
        let tmp = dir.join(format!("{METADATA_FILE}.tmp"));
        std::fs::write(&tmp, self.to_yaml()).map_err(|e| Error::io(&tmp, "write", e))?;
        std::fs::rename(&tmp, &path).map_err(|e| Error::io(&path, "replace", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qos::QosProfile;

    fn sample() -> BagMetadata {
        BagMetadata {
            version: METADATA_VERSION,
            storage_identifier: "mcap".into(),
            duration: Nanoseconds {
                nanoseconds: 1_500_000_000,
            },
            starting_time: TimeSinceEpoch {
                nanoseconds_since_epoch: 1_717_000_000_000_000_000,
            },
            message_count: 3,
            topics_with_message_count: vec![TopicWithMessageCount {
                topic_metadata: TopicMetadata {
                    name: "/chatter".into(),
                    type_name: "std_msgs/msg/String".into(),
                    serialization_format: "cdr".into(),
                    offered_qos_profiles: vec![QosProfile::default()],
                    type_description_hash: "RIHS01_abc".into(),
                },
                message_count: 3,
            }],
            compression_format: String::new(),
            compression_mode: String::new(),
            relative_file_paths: vec!["demo_0.mcap".into()],
            files: vec![FileInformation {
                path: "demo_0.mcap".into(),
                starting_time: TimeSinceEpoch {
                    nanoseconds_since_epoch: 1_717_000_000_000_000_000,
                },
                duration: Nanoseconds {
                    nanoseconds: 1_500_000_000,
                },
                message_count: 3,
            }],
            custom_data: BTreeMap::new(),
            ros_distro: "jazzy".into(),
        }
    }

    #[test]
    fn round_trip_and_layout() {
        let m = sample();
        let text = m.to_yaml();
        assert!(text.starts_with(
            "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n"
        ));
        // version 9: the QoS is a YAML sequence, not a string
        assert!(
            text.contains("      offered_qos_profiles:\n      - history: keep_last\n"),
            "{text}"
        );
        assert_eq!(
            BagMetadata::from_yaml(&text, Path::new("m.yaml")).unwrap(),
            m
        );
    }

    #[test]
    fn reads_version_8_string_qos_and_null_custom_data() {
        let text = "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: mcap\n  \
            duration:\n    nanoseconds: 5\n  starting_time:\n    nanoseconds_since_epoch: 7\n  \
            message_count: 1\n  topics_with_message_count:\n    - topic_metadata:\n        \
            name: /a\n        type: std_msgs/msg/String\n        serialization_format: cdr\n        \
            offered_qos_profiles: \"- history: 1\\n  depth: 7\\n  reliability: 1\\n  durability: 2\\n  \
            deadline:\\n    sec: 0\\n    nsec: 0\\n  lifespan:\\n    sec: 0\\n    nsec: 0\\n  \
            liveliness: 1\\n  liveliness_lease_duration:\\n    sec: 0\\n    nsec: 0\\n  \
            avoid_ros_namespace_conventions: false\"\n        type_description_hash: \"\"\n      \
            message_count: 1\n  compression_format: \"\"\n  compression_mode: \"\"\n  \
            relative_file_paths:\n    - a_0.mcap\n  files: []\n  custom_data: ~\n  ros_distro: iron\n";
        let m = BagMetadata::from_yaml(text, Path::new("m.yaml")).unwrap();
        assert_eq!(
            m.topics_with_message_count[0]
                .topic_metadata
                .offered_qos_profiles[0]
                .depth,
            7
        );
        assert!(m.custom_data.is_empty());
    }

    #[test]
    fn errors_name_the_problem() {
        let p = Path::new("bag/metadata.yaml");
        let e = BagMetadata::from_yaml("foo: 1", p).unwrap_err().to_string();
        assert!(
            e.contains("bag/metadata.yaml") && e.contains("rosbag2_bagfile_information"),
            "{e}"
        );
        let e = BagMetadata::from_yaml("rosbag2_bagfile_information:\n  version: 12\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("version 12"), "{e}");
        let e = BagMetadata::from_yaml("rosbag2_bagfile_information:\n  version: 9\n", p)
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing field"), "{e}");
        assert!(BagMetadata::from_yaml(": : :\n\t", p).is_err());
    }
}
