//! Every Rust mirror has exactly the fields of its `.msg` definition, and every message a
//! definition refers to is mirrored too.

use liayn_msgs::definition::{check_layout, parse_msg};
use liayn_msgs::msg::EnvStep;
use liayn_msgs::{all_messages, find_message, RosMessage};

#[test]
fn every_rust_type_matches_its_msg_definition() {
    let specs = all_messages();
    assert_eq!(specs.len(), 33);
    for spec in specs {
        check_layout(spec.type_name, spec.definition, &(spec.fields)())
            .unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn every_referenced_message_is_mirrored() {
    for spec in all_messages() {
        let layout = parse_msg(spec.type_name, spec.definition).unwrap();
        for field in layout.fields {
            if let Some(name) = field.ty.message_name() {
                assert!(
                    find_message(name).is_some(),
                    "{}: field `{}` is a {name}, which has no Rust mirror",
                    spec.type_name,
                    field.name
                );
            }
        }
    }
}

#[test]
fn the_package_msg_files_are_the_crate_definitions() {
    // The CMake package lists the same files the crate include_str!s.
    let cmake = include_str!("../CMakeLists.txt");
    for spec in all_messages()
        .iter()
        .filter(|s| s.type_name.starts_with("liayn_msgs/"))
    {
        let file = format!("msg/{}.msg", spec.type_name.rsplit('/').next().unwrap());
        assert!(
            cmake.contains(&format!("\"{file}\"")),
            "CMakeLists.txt does not list {file}"
        );
        let on_disk =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/").to_owned() + &file)
                .unwrap();
        assert_eq!(on_disk, spec.definition, "{file}");
    }
}

#[test]
fn names_follow_ros2() {
    assert_eq!(EnvStep::TYPE_NAME, "liayn_msgs/msg/EnvStep");
    assert_eq!(EnvStep::dds_type_name(), "liayn_msgs::msg::dds_::EnvStep_");
    assert_eq!(
        liayn_msgs::sensor_msgs::JointState::dds_type_name(),
        "sensor_msgs::msg::dds_::JointState_"
    );
}

#[test]
fn schema_text_carries_each_dependency_once() {
    let schema = EnvStep::schema_text();
    let sections: Vec<&str> = schema.split(&"=".repeat(80)).collect();
    assert_eq!(sections.len(), 3, "{schema}");
    assert!(sections[0].contains("float64[] observation"));
    assert!(
        sections[1].starts_with("\nMSG: std_msgs/Header\n"),
        "{}",
        sections[1]
    );
    assert!(
        sections[2].starts_with("\nMSG: builtin_interfaces/Time\n"),
        "{}",
        sections[2]
    );
    // DiagnosticArray needs Header, Time, DiagnosticStatus and KeyValue.
    let schema = liayn_msgs::diagnostic_msgs::DiagnosticArray::schema_text();
    for dep in [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: diagnostic_msgs/DiagnosticStatus",
        "MSG: diagnostic_msgs/KeyValue",
    ] {
        assert_eq!(schema.matches(dep).count(), 1, "{dep} in\n{schema}");
    }
}

#[test]
fn weights_schema_carries_the_tensor_type() {
    let schema = liayn_msgs::msg::Weights::schema_text();
    for dep in [
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
        "MSG: liayn_msgs/Tensor",
    ] {
        assert_eq!(schema.matches(dep).count(), 1, "{dep} in\n{schema}");
    }
    assert!(schema.contains("float32[] data"), "{schema}");
}
