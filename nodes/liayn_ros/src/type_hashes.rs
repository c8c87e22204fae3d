//! The REP 2011 type hash of every type a liayn participant sends or receives, announced
//! in discovery as ROS 2 does: each endpoint's USER_DATA holds `typehash=RIHS01_...;`
//! (`rmw_dds_common`'s encoding), so rclpy's graph API (`get_publishers_info_by_topic`,
//! `ros2 topic info -v`) reports the hash of liayn's endpoints as of its own.
//!
//! liayn's own and the standard messages it mirrors are hashed from their `.msg` text
//! ([`liayn_msgs::type_hash`]). The types of ros2-client's node machinery (`/rosout`,
//! `/parameter_events`, `ros_discovery_info`, the parameter services) are not mirrored
//! there; their hashes are the ones ROS 2 Kilted ships, in [`ROS2_CLIENT_TYPES`]
//! (`tests/python/test_type_hashes.py` checks them against the wheels' type description
//! files).

use liayn_msgs::type_hash::user_data;
use rustdds::DomainParticipant;

/// The types ros2-client's nodes use on their own, with their ROS 2 Kilted hashes. A
/// service's hash is announced on its request and its response endpoints, as rmw does.
pub const ROS2_CLIENT_TYPES: &[(&str, &str)] = &[
    (
        "rmw_dds_common/msg/ParticipantEntitiesInfo",
        "RIHS01_91a0593bacdcc50ea9bdcf849a938b128412cc1ea821245c663bcd26f83c295e",
    ),
    ("rcl_interfaces/srv/GetParameters", "RIHS01_bf9803d5c74cf989a5de3e0c2e99444599a627c7ff75f97b8c05b01003675cbc"),
    ("rcl_interfaces/srv/GetParameterTypes", "RIHS01_da199c878688b3e530bdfe3ca8f74cb9fa0c303101e980a9e8f260e25e1c80ca"),
    ("rcl_interfaces/srv/SetParameters", "RIHS01_56eed9a67e169f9cb6c1f987bc88f868c14a8fc9f743a263bc734c154015d7e0"),
    (
        "rcl_interfaces/srv/SetParametersAtomically",
        "RIHS01_0e192ef259c07fc3c07a13191d27002222e65e00ccec653ca05e856f79285fcd",
    ),
    ("rcl_interfaces/srv/ListParameters", "RIHS01_3e6062bfbb27bfb8730d4cef2558221f51a11646d78e7bb30a1e83afac3aad9d"),
    ("rcl_interfaces/srv/DescribeParameters", "RIHS01_845b484d71eb0673dae682f2e3ba3c4851a65a3dcfb97bddd82c5b57e91e4cff"),
];

/// The DDS type names ROS 2 uses for `pkg/msg/Type` (one) or `pkg/srv/Type` (its request
/// and its response).
pub fn dds_type_names(type_name: &str) -> Vec<String> {
    match type_name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => vec![format!("{pkg}::msg::dds_::{ty}_")],
        [pkg, "srv", ty] => vec![
            format!("{pkg}::srv::dds_::{ty}_Request_"),
            format!("{pkg}::srv::dds_::{ty}_Response_"),
        ],
        _ => Vec::new(),
    }
}

/// Every (ROS type name, hash) a liayn endpoint may have.
pub fn all() -> Vec<(String, String)> {
    let mut out: Vec<(String, String)> = liayn_msgs::all_messages()
        .into_iter()
        .map(|m| (m.type_name.to_owned(), (m.type_hash)()))
        .collect();
    out.extend(ROS2_CLIENT_TYPES.iter().map(|(t, h)| ((*t).to_owned(), (*h).to_owned())));
    out
}

/// Makes `participant` announce the type hash with every endpoint of a known type; call
/// it before the first endpoint is created (ros2-client's context creates the graph's).
pub fn register(participant: &DomainParticipant) {
    for (type_name, hash) in all() {
        for dds_name in dds_type_names(&type_name) {
            participant.set_type_user_data(&dds_name, user_data(&hash));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_type_has_one_well_formed_hash() {
        let all = all();
        for (name, hash) in &all {
            assert!(!dds_type_names(name).is_empty(), "{name}");
            let hex = hash.strip_prefix("RIHS01_").unwrap_or_else(|| panic!("{name}: {hash}"));
            assert!(hex.len() == 64 && hex.chars().all(|c| c.is_ascii_hexdigit()), "{name}: {hash}");
        }
        let mut names: Vec<_> = all.iter().map(|(n, _)| n).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), all.len(), "a type listed twice");
    }

    #[test]
    fn services_announce_on_request_and_response() {
        assert_eq!(
            dds_type_names("rcl_interfaces/srv/GetParameters"),
            [
                "rcl_interfaces::srv::dds_::GetParameters_Request_",
                "rcl_interfaces::srv::dds_::GetParameters_Response_"
            ]
        );
        assert_eq!(dds_type_names("sensor_msgs/msg/JointState"), ["sensor_msgs::msg::dds_::JointState_"]);
    }
}
