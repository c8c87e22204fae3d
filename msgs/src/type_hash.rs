//! REP 2011 type hashes (`RIHS01_<sha256>`), computed from the `.msg` definitions.
//!
//! Since Iron, a ROS 2 endpoint announces the hash of its type in its discovery user data
//! (`typehash=RIHS01_...;`), rclpy's graph API reports it, and rosbag2 stores it as a
//! topic's `type_description_hash`. The hash is the SHA-256 of one JSON text: the
//! `type_description_interfaces/TypeDescription` of the type (its fields, each with a
//! type id, capacities and nested type name; no constants, no default values) and of
//! every type it refers to, directly or not, sorted by name. The JSON is Python's
//! `json.dumps` with `separators=(', ', ': ')`, which is what `rosidl_generator_type_description`
//! hashes; `tests/python/test_type_hashes.py` checks these hashes against that generator
//! and against the type description files of the ROS 2 Kilted wheels.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use sha2::{Digest, Sha256};

use crate::definition::{parse_msg_for_hash, ParseError, RosType};

/// The prefix of a version-1 ROS interface hash.
pub const RIHS01_PREFIX: &str = "RIHS01_";

// `type_description_interfaces/msg/FieldType`: a scalar's id; an array adds 48, a bounded
// sequence 96, an unbounded sequence 144.
const NESTED_TYPE: u32 = 1;
const BOUNDED_STRING: u32 = 21;
const ARRAY: u32 = 48;
const BOUNDED_SEQUENCE: u32 = 96;
const UNBOUNDED_SEQUENCE: u32 = 144;

fn primitive_id(name: &str) -> u32 {
    match name {
        "int8" => 2,
        "uint8" => 3,
        "int16" => 4,
        "uint16" => 5,
        "int32" => 6,
        "uint32" => 7,
        "int64" => 8,
        "uint64" => 9,
        "float32" => 10,
        "float64" => 11,
        "bool" => 15,
        "byte" => 16,
        "string" => 17,
        "wstring" => 18,
        other => unreachable!("`{other}` is not a primitive of the .msg language"),
    }
}

/// (type id, capacity, string capacity, nested type name) of a field's type.
fn field_type(ty: &RosType) -> (u32, usize, usize, String) {
    let scalar = |t: &RosType| -> (u32, usize, String) {
        match t {
            RosType::Primitive(p) => (primitive_id(p), 0, String::new()),
            RosType::BoundedString(n) => (BOUNDED_STRING, *n, String::new()),
            RosType::Message(name) => (NESTED_TYPE, 0, name.clone()),
            // The .msg language has no nested containers.
            other => unreachable!("a container inside a container: {other}"),
        }
    };
    match ty {
        RosType::Array(t, n) => {
            let (id, sc, nested) = scalar(t);
            (id + ARRAY, *n, sc, nested)
        }
        RosType::BoundedSequence(t, n) => {
            let (id, sc, nested) = scalar(t);
            (id + BOUNDED_SEQUENCE, *n, sc, nested)
        }
        RosType::Sequence(t) => {
            let (id, sc, nested) = scalar(t);
            (id + UNBOUNDED_SEQUENCE, 0, sc, nested)
        }
        scalar_type => {
            let (id, sc, nested) = scalar(scalar_type);
            (id, 0, sc, nested)
        }
    }
}

/// A JSON string literal as Python's `json.dumps(ensure_ascii=True)` writes it.
fn json_string(s: &str, out: &mut String) {
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if c.is_ascii() && !c.is_ascii_control() => out.push(c),
            c => {
                let mut units = [0u16; 2];
                for unit in c.encode_utf16(&mut units) {
                    let _ = write!(out, "\\u{unit:04x}");
                }
            }
        }
    }
    out.push('"');
}

/// One `IndividualTypeDescription`, its default values left out (they are not hashed).
fn individual_description(type_name: &str, definition: &str, out: &mut String) -> Result<(), ParseError> {
    let layout = parse_msg_for_hash(type_name, definition)?;
    out.push_str("{\"type_name\": ");
    json_string(type_name, out);
    out.push_str(", \"fields\": [");
    let mut fields: Vec<(String, RosType)> =
        layout.fields.into_iter().map(|f| (f.name, f.ty)).collect();
    if fields.is_empty() {
        // rosidl gives an empty message one member, as C and C++ need.
        fields.push((
            "structure_needs_at_least_one_member".to_owned(),
            RosType::Primitive("uint8"),
        ));
    }
    for (i, (name, ty)) in fields.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        let (type_id, capacity, string_capacity, nested) = field_type(ty);
        out.push_str("{\"name\": ");
        json_string(name, out);
        let _ = write!(
            out,
            ", \"type\": {{\"type_id\": {type_id}, \"capacity\": {capacity}, \"string_capacity\": {string_capacity}, \"nested_type_name\": "
        );
        json_string(&nested, out);
        out.push_str("}}");
    }
    out.push_str("]}");
    Ok(())
}

/// The JSON text REP 2011 hashes for `type_name` (`pkg/msg/Type`) with `definition`;
/// `referenced` holds (name, definition) of every type it refers to, directly or not
/// (repeats are fine).
pub fn hashable_json(
    type_name: &str,
    definition: &str,
    referenced: &[(&str, &str)],
) -> Result<String, ParseError> {
    let sorted: BTreeMap<&str, &str> = referenced.iter().copied().collect();
    let mut out = String::from("{\"type_description\": ");
    individual_description(type_name, definition, &mut out)?;
    out.push_str(", \"referenced_type_descriptions\": [");
    for (i, (name, text)) in sorted.iter().enumerate() {
        if i > 0 {
            out.push_str(", ");
        }
        individual_description(name, text, &mut out)?;
    }
    out.push_str("]}");
    Ok(out)
}

/// `RIHS01_` and the SHA-256 of [`hashable_json`], in lowercase hex.
pub fn type_hash(type_name: &str, definition: &str, referenced: &[(&str, &str)]) -> Result<String, ParseError> {
    let digest = Sha256::digest(hashable_json(type_name, definition, referenced)?.as_bytes());
    let mut out = String::from(RIHS01_PREFIX);
    for byte in digest {
        let _ = write!(out, "{byte:02x}");
    }
    Ok(out)
}

/// The discovery user data a ROS 2 endpoint of a type with `hash` announces (what
/// `rmw_dds_common::encode_type_hash_for_user_data_qos` writes).
pub fn user_data(hash: &str) -> Vec<u8> {
    format!("typehash={hash};").into_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::RosMessage;

    // Hashes from the `type_hashes` of the type description files the ROS 2 Kilted wheels
    // ship (`share/<pkg>/msg/<Type>.json`); the Python test checks every type against them.
    #[test]
    fn standard_types_hash_as_ros_2_kilted_does() {
        assert_eq!(
            crate::builtin_interfaces::Time::type_hash(),
            "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197"
        );
        assert_eq!(
            crate::std_msgs::Header::type_hash(),
            "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"
        );
        assert_eq!(
            crate::sensor_msgs::JointState::type_hash(),
            "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"
        );
    }

    #[test]
    fn the_hashed_text_is_pythons_json_without_defaults() {
        let json = hashable_json("p/msg/T", "byte b 1\nstring<=4[<=3] s\nfloat64[2] a\n", &[]).unwrap();
        assert_eq!(
            json,
            "{\"type_description\": {\"type_name\": \"p/msg/T\", \"fields\": [\
             {\"name\": \"b\", \"type\": {\"type_id\": 16, \"capacity\": 0, \"string_capacity\": 0, \"nested_type_name\": \"\"}}, \
             {\"name\": \"s\", \"type\": {\"type_id\": 117, \"capacity\": 3, \"string_capacity\": 4, \"nested_type_name\": \"\"}}, \
             {\"name\": \"a\", \"type\": {\"type_id\": 59, \"capacity\": 2, \"string_capacity\": 0, \"nested_type_name\": \"\"}}]}, \
             \"referenced_type_descriptions\": []}"
        );
    }

    #[test]
    fn an_empty_message_has_the_placeholder_member() {
        let json = hashable_json("p/msg/Empty", "# nothing\nuint8 K=1\n", &[]).unwrap();
        assert!(json.contains("structure_needs_at_least_one_member"), "{json}");
        assert!(!json.contains("\"K\""), "constants are not hashed: {json}");
    }
}
