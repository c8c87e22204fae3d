//! The `ros2msg` schema text rosbag2 stores with each message type.
//!
//! It is the top-level `.msg` text, then for every type it depends on (directly or not) a line
//! of 80 `=`, a line `MSG: pkg/Type`, and that type's `.msg` text:
//!
//! ```text
//! std_msgs/Header header
//! string[] name
//! ================================================================================
//! MSG: std_msgs/Header
//! builtin_interfaces/Time stamp
//! string frame_id
//! ================================================================================
//! MSG: builtin_interfaces/Time
//! int32 sec
//! uint32 nanosec
//! ```
//!
//! The `MSG:` line names the type without its `msg` namespace, as rosbag2 and rosbags write it.

/// The separator line between definitions.
pub const DEFINITION_SEPARATOR: &str =
    "================================================================================";

/// Builds the `ros2msg` schema text from the top-level `.msg` text and its dependencies, given
/// as `(type name, .msg text)`. A dependency may be named `pkg/Type` or `pkg/msg/Type`; the text
/// uses `pkg/Type`. List each dependency once; the order is kept.
pub fn ros2msg_schema(top_level: &str, dependencies: &[(&str, &str)]) -> String {
    let mut out = String::with_capacity(
        top_level.len()
            + dependencies
                .iter()
                .map(|(n, t)| n.len() + t.len() + 90)
                .sum::<usize>(),
    );
    push_section(&mut out, top_level);
    for (name, text) in dependencies {
        out.push_str(DEFINITION_SEPARATOR);
        out.push('\n');
        out.push_str("MSG: ");
        out.push_str(&short_type_name(name));
        out.push('\n');
        push_section(&mut out, text);
    }
    out
}

// Each section ends in exactly one newline, so the separator always starts a line.
fn push_section(out: &mut String, text: &str) {
    let body = text.trim_end_matches(['\n', '\r']);
    out.push_str(body);
    out.push('\n');
}

/// `pkg/msg/Type` → `pkg/Type`; other forms unchanged.
pub fn short_type_name(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

/// Splits a `ros2msg` schema text back into the top-level text and its `(type, text)`
/// dependencies. Text without separators is all top level.
pub fn split_ros2msg(schema: &str) -> (String, Vec<(String, String)>) {
    let mut sections = Vec::new();
    let mut current = String::new();
    let mut current_name: Option<String> = None;
    let mut lines = schema.lines().peekable();
    while let Some(line) = lines.next() {
        if line == DEFINITION_SEPARATOR {
            if let Some(next) = lines.peek() {
                if let Some(name) = next.strip_prefix("MSG: ") {
                    sections.push((current_name.take(), std::mem::take(&mut current)));
                    current_name = Some(name.trim().to_string());
                    lines.next();
                    continue;
                }
            }
        }
        current.push_str(line);
        current.push('\n');
    }
    sections.push((current_name, current));
    let mut iter = sections.into_iter();
    let top = iter.next().map(|(_, t)| t).unwrap_or_default();
    let deps = iter.map(|(n, t)| (n.unwrap_or_default(), t)).collect();
    (top, deps)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_rosbag2_layout_and_splits_back() {
        let text = ros2msg_schema(
            "builtin_interfaces/Time clock\n",
            &[("builtin_interfaces/msg/Time", "int32 sec\nuint32 nanosec")],
        );
        assert_eq!(
            text,
            format!(
                "builtin_interfaces/Time clock\n{}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n",
                "=".repeat(80)
            )
        );
        let (top, deps) = split_ros2msg(&text);
        assert_eq!(top, "builtin_interfaces/Time clock\n");
        assert_eq!(
            deps,
            vec![(
                "builtin_interfaces/Time".to_string(),
                "int32 sec\nuint32 nanosec\n".to_string()
            )]
        );
    }

    #[test]
    fn no_dependencies() {
        assert_eq!(ros2msg_schema("string data", &[]), "string data\n");
        assert_eq!(split_ros2msg("string data\n").1.len(), 0);
    }
}
