//! Node parameters: declarations with defaults, ROS 2 parameter files, `-p` overrides,
//! and the typed values a node reads at start-up.
//!
//! A parameter file has the form `ros2 param dump` writes and `--params-file` reads:
//!
//! ```yaml
//! /**:                       # every node (wildcards: `*` one token, `**` any number)
//!   ros__parameters:
//!     use_sim_time: true
//! /w0/sim:                   # the node `sim` in namespace `/w0`
//!   ros__parameters:
//!     env: Hopper
//!     policy: {noise: 0.1}   # a nested map is the parameter `policy.noise`
//! w1:                        # namespaces may also nest
//!   sim:
//!     ros__parameters: {seed: 2}
//! ```
//!
//! A key without a leading `/` is absolute all the same (`sim` is `/sim`), as in rcl.
//! Values apply in order: the declared default, then each file in command-line order
//! (entries in file order), then the program's own flags, then `-p`. A value must have
//! the declared type; an integer is accepted for a double. An unknown key in an entry
//! that names the node (its last token is the node's name: `sim`, `/w0/sim`, `/**/sim`),
//! or in a `-p` without a node prefix, is an error; an entry for any node (`/**`,
//! `/w0/*`) may carry parameters of other nodes and their unknown keys are skipped.

use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};

use serde_yaml_ng::Value;

use crate::ros_args::RosArgs;

/// A parameter value, with the types ROS 2 parameters have.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    Bool(bool),
    Integer(i64),
    Double(f64),
    String(String),
    BoolArray(Vec<bool>),
    IntegerArray(Vec<i64>),
    DoubleArray(Vec<f64>),
    StringArray(Vec<String>),
}

/// The type of a [`ParamValue`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    Bool,
    Integer,
    Double,
    String,
    BoolArray,
    IntegerArray,
    DoubleArray,
    StringArray,
}

impl fmt::Display for ParamType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ParamType::Bool => "a bool",
            ParamType::Integer => "an integer",
            ParamType::Double => "a double",
            ParamType::String => "a string",
            ParamType::BoolArray => "a bool array",
            ParamType::IntegerArray => "an integer array",
            ParamType::DoubleArray => "a double array",
            ParamType::StringArray => "a string array",
        })
    }
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fn list<T: fmt::Debug>(f: &mut fmt::Formatter<'_>, xs: &[T]) -> fmt::Result {
            write!(f, "{xs:?}")
        }
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Double(x) => write!(f, "{x:?}"),
            ParamValue::String(s) => write!(f, "{s:?}"),
            ParamValue::BoolArray(xs) => list(f, xs),
            ParamValue::IntegerArray(xs) => list(f, xs),
            ParamValue::DoubleArray(xs) => list(f, xs),
            ParamValue::StringArray(xs) => list(f, xs),
        }
    }
}

impl ParamValue {
    pub fn param_type(&self) -> ParamType {
        match self {
            ParamValue::Bool(_) => ParamType::Bool,
            ParamValue::Integer(_) => ParamType::Integer,
            ParamValue::Double(_) => ParamType::Double,
            ParamValue::String(_) => ParamType::String,
            ParamValue::BoolArray(_) => ParamType::BoolArray,
            ParamValue::IntegerArray(_) => ParamType::IntegerArray,
            ParamValue::DoubleArray(_) => ParamType::DoubleArray,
            ParamValue::StringArray(_) => ParamType::StringArray,
        }
    }

    /// A YAML scalar or list of scalars, typed the YAML way (`-p seed:=3`).
    pub fn from_yaml_str(text: &str) -> Result<ParamValue, String> {
        let value: Value =
            serde_yaml_ng::from_str(text).map_err(|e| format!("not a YAML value: {e}"))?;
        ParamValue::from_yaml(&value)
    }

    /// Converts a YAML scalar, or a sequence of scalars of one type (integers and
    /// doubles mixed make a double array).
    pub fn from_yaml(value: &Value) -> Result<ParamValue, String> {
        if let Value::Sequence(items) = value {
            let scalars = items
                .iter()
                .map(scalar)
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| format!("in a list: {e}"))?;
            return array(scalars);
        }
        scalar(value)
    }

    /// The same value as ros2-client declares it.
    /// A value set over the parameter services; `None` for types liayn never declares
    /// (byte arrays, not set).
    pub fn from_ros2(value: &ros2_client::ParameterValue) -> Option<ParamValue> {
        use ros2_client::ParameterValue as P;
        Some(match value.clone() {
            P::Boolean(b) => ParamValue::Bool(b),
            P::Integer(i) => ParamValue::Integer(i),
            P::Double(x) => ParamValue::Double(x),
            P::String(s) => ParamValue::String(s),
            P::BooleanArray(v) => ParamValue::BoolArray(v),
            P::IntegerArray(v) => ParamValue::IntegerArray(v),
            P::DoubleArray(v) => ParamValue::DoubleArray(v),
            P::StringArray(v) => ParamValue::StringArray(v),
            _ => return None,
        })
    }

    pub fn to_ros2(&self) -> ros2_client::ParameterValue {
        use ros2_client::ParameterValue as P;
        match self.clone() {
            ParamValue::Bool(b) => P::Boolean(b),
            ParamValue::Integer(i) => P::Integer(i),
            ParamValue::Double(x) => P::Double(x),
            ParamValue::String(s) => P::String(s),
            ParamValue::BoolArray(v) => P::BooleanArray(v),
            ParamValue::IntegerArray(v) => P::IntegerArray(v),
            ParamValue::DoubleArray(v) => P::DoubleArray(v),
            ParamValue::StringArray(v) => P::StringArray(v),
        }
    }

    /// `self` as a value of type `ty`: the same type, or an integer (array) read as a
    /// double (array).
    fn coerce(self, ty: ParamType) -> Option<ParamValue> {
        match (self, ty) {
            (v, ty) if v.param_type() == ty => Some(v),
            (ParamValue::Integer(i), ParamType::Double) => Some(ParamValue::Double(i as f64)),
            (ParamValue::IntegerArray(v), ParamType::DoubleArray) => Some(ParamValue::DoubleArray(
                v.into_iter().map(|i| i as f64).collect(),
            )),
            // An empty YAML list has no element type; it fits any array.
            (ParamValue::StringArray(v), ParamType::BoolArray) if v.is_empty() => {
                Some(ParamValue::BoolArray(Vec::new()))
            }
            (ParamValue::StringArray(v), ParamType::IntegerArray) if v.is_empty() => {
                Some(ParamValue::IntegerArray(Vec::new()))
            }
            (ParamValue::StringArray(v), ParamType::DoubleArray) if v.is_empty() => {
                Some(ParamValue::DoubleArray(Vec::new()))
            }
            _ => None,
        }
    }
}

fn scalar(value: &Value) -> Result<ParamValue, String> {
    match value {
        Value::Bool(b) => Ok(ParamValue::Bool(*b)),
        Value::Number(n) => match n.as_i64() {
            Some(i) => Ok(ParamValue::Integer(i)),
            None => n
                .as_f64()
                .map(ParamValue::Double)
                .ok_or_else(|| format!("{n} is out of range")),
        },
        Value::String(s) => Ok(ParamValue::String(s.clone())),
        Value::Null => Err("no value (null)".to_owned()),
        Value::Sequence(_) => Err("a list inside a list".to_owned()),
        Value::Mapping(_) => Err("a map is not a parameter value".to_owned()),
        Value::Tagged(t) => Err(format!("tagged value `{}` is not a parameter value", t.tag)),
    }
}

fn array(items: Vec<ParamValue>) -> Result<ParamValue, String> {
    let all = |ty: ParamType| items.iter().all(|v| v.param_type() == ty);
    if items.is_empty() || all(ParamType::String) {
        return Ok(ParamValue::StringArray(
            items
                .into_iter()
                .filter_map(|v| match v {
                    ParamValue::String(s) => Some(s),
                    _ => None,
                })
                .collect(),
        ));
    }
    if all(ParamType::Bool) {
        let v = items.iter().filter_map(|v| match v {
            ParamValue::Bool(b) => Some(*b),
            _ => None,
        });
        return Ok(ParamValue::BoolArray(v.collect()));
    }
    if all(ParamType::Integer) {
        let v = items.iter().filter_map(|v| match v {
            ParamValue::Integer(i) => Some(*i),
            _ => None,
        });
        return Ok(ParamValue::IntegerArray(v.collect()));
    }
    let numbers: Option<Vec<f64>> = items
        .iter()
        .map(|v| match v {
            ParamValue::Integer(i) => Some(*i as f64),
            ParamValue::Double(x) => Some(*x),
            _ => None,
        })
        .collect();
    numbers
        .map(ParamValue::DoubleArray)
        .ok_or_else(|| "the items of a list must all have one type".to_owned())
}

/// Checks a new value of a live parameter (its type is already the declared one): the
/// reason it is refused, or `Ok`.
pub type LiveCheck = fn(&ParamValue) -> Result<(), String>;

/// One parameter a node declares.
#[derive(Debug, Clone)]
pub struct ParamDecl {
    pub name: &'static str,
    /// The default, which also fixes the parameter's type.
    pub default: ParamValue,
    /// One line: what it does, its unit or choices.
    pub doc: &'static str,
    /// Settable while the node runs (`ros2 param set`), with this check; `None`: fixed
    /// once the node started.
    pub live: Option<LiveCheck>,
}

impl ParamDecl {
    pub fn new(name: &'static str, default: ParamValue, doc: &'static str) -> ParamDecl {
        ParamDecl {
            name,
            default,
            doc,
            live: None,
        }
    }

    /// The parameter may be set while the node runs, to values `check` accepts; the node
    /// applies a change at a point of its loop it defines (and logs it).
    pub fn live(mut self, check: LiveCheck) -> ParamDecl {
        self.live = Some(check);
        self
    }
}

/// Checks for [`ParamDecl::live`].
pub mod live {
    use super::ParamValue;

    /// Any value of the declared type.
    pub fn any(_: &ParamValue) -> Result<(), String> {
        Ok(())
    }

    /// An integer of at least 1.
    pub fn at_least_one(v: &ParamValue) -> Result<(), String> {
        match v {
            ParamValue::Integer(i) if *i >= 1 => Ok(()),
            _ => Err("must be at least 1".into()),
        }
    }

    /// An integer of at least 0.
    pub fn non_negative_integer(v: &ParamValue) -> Result<(), String> {
        match v {
            ParamValue::Integer(i) if *i >= 0 => Ok(()),
            _ => Err("must be at least 0".into()),
        }
    }

    /// A finite double of at least 0.
    pub fn non_negative(v: &ParamValue) -> Result<(), String> {
        match v {
            ParamValue::Double(x) if x.is_finite() && *x >= 0.0 => Ok(()),
            _ => Err("must be a finite number >= 0".into()),
        }
    }
}

/// Parameters every node has.
pub fn common_decls() -> Vec<ParamDecl> {
    vec![ParamDecl::new(
        "use_sim_time",
        ParamValue::Bool(false),
        "take the node's time from /clock instead of the system clock",
    )]
}

/// Where a parameter's value came from, for error messages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    Default,
    File(PathBuf),
    /// The program's own command-line flag, e.g. `--seed`.
    Flag(String),
    /// `-p` on the command line.
    CommandLine,
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Default => f.write_str("the default"),
            Source::File(p) => write!(f, "params file {}", p.display()),
            Source::Flag(flag) => write!(f, "command-line flag {flag}"),
            Source::CommandLine => f.write_str("command line -p"),
        }
    }
}

/// A parameter file or value that cannot be used. Each says the key and where it was.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("params file {}: {problem}", file.display())]
    File { file: PathBuf, problem: String },
    #[error("{from}: unknown parameter `{key}` for node {node} (its parameters: {known})")]
    Unknown {
        key: String,
        node: String,
        from: Source,
        known: String,
    },
    #[error("{from}: parameter `{key}` of node {node} must be {expected}, got {got}")]
    WrongType {
        key: String,
        node: String,
        from: Source,
        expected: ParamType,
        got: String,
    },
    #[error("{from}: parameter `{key}` of node {node}: {problem} (got {value})")]
    Invalid {
        key: String,
        node: String,
        from: Source,
        value: String,
        problem: String,
    },
    #[error("parameter `{key}` is set both by {first} and by {second}")]
    Conflict {
        key: String,
        first: Source,
        second: Source,
    },
}

/// One `ros__parameters` block of a file: the node pattern and its flattened values.
#[derive(Debug, Clone, PartialEq)]
pub struct FileEntry {
    /// `/`-separated pattern, e.g. `/w0/sim` or `/**`.
    pub node_pattern: String,
    pub values: Vec<(String, Result<ParamValue, String>)>,
}

/// Reads a ROS 2 parameter file.
pub fn read_params_file(path: &Path) -> Result<Vec<FileEntry>, ParamError> {
    let text = std::fs::read_to_string(path).map_err(|e| ParamError::File {
        file: path.to_owned(),
        problem: format!("cannot read it: {e}"),
    })?;
    parse_params_yaml(&text).map_err(|problem| ParamError::File {
        file: path.to_owned(),
        problem,
    })
}

/// Parses the text of a ROS 2 parameter file.
///
/// Values that are not parameter values are kept as errors, so only a node that reads
/// them fails (a wildcard entry may hold keys meant for other nodes).
pub fn parse_params_yaml(text: &str) -> Result<Vec<FileEntry>, String> {
    let root: Value = serde_yaml_ng::from_str(text).map_err(|e| format!("not YAML: {e}"))?;
    let Value::Mapping(map) = root else {
        return Err("the top level must be a map of node names".to_owned());
    };
    let mut entries = Vec::new();
    walk_nodes(&map, &mut Vec::new(), &mut entries)?;
    if entries.is_empty() {
        return Err("no `ros__parameters` block in it".to_owned());
    }
    Ok(entries)
}

fn key_str(key: &Value, at: &str) -> Result<String, String> {
    match key {
        Value::String(s) => Ok(s.clone()),
        Value::Number(n) => Ok(n.to_string()),
        Value::Bool(b) => Ok(b.to_string()),
        other => Err(format!("at `{at}`: key {other:?} is not a name")),
    }
}

fn walk_nodes(
    map: &serde_yaml_ng::Mapping,
    path: &mut Vec<String>,
    entries: &mut Vec<FileEntry>,
) -> Result<(), String> {
    for (key, value) in map {
        let at = format!("/{}", path.join("/"));
        let key = key_str(key, &at)?;
        if key == "ros__parameters" {
            if path.is_empty() {
                return Err("`ros__parameters` must be under a node name".to_owned());
            }
            let Value::Mapping(params) = value else {
                return Err(format!("`{at}.ros__parameters` must be a map"));
            };
            let mut values = Vec::new();
            flatten_params(params, "", &mut values, &at)?;
            entries.push(FileEntry {
                node_pattern: at,
                values,
            });
            continue;
        }
        let tokens: Vec<String> = key
            .split('/')
            .filter(|t| !t.is_empty())
            .map(str::to_owned)
            .collect();
        if tokens.is_empty() {
            return Err(format!("at `{at}`: `{key}` is not a node name"));
        }
        let Value::Mapping(inner) = value else {
            return Err(format!(
                "`{key}` under `{at}` must be a map (a namespace, a node, or `ros__parameters`)"
            ));
        };
        let depth = path.len();
        path.extend(tokens);
        walk_nodes(inner, path, entries)?;
        path.truncate(depth);
    }
    Ok(())
}

fn flatten_params(
    map: &serde_yaml_ng::Mapping,
    prefix: &str,
    out: &mut Vec<(String, Result<ParamValue, String>)>,
    at: &str,
) -> Result<(), String> {
    for (key, value) in map {
        let key = key_str(key, at)?;
        let name = if prefix.is_empty() {
            key
        } else {
            format!("{prefix}.{key}")
        };
        match value {
            Value::Mapping(inner) => flatten_params(inner, &name, out, at)?,
            other => out.push((name, ParamValue::from_yaml(other))),
        }
    }
    Ok(())
}

/// Whether the node `fqn` (`/ns/name`) matches `pattern` (`*`: one token, `**`: any
/// number of tokens).
pub fn node_matches(pattern: &str, fqn: &str) -> bool {
    fn tokens(s: &str) -> Vec<&str> {
        s.split('/').filter(|t| !t.is_empty()).collect()
    }
    fn go(p: &[&str], n: &[&str]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some((&"**", rest)) => (0..=n.len()).any(|skip| go(rest, &n[skip..])),
            Some((&tok, rest)) => n
                .split_first()
                .is_some_and(|(first, n_rest)| (tok == "*" || tok == *first) && go(rest, n_rest)),
        }
    }
    go(&tokens(pattern), &tokens(fqn))
}

/// The parameters of one node, resolved: every declared parameter has a value.
#[derive(Debug, Clone)]
pub struct Params {
    node: String,
    values: BTreeMap<&'static str, (ParamValue, Source)>,
    decls: Vec<ParamDecl>,
}

impl Params {
    /// Resolves the parameters `decls` of node `fqn` (`/ns/name`, with `base_name` the
    /// name a `-p node:` prefix refers to) from `ros`'s files and `-p`s and from the
    /// program's own `flags` (each with the flag's spelling).
    pub fn resolve(
        fqn: &str,
        base_name: &str,
        decls: Vec<ParamDecl>,
        ros: &RosArgs,
        flags: &[(&'static str, &str, ParamValue)],
    ) -> Result<Params, ParamError> {
        let mut params = Params {
            node: fqn.to_owned(),
            values: decls
                .iter()
                .map(|d| (d.name, (d.default.clone(), Source::Default)))
                .collect(),
            decls,
        };
        for file in &ros.params_files {
            for entry in read_params_file(file)? {
                if !node_matches(&entry.node_pattern, fqn) {
                    continue;
                }
                // An entry names this node when its last token is the node's name (`sim`,
                // `/w0/sim`, `/**/sim`): its keys are all meant for it, so an unknown one is
                // a typo. Only an entry for any node (`/**`, `/w0/*`) may carry other nodes' keys.
                let exact = entry.node_pattern.rsplit('/').next().is_some_and(|last| !last.contains('*'));
                for (key, value) in entry.values {
                    let source = Source::File(file.clone());
                    if !exact && params.decl(&key).is_none() {
                        tracing::debug!("{source}: `{key}` is not a parameter of {fqn}; skipped");
                        continue;
                    }
                    let value = value.map_err(|problem| ParamError::File {
                        file: file.clone(),
                        problem: format!("parameter `{key}` of {}: {problem}", entry.node_pattern),
                    })?;
                    params.set(&key, value, source)?;
                }
            }
        }
        for (key, flag, value) in flags {
            params.set(key, value.clone(), Source::Flag((*flag).to_owned()))?;
        }
        for p in &ros.params {
            if p.node.as_deref().is_some_and(|n| n != base_name) {
                continue;
            }
            if let Some((_, source @ Source::Flag(_))) = params.values.get(p.name.as_str()) {
                return Err(ParamError::Conflict {
                    key: p.name.clone(),
                    first: source.clone(),
                    second: Source::CommandLine,
                });
            }
            params.set(&p.name, p.value.clone(), Source::CommandLine)?;
        }
        Ok(params)
    }

    fn decl(&self, key: &str) -> Option<&ParamDecl> {
        self.decls.iter().find(|d| d.name == key)
    }

    fn set(&mut self, key: &str, value: ParamValue, source: Source) -> Result<(), ParamError> {
        let Some(decl) = self.decl(key) else {
            return Err(ParamError::Unknown {
                key: key.to_owned(),
                node: self.node.clone(),
                from: source,
                known: self
                    .decls
                    .iter()
                    .map(|d| d.name)
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        };
        let expected = decl.default.param_type();
        let name = decl.name;
        let got = format!("{} {value}", value.param_type());
        let value = value
            .coerce(expected)
            .ok_or_else(|| ParamError::WrongType {
                key: key.to_owned(),
                node: self.node.clone(),
                from: source.clone(),
                expected,
                got,
            })?;
        self.values.insert(name, (value, source));
        Ok(())
    }

    /// The fully qualified name of the node these are for.
    pub fn node(&self) -> &str {
        &self.node
    }

    fn value(&self, key: &str) -> &ParamValue {
        match self.values.get(key) {
            Some((v, _)) => v,
            // A node reading a parameter it did not declare is a bug in that node.
            None => panic!("parameter `{key}` is not declared by {}", self.node),
        }
    }

    // The typed getters panic when a node reads a parameter it did not declare, or as
    // another type than declared: a bug in that node, which its first start shows (and
    // each node's unit test resolves its declarations), never a user's input error.

    pub fn get_bool(&self, key: &str) -> bool {
        match self.value(key) {
            ParamValue::Bool(b) => *b,
            other => panic!("parameter `{key}` is declared as {}", other.param_type()),
        }
    }

    pub fn get_i64(&self, key: &str) -> i64 {
        match self.value(key) {
            ParamValue::Integer(i) => *i,
            other => panic!("parameter `{key}` is declared as {}", other.param_type()),
        }
    }

    pub fn get_f64(&self, key: &str) -> f64 {
        match self.value(key) {
            ParamValue::Double(x) => *x,
            other => panic!("parameter `{key}` is declared as {}", other.param_type()),
        }
    }

    pub fn get_str(&self, key: &str) -> &str {
        match self.value(key) {
            ParamValue::String(s) => s,
            other => panic!("parameter `{key}` is declared as {}", other.param_type()),
        }
    }

    pub fn get_doubles(&self, key: &str) -> &[f64] {
        match self.value(key) {
            ParamValue::DoubleArray(v) => v,
            other => panic!("parameter `{key}` is declared as {}", other.param_type()),
        }
    }

    pub fn get_strings(&self, key: &str) -> &[String] {
        match self.value(key) {
            ParamValue::StringArray(v) => v,
            other => panic!("parameter `{key}` is declared as {}", other.param_type()),
        }
    }

    /// An error for parameter `key`'s value, saying where the value came from.
    pub fn invalid(&self, key: &str, problem: impl Into<String>) -> ParamError {
        let (value, source) = self
            .values
            .get(key)
            .cloned()
            .unwrap_or((ParamValue::String(String::new()), Source::Default));
        ParamError::Invalid {
            key: key.to_owned(),
            node: self.node.clone(),
            from: source,
            value: value.to_string(),
            problem: problem.into(),
        }
    }

    /// A double parameter that must be finite and >= 0 (seconds, rates, tolerances).
    pub fn get_non_negative(&self, key: &str) -> Result<f64, ParamError> {
        let x = self.get_f64(key);
        if x.is_finite() && x >= 0.0 {
            Ok(x)
        } else {
            Err(self.invalid(key, "must be a finite number >= 0"))
        }
    }

    /// A non-negative integer parameter as `u64`.
    pub fn get_u64(&self, key: &str) -> Result<u64, ParamError> {
        u64::try_from(self.get_i64(key)).map_err(|_| self.invalid(key, "must be >= 0"))
    }

    /// The parameters settable while the node runs, with their checks.
    pub fn live(&self) -> BTreeMap<&'static str, LiveCheck> {
        self.decls
            .iter()
            .filter_map(|d| d.live.map(|check| (d.name, check)))
            .collect()
    }

    /// Every parameter with its value, in name order (to declare them to ROS).
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &ParamValue)> {
        self.values.iter().map(|(k, (v, _))| (*k, v))
    }

    /// The parameters given a value (by a params file, `-p` or a flag), not left at their
    /// defaults, with where each came from.
    pub fn given(&self) -> impl Iterator<Item = (&'static str, &ParamValue, &Source)> {
        self.values
            .iter()
            .filter(|(_, (_, source))| !matches!(source, Source::Default))
            .map(|(k, (v, source))| (*k, v, source))
    }

    /// The declarations, for `--help`-like listings.
    pub fn decls(&self) -> &[ParamDecl] {
        &self.decls
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros_args::split_ros_args;

    fn decls() -> Vec<ParamDecl> {
        let mut d = common_decls();
        d.extend([
            ParamDecl::new("env", ParamValue::String("Hopper".into()), "env"),
            ParamDecl::new("seed", ParamValue::Integer(0), "seed"),
            ParamDecl::new("rate", ParamValue::Double(0.0), "rate"),
            ParamDecl::new("gains", ParamValue::DoubleArray(vec![]), "gains"),
            ParamDecl::new("noise.sigma", ParamValue::Double(0.1), "nested"),
        ]);
        d
    }

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    fn tmpdir(tag: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("liayn_params_{tag}_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn ros_args(files: &[&Path], extra: &str) -> RosArgs {
        let mut line = vec!["--ros-args".to_owned()];
        for f in files {
            line.push("--params-file".into());
            line.push(f.display().to_string());
        }
        line.extend(extra.split_whitespace().map(str::to_owned));
        split_ros_args(line).unwrap().1
    }

    #[test]
    fn yaml_values_have_ros_types() {
        let v = |s| ParamValue::from_yaml_str(s).unwrap();
        assert_eq!(v("3"), ParamValue::Integer(3));
        assert_eq!(v("3.0"), ParamValue::Double(3.0));
        assert_eq!(v("-1e-3"), ParamValue::Double(-1e-3));
        assert_eq!(v("true"), ParamValue::Bool(true));
        assert_eq!(v("Hopper"), ParamValue::String("Hopper".into()));
        assert_eq!(v("'7'"), ParamValue::String("7".into()));
        assert_eq!(v("[1, 2.5]"), ParamValue::DoubleArray(vec![1.0, 2.5]));
        assert_eq!(
            v("[a, b]"),
            ParamValue::StringArray(vec!["a".into(), "b".into()])
        );
        assert_eq!(v("[true]"), ParamValue::BoolArray(vec![true]));
        for bad in ["", "~", "{a: 1}", "[1, a]", "[[1]]"] {
            assert!(ParamValue::from_yaml_str(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn wildcards_match_tokens() {
        assert!(node_matches("/**", "/sim"));
        assert!(node_matches("/**", "/w0/sim"));
        assert!(node_matches("/**/sim", "/sim"));
        assert!(node_matches("/**/sim", "/a/b/sim"));
        assert!(node_matches("/*/sim", "/w0/sim"));
        assert!(!node_matches("/*/sim", "/sim"));
        assert!(node_matches("sim", "/sim"));
        assert!(!node_matches("sim", "/w0/sim"));
        assert!(!node_matches("/w0/sim", "/w1/sim"));
    }

    #[test]
    fn files_in_ros2_form_resolve_in_order() {
        let dir = tmpdir("good");
        let a = write(
            &dir,
            "a.yaml",
            "/**:\n  ros__parameters:\n    use_sim_time: true\n    other_nodes_key: 1\n\
             /w0/sim:\n  ros__parameters:\n    seed: 3\n    rate: 2\n    gains: [1, 2]\n\
             \x20   noise:\n      sigma: 0.5\n\
             w1:\n  sim:\n    ros__parameters:\n      seed: 9\n",
        );
        let b = write(
            &dir,
            "b.yaml",
            "/**/sim:\n  ros__parameters:\n    env: Walker2d\n",
        );
        let ros = ros_args(&[&a, &b], "-p sim:seed:=4 -p agent:seed:=5");
        let p = Params::resolve("/w0/sim", "sim", decls(), &ros, &[]).unwrap();
        assert!(p.get_bool("use_sim_time"));
        assert_eq!(p.get_i64("seed"), 4); // -p beats the file, agent: does not apply
        assert_eq!(p.get_f64("rate"), 2.0); // an integer for a double
        assert_eq!(p.get_str("env"), "Walker2d");
        assert_eq!(p.get_f64("noise.sigma"), 0.5);
        assert!(matches!(p.value("gains"), ParamValue::DoubleArray(g) if g == &[1.0, 2.0]));

        let p = Params::resolve("/w1/sim", "sim", decls(), &ros_args(&[&a], ""), &[]).unwrap();
        assert_eq!(p.get_i64("seed"), 9);
        assert_eq!(p.get_f64("rate"), 0.0);
    }

    #[test]
    fn bad_files_name_the_key_and_the_file() {
        let dir = tmpdir("bad");
        let check = |name: &str, text: &str, needles: &[&str]| {
            let f = write(&dir, name, text);
            let err = Params::resolve("/sim", "sim", decls(), &ros_args(&[&f], ""), &[])
                .unwrap_err()
                .to_string();
            for needle in needles.iter().chain([&name]) {
                assert!(err.contains(needle), "`{needle}` missing from: {err}");
            }
        };
        check(
            "unknown.yaml",
            "sim:\n  ros__parameters:\n    sed: 3\n",
            &["`sed`", "unknown"],
        );
        check(
            "type.yaml",
            "sim:\n  ros__parameters:\n    seed: abc\n",
            &["`seed`", "an integer", "\"abc\""],
        );
        check(
            "double.yaml",
            "sim:\n  ros__parameters:\n    rate: fast\n",
            &["`rate`", "a double"],
        );
        check(
            "null.yaml",
            "sim:\n  ros__parameters:\n    seed:\n",
            &["`seed`", "null"],
        );
        check("syntax.yaml", "sim:\n  ros__parameters: [\n", &["not YAML"]);
        check("flat.yaml", "seed: 3\n", &["seed"]);
        check("empty.yaml", "sim: {}\n", &["no `ros__parameters`"]);
        check("list.yaml", "- sim\n", &["top level"]);
        let missing = dir.join("missing.yaml");
        let err =
            Params::resolve("/sim", "sim", decls(), &ros_args(&[&missing], ""), &[]).unwrap_err();
        assert!(err.to_string().contains("missing.yaml"), "{err}");
    }

    #[test]
    fn command_line_values_are_checked_too() {
        let err =
            Params::resolve("/sim", "sim", decls(), &ros_args(&[], "-p sed:=1"), &[]).unwrap_err();
        assert!(
            matches!(&err, ParamError::Unknown { key, from: Source::CommandLine, .. } if key == "sed")
        );
        let err = Params::resolve("/sim", "sim", decls(), &ros_args(&[], "-p seed:=1.5"), &[])
            .unwrap_err();
        assert!(err.to_string().contains("`seed`"), "{err}");
        assert!(err.to_string().contains("command line"), "{err}");
    }

    #[test]
    fn flags_apply_and_conflict_with_p() {
        let flags = [("seed", "--seed", ParamValue::Integer(7))];
        let p = Params::resolve("/sim", "sim", decls(), &ros_args(&[], ""), &flags).unwrap();
        assert_eq!(p.get_i64("seed"), 7);
        let err = Params::resolve("/sim", "sim", decls(), &ros_args(&[], "-p seed:=1"), &flags)
            .unwrap_err();
        assert!(matches!(err, ParamError::Conflict { .. }), "{err}");
        let p = Params::resolve("/sim", "sim", decls(), &ros_args(&[], ""), &[]).unwrap();
        let err = p.invalid("seed", "must be odd");
        assert!(err.to_string().contains("the default"), "{err}");
    }

    #[test]
    fn an_unknown_key_in_an_entry_naming_the_node_through_a_wildcard_is_an_error() {
        let dir = tmpdir("wild_unknown");
        let f = write(&dir, "w.yaml", "/**/sim:\n  ros__parameters:\n    seed: 3\n    bogus_key: 7\n");
        let e = Params::resolve("/w0/sim", "sim", decls(), &ros_args(&[&f], ""), &[]).unwrap_err();
        assert!(e.to_string().contains("unknown parameter `bogus_key`"), "{e}");
        // An entry for any node still carries other nodes' keys.
        let any = write(&dir, "any.yaml", "/**:\n  ros__parameters:\n    seed: 3\n    bogus_key: 7\n");
        let p = Params::resolve("/w0/sim", "sim", decls(), &ros_args(&[&any], ""), &[]).unwrap();
        assert_eq!(p.get_i64("seed"), 3);
    }
}
