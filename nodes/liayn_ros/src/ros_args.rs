//! `--ros-args`, parsed as rcl parses them.
//!
//! A command line is the program's own arguments with any number of ROS blocks among
//! them: each block starts at `--ros-args` and runs to a lone `--` or to the end.
//! [`split_ros_args`] separates the two, so the program's own parser (clap) never sees
//! the ROS part. Inside a block:
//!
//! | argument | meaning |
//! |---|---|
//! | `-r`, `--remap [node:]from:=to` | rename a topic; `__node:=name` and `__ns:=/ns` rename the node |
//! | `-p`, `--param [node:]name:=value` | set a parameter; `value` is YAML (`3` is an integer, `3.0` a double) |
//! | `--params-file FILE` | parameters in ROS 2 YAML form (see [`crate::params`]) |
//! | `--log-level [logger:=]level` | `debug`, `info`, `warn`, `error` or `fatal`; a logger is a tracing target |
//! | `--enable-rosout-logs`, `--disable-rosout-logs` | whether log records also go to `/rosout` |
//!
//! A `node:` prefix restricts a rule to the node whose original name is `node`. Anything
//! else in a block is an error that says what was not understood.

use std::path::PathBuf;

use crate::params::ParamValue;

/// A `--ros-args` block that cannot be understood.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RosArgsError {
    #[error("--ros-args: `{flag}` needs a value")]
    MissingValue { flag: String },
    #[error("--ros-args: unknown argument `{arg}` (known: -r/--remap, -p/--param, --params-file, --log-level, --enable-rosout-logs, --disable-rosout-logs; `--` ends the block)")]
    Unknown { arg: String },
    #[error("--ros-args: {flag} `{value}`: {problem}")]
    BadRule {
        flag: &'static str,
        value: String,
        problem: String,
    },
}

/// One `-r [node:]from:=to` rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemapRule {
    /// The rule applies only to the node originally named so (`None`: to every node).
    pub node: Option<String>,
    pub from: String,
    pub to: String,
}

/// One `-p [node:]name:=value`.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamArg {
    pub node: Option<String>,
    pub name: String,
    pub value: ParamValue,
}

/// ROS log severities, from the most verbose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum LogLevel {
    Debug,
    Info,
    Warn,
    Error,
    Fatal,
}

impl LogLevel {
    fn parse(s: &str) -> Option<LogLevel> {
        match s.to_ascii_lowercase().as_str() {
            "debug" => Some(LogLevel::Debug),
            "info" => Some(LogLevel::Info),
            "warn" | "warning" => Some(LogLevel::Warn),
            "error" => Some(LogLevel::Error),
            "fatal" => Some(LogLevel::Fatal),
            _ => None,
        }
    }

    /// The tracing level that shows this severity and above (fatal is error for tracing).
    pub fn as_tracing_filter(self) -> &'static str {
        match self {
            LogLevel::Debug => "debug",
            LogLevel::Info => "info",
            LogLevel::Warn => "warn",
            LogLevel::Error | LogLevel::Fatal => "error",
        }
    }
}

/// Everything the `--ros-args` blocks of one command line say, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct RosArgs {
    pub remaps: Vec<RemapRule>,
    pub params: Vec<ParamArg>,
    pub params_files: Vec<PathBuf>,
    /// `--log-level level` (the last one wins).
    pub log_level: Option<LogLevel>,
    /// `--log-level logger:=level`, in order.
    pub logger_levels: Vec<(String, LogLevel)>,
    pub rosout_logs: bool,
}

impl Default for RosArgs {
    fn default() -> Self {
        RosArgs {
            remaps: Vec::new(),
            params: Vec::new(),
            params_files: Vec::new(),
            log_level: None,
            logger_levels: Vec::new(),
            rosout_logs: true,
        }
    }
}

/// Splits a command line (without the program name) into the program's own arguments
/// and the parsed `--ros-args` blocks.
pub fn split_ros_args<I, S>(args: I) -> Result<(Vec<String>, RosArgs), RosArgsError>
where
    I: IntoIterator<Item = S>,
    S: Into<String>,
{
    let mut own = Vec::new();
    let mut ros = RosArgs::default();
    let mut args = args.into_iter().map(Into::into);
    while let Some(arg) = args.next() {
        if arg != "--ros-args" {
            own.push(arg);
            continue;
        }
        while let Some(arg) = args.next() {
            let mut value = |flag: &str| {
                args.next().ok_or_else(|| RosArgsError::MissingValue {
                    flag: flag.to_owned(),
                })
            };
            match arg.as_str() {
                "--" => break,
                "--ros-args" => {}
                "-r" | "--remap" => ros.remaps.push(parse_remap(&value(&arg)?)?),
                "-p" | "--param" => ros.params.push(parse_param(&value(&arg)?)?),
                "--params-file" => ros.params_files.push(PathBuf::from(value(&arg)?)),
                "--log-level" => {
                    let v = value(&arg)?;
                    parse_log_level(&v, &mut ros)?;
                }
                "--enable-rosout-logs" => ros.rosout_logs = true,
                "--disable-rosout-logs" => ros.rosout_logs = false,
                _ => return Err(RosArgsError::Unknown { arg }),
            }
        }
    }
    Ok((own, ros))
}

/// `[node:]lhs:=rhs` -> (node, lhs, rhs). The node prefix is the part before a single
/// `:` that precedes `:=`.
fn split_rule<'a>(
    flag: &'static str,
    rule: &'a str,
) -> Result<(Option<&'a str>, &'a str, &'a str), RosArgsError> {
    let bad = |problem: &str| RosArgsError::BadRule {
        flag,
        value: rule.to_owned(),
        problem: problem.to_owned(),
    };
    let (lhs, rhs) = rule
        .split_once(":=")
        .ok_or_else(|| bad("expected `name:=value`"))?;
    let (node, lhs) = match lhs.split_once(':') {
        Some((node, lhs)) => (Some(node), lhs),
        None => (None, lhs),
    };
    if lhs.is_empty() {
        return Err(bad("the name before `:=` is empty"));
    }
    if node.is_some_and(|n| n.is_empty() || n.contains('/')) {
        return Err(bad("a node prefix is a node's base name, like `sim:`"));
    }
    Ok((node, lhs, rhs))
}

fn parse_remap(rule: &str) -> Result<RemapRule, RosArgsError> {
    let (node, from, to) = split_rule("-r", rule)?;
    if to.is_empty() {
        return Err(RosArgsError::BadRule {
            flag: "-r",
            value: rule.to_owned(),
            problem: "the new name after `:=` is empty".to_owned(),
        });
    }
    Ok(RemapRule {
        node: node.map(str::to_owned),
        from: from.to_owned(),
        to: to.to_owned(),
    })
}

fn parse_param(rule: &str) -> Result<ParamArg, RosArgsError> {
    let (node, name, text) = split_rule("-p", rule)?;
    let value = ParamValue::from_yaml_str(text).map_err(|problem| RosArgsError::BadRule {
        flag: "-p",
        value: rule.to_owned(),
        problem,
    })?;
    Ok(ParamArg {
        node: node.map(str::to_owned),
        name: name.to_owned(),
        value,
    })
}

fn parse_log_level(v: &str, ros: &mut RosArgs) -> Result<(), RosArgsError> {
    let bad = || RosArgsError::BadRule {
        flag: "--log-level",
        value: v.to_owned(),
        problem: "expected debug, info, warn, error or fatal, optionally as `logger:=level`"
            .to_owned(),
    };
    match v.split_once(":=") {
        Some((logger, level)) if !logger.is_empty() => {
            let level = LogLevel::parse(level).ok_or_else(bad)?;
            ros.logger_levels.push((logger.to_owned(), level));
        }
        Some(_) => return Err(bad()),
        None => ros.log_level = Some(LogLevel::parse(v).ok_or_else(bad)?),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn split(line: &str) -> Result<(Vec<String>, RosArgs), RosArgsError> {
        split_ros_args(line.split_whitespace())
    }

    #[test]
    fn separates_own_args_from_ros_blocks() {
        let (own, ros) = split(
            "sim --env Hopper --ros-args -r __ns:=/w0 -p seed:=3 -- --steps 10 \
             --ros-args --params-file a.yaml --log-level debug",
        )
        .unwrap();
        assert_eq!(own, ["sim", "--env", "Hopper", "--steps", "10"]);
        assert_eq!(
            ros.remaps,
            [RemapRule {
                node: None,
                from: "__ns".into(),
                to: "/w0".into()
            }]
        );
        assert_eq!(ros.params[0].name, "seed");
        assert_eq!(ros.params[0].value, ParamValue::Integer(3));
        assert_eq!(ros.params_files, [PathBuf::from("a.yaml")]);
        assert_eq!(ros.log_level, Some(LogLevel::Debug));
    }

    #[test]
    fn no_block_leaves_everything_to_the_program() {
        let (own, ros) = split("envs --json").unwrap();
        assert_eq!(own, ["envs", "--json"]);
        assert_eq!(ros, RosArgs::default());
    }

    #[test]
    fn long_forms_node_prefixes_and_yaml_values() {
        let (_, ros) = split(
            "--ros-args --remap sim:step:=/w1/step --param sim:rate:=1.0 -p env:=Walker2d \
             -p flag:=true -p xs:=[1,2] -p name:='3' --log-level rustdds:=WARN \
             --disable-rosout-logs",
        )
        .unwrap();
        assert_eq!(ros.remaps[0].node.as_deref(), Some("sim"));
        assert_eq!(ros.remaps[0].from, "step");
        assert_eq!(ros.remaps[0].to, "/w1/step");
        assert_eq!(ros.params[0].node.as_deref(), Some("sim"));
        assert_eq!(ros.params[0].value, ParamValue::Double(1.0));
        assert_eq!(ros.params[1].value, ParamValue::String("Walker2d".into()));
        assert_eq!(ros.params[2].value, ParamValue::Bool(true));
        assert_eq!(ros.params[3].value, ParamValue::IntegerArray(vec![1, 2]));
        assert_eq!(ros.params[4].value, ParamValue::String("3".into()));
        assert_eq!(ros.logger_levels, [("rustdds".to_owned(), LogLevel::Warn)]);
        assert_eq!(ros.log_level, None);
        assert!(!ros.rosout_logs);
    }

    #[test]
    fn errors_say_what_was_wrong() {
        let err = split("--ros-args --remapp a:=b").unwrap_err();
        assert_eq!(
            err,
            RosArgsError::Unknown {
                arg: "--remapp".into()
            }
        );
        assert!(err.to_string().contains("--remapp"));

        let err = split("--ros-args -p").unwrap_err();
        assert!(matches!(err, RosArgsError::MissingValue { .. }), "{err}");

        for bad in [
            "--ros-args -r foo",
            "--ros-args -r :=x",
            "--ros-args -r a:=",
            "--ros-args -p seed=3",
            "--ros-args -p seed:=[1,",
            "--ros-args -p seed:=",
            "--ros-args --log-level loud",
            "--ros-args --log-level :=info",
        ] {
            let err = split(bad).unwrap_err();
            assert!(matches!(err, RosArgsError::BadRule { .. }), "{bad}: {err}");
        }
    }
}
