//! ROS 2 names: node names from `__node`/`__ns` rules, topic names expanded against the
//! node (relative, `~` private, `{node}`/`{ns}` substitutions) and then remapped, in
//! the order rcl does it: the first rule whose expanded `from` equals the expanded name
//! wins.

use ros2_client::{Name, NodeName};

use crate::ros_args::RemapRule;

/// A node or topic name that is not a valid ROS 2 name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid ROS name `{name}`: {problem}")]
pub struct NameError {
    pub name: String,
    pub problem: String,
}

fn name_error(name: &str, problem: impl Into<String>) -> NameError {
    NameError {
        name: name.to_owned(),
        problem: problem.into(),
    }
}

/// The node's name after the `__node:=` and `__ns:=` rules that apply to it.
///
/// `default_name` is the node's original base name (the one a `node:` prefix refers
/// to), `default_ns` its namespace when no rule changes it.
pub fn resolve_node_name(
    default_name: &str,
    default_ns: &str,
    remaps: &[RemapRule],
) -> Result<NodeName, NameError> {
    let applies = |r: &&RemapRule| r.node.as_deref().is_none_or(|n| n == default_name);
    let name = remaps
        .iter()
        .filter(applies)
        .find(|r| r.from == "__node")
        .map_or(default_name, |r| r.to.as_str());
    let ns = remaps
        .iter()
        .filter(applies)
        .find(|r| r.from == "__ns")
        .map_or(default_ns, |r| r.to.as_str());
    if !ns.starts_with('/') {
        return Err(name_error(
            ns,
            "a node namespace must be absolute (start with `/`)",
        ));
    }
    check_tokens(ns, ns.trim_start_matches('/'), ns == "/")?;
    check_tokens(name, name, false)?;
    NodeName::new(ns, name).map_err(|e| name_error(&format!("{ns}/{name}"), e.to_string()))
}

/// Checks the `/`-separated tokens of `body`: each non-empty, of `[A-Za-z0-9_]`, not
/// starting with a digit, without `__`.
fn check_tokens(whole: &str, body: &str, allow_empty: bool) -> Result<(), NameError> {
    if body.is_empty() {
        return if allow_empty {
            Ok(())
        } else {
            Err(name_error(whole, "empty"))
        };
    }
    for token in body.split('/') {
        if token.is_empty() {
            return Err(name_error(whole, "empty token (a `//` or a trailing `/`)"));
        }
        if let Some(c) = token
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || *c == '_'))
        {
            return Err(name_error(whole, format!("`{c}` is not allowed")));
        }
        if token.starts_with(|c: char| c.is_ascii_digit()) {
            return Err(name_error(whole, "a token starts with a digit"));
        }
        if token.contains("__") {
            return Err(name_error(whole, "`__` is reserved"));
        }
    }
    Ok(())
}

/// Expands `name` against `node` to a fully qualified name (`/ns/.../base`).
pub fn expand_topic_name(name: &str, node: &NodeName) -> Result<String, NameError> {
    let ns = node.namespace();
    let fqn = node.fully_qualified_name();
    let substituted = name
        .replace("{node}", node.base_name())
        .replace("{ns}", ns)
        .replace("{namespace}", ns);
    let expanded = if let Some(rest) = substituted.strip_prefix('~') {
        if rest.is_empty() {
            fqn
        } else if let Some(rest) = rest.strip_prefix('/') {
            format!("{fqn}/{rest}")
        } else {
            return Err(name_error(name, "`~` must be followed by `/`"));
        }
    } else if substituted.starts_with('/') {
        substituted
    } else if ns == "/" {
        format!("/{substituted}")
    } else {
        format!("{ns}/{substituted}")
    };
    // `{ns}` of the root namespace is `/`, which makes `{ns}/x` start with `//`.
    let expanded = if name.contains('{') {
        expanded.replace("//", "/")
    } else {
        expanded
    };
    check_tokens(name, &expanded[1..], false)?;
    Ok(expanded)
}

/// The fully qualified name of topic `name` for `node`, after remapping.
///
/// `original_node_name` is what a `node:` prefix of a rule is compared with.
pub fn resolve_topic_name(
    name: &str,
    node: &NodeName,
    original_node_name: &str,
    remaps: &[RemapRule],
) -> Result<String, NameError> {
    let expanded = expand_topic_name(name, node)?;
    for rule in remaps {
        if rule.from.starts_with("__") {
            continue; // __node, __ns: node rules
        }
        if rule
            .node
            .as_deref()
            .is_some_and(|n| n != original_node_name)
        {
            continue;
        }
        if expand_topic_name(&rule.from, node)? == expanded {
            return expand_topic_name(&rule.to, node);
        }
    }
    Ok(expanded)
}

/// A fully qualified name as the `Name` ros2-client creates topics with.
pub fn to_ros2_name(fqn: &str) -> Result<Name, NameError> {
    Name::parse(fqn).map_err(|e| name_error(fqn, e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(node: Option<&str>, from: &str, to: &str) -> RemapRule {
        RemapRule {
            node: node.map(str::to_owned),
            from: from.into(),
            to: to.into(),
        }
    }

    #[test]
    fn node_rules_rename_and_move_the_node() {
        let n = resolve_node_name("sim", "/", &[]).unwrap();
        assert_eq!(n.fully_qualified_name(), "/sim");
        let rules = [
            rule(None, "__ns", "/w0"),
            rule(Some("sim"), "__node", "sim0"),
        ];
        let n = resolve_node_name("sim", "/", &rules).unwrap();
        assert_eq!(n.fully_qualified_name(), "/w0/sim0");
        // A rule for another node does not apply.
        let n = resolve_node_name("agent", "/", &rules).unwrap();
        assert_eq!(n.fully_qualified_name(), "/w0/agent");
        // The first matching rule wins.
        let rules = [rule(None, "__node", "a"), rule(None, "__node", "b")];
        assert_eq!(
            resolve_node_name("sim", "/", &rules).unwrap().base_name(),
            "a"
        );
        assert!(resolve_node_name("sim", "/", &[rule(None, "__ns", "w0")]).is_err());
        assert!(resolve_node_name("sim", "/", &[rule(None, "__ns", "/w0/")]).is_err());
        assert!(resolve_node_name("sim", "/", &[rule(None, "__node", "9lives")]).is_err());
    }

    #[test]
    fn expansion_follows_ros2_rules() {
        let root = NodeName::new("/", "sim").unwrap();
        let w0 = NodeName::new("/w0", "sim").unwrap();
        assert_eq!(
            expand_topic_name("joint_states", &root).unwrap(),
            "/joint_states"
        );
        assert_eq!(
            expand_topic_name("joint_states", &w0).unwrap(),
            "/w0/joint_states"
        );
        assert_eq!(expand_topic_name("/clock", &w0).unwrap(), "/clock");
        assert_eq!(expand_topic_name("~/debug", &w0).unwrap(), "/w0/sim/debug");
        assert_eq!(expand_topic_name("~", &root).unwrap(), "/sim");
        assert_eq!(expand_topic_name("{node}/x", &w0).unwrap(), "/w0/sim/x");
        assert_eq!(expand_topic_name("{ns}/x", &root).unwrap(), "/x");
        assert_eq!(expand_topic_name("a/b", &w0).unwrap(), "/w0/a/b");
        for bad in ["", "a//b", "a/", "1a", "a b", "~x", "a__b"] {
            assert!(expand_topic_name(bad, &w0).is_err(), "{bad}");
        }
    }

    #[test]
    fn remapping_matches_expanded_names() {
        let w0 = NodeName::new("/w0", "sim").unwrap();
        let rules = [
            rule(Some("agent"), "step", "/nope"),
            rule(None, "/w0/step", "steps"),
            rule(None, "step", "/never"), // shadowed by the rule above
            rule(None, "~/x", "/y"),
        ];
        let r = |n: &str| resolve_topic_name(n, &w0, "sim", &rules).unwrap();
        assert_eq!(r("step"), "/w0/steps");
        assert_eq!(r("/w0/step"), "/w0/steps");
        assert_eq!(r("~/x"), "/y");
        assert_eq!(r("/w0/sim/x"), "/y");
        assert_eq!(r("action"), "/w0/action");
        let as_agent = resolve_topic_name("step", &w0, "agent", &rules).unwrap();
        assert_eq!(as_agent, "/nope");
        let name = to_ros2_name("/w0/steps").unwrap();
        assert!(name.is_absolute());
        assert_eq!(name.to_string(), "/w0/steps");
    }
}
