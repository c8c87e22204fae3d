//! The ROS 2 `.msg` language: a parser of the field layout of a definition, and the
//! check that a Rust mirror has the same layout.
//!
//! Only what decides the wire layout is kept: fields in order, with their types.
//! Constants (`uint8 OK=0`) are parsed and reported apart; default values are skipped.
//! `byte` and `char` are read as `uint8`: all three are one octet on the wire (CDR).

use std::fmt;

/// The type of one field, as the `.msg` language spells it.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum RosType {
    /// `bool`, `int8` ... `uint64`, `float32`, `float64`, `string`, `wstring`.
    Primitive(&'static str),
    /// A nested message, by its full name `pkg/msg/Type`.
    Message(String),
    /// `T[]`: an unbounded sequence (a `u32` length, then the elements).
    Sequence(Box<RosType>),
    /// `T[<=N]`: a bounded sequence (same wire form as `T[]`).
    BoundedSequence(Box<RosType>, usize),
    /// `T[N]`: a fixed-size array (the elements only, no length).
    Array(Box<RosType>, usize),
    /// `string<=N`.
    BoundedString(usize),
}

const PRIMITIVES: &[&str] = &[
    "bool", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float32",
    "float64", "string", "wstring",
];

impl RosType {
    /// A primitive by name; `byte` and `char` become `uint8`.
    pub fn primitive(name: &str) -> Option<RosType> {
        let name = match name {
            "byte" | "char" => "uint8",
            other => other,
        };
        PRIMITIVES
            .iter()
            .find(|p| **p == name)
            .map(|p| RosType::Primitive(p))
    }

    /// The full names (`pkg/msg/Type`) of the messages this type refers to.
    pub fn message_name(&self) -> Option<&str> {
        match self {
            RosType::Message(name) => Some(name),
            RosType::Sequence(t) | RosType::BoundedSequence(t, _) | RosType::Array(t, _) => {
                t.message_name()
            }
            RosType::Primitive(_) | RosType::BoundedString(_) => None,
        }
    }
}

impl fmt::Display for RosType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RosType::Primitive(p) => f.write_str(p),
            RosType::Message(full) => f.write_str(&short_name(full)),
            RosType::Sequence(t) => write!(f, "{t}[]"),
            RosType::BoundedSequence(t, n) => write!(f, "{t}[<={n}]"),
            RosType::Array(t, n) => write!(f, "{t}[{n}]"),
            RosType::BoundedString(n) => write!(f, "string<={n}"),
        }
    }
}

/// `pkg/msg/Type` -> `pkg/Type`, the way `.msg` files refer to other messages.
pub fn short_name(full: &str) -> String {
    match full.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => full.to_owned(),
    }
}

/// One field of a message: its name and type, in declaration order.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    pub name: String,
    pub ty: RosType,
}

/// A constant of a message (`uint8 OK=0`); no part of the wire layout.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Constant {
    pub name: String,
    pub ty: RosType,
    pub value: String,
}

/// The parsed layout of one `.msg` definition.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct MsgLayout {
    pub fields: Vec<Field>,
    pub constants: Vec<Constant>,
}

/// A `.msg` text that is not valid, with the 1-based line it was found on.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message_type}, line {line}: {problem}")]
pub struct ParseError {
    pub message_type: String,
    pub line: usize,
    pub problem: String,
}

/// Parses the field layout of the definition of `message_type` (`pkg/msg/Type`).
///
/// A type without a package (`Other`) is resolved in the package of `message_type`, as
/// rosidl does.
pub fn parse_msg(message_type: &str, text: &str) -> Result<MsgLayout, ParseError> {
    parse(message_type, text, false)
}

/// [`parse_msg`], but `byte` stays `Primitive("byte")`: the type hash tells it from
/// `uint8` (`char` is `uint8` there too, as rosidl maps it).
pub fn parse_msg_for_hash(message_type: &str, text: &str) -> Result<MsgLayout, ParseError> {
    parse(message_type, text, true)
}

fn parse(message_type: &str, text: &str, keep_byte: bool) -> Result<MsgLayout, ParseError> {
    let package = message_type.split('/').next().unwrap_or_default();
    let mut layout = MsgLayout::default();
    for (index, raw) in text.lines().enumerate() {
        let err = |problem: String| ParseError {
            message_type: message_type.to_owned(),
            line: index + 1,
            problem,
        };
        let line = strip_comment(raw).trim();
        if line.is_empty() {
            continue;
        }
        let (type_token, rest) = split_token(line);
        let ty = parse_type(type_token, package, keep_byte).map_err(err)?;
        let rest = rest.trim_start();
        if rest.is_empty() {
            return Err(err(format!("`{type_token}` has no field name")));
        }
        if let Some((name, value)) = rest.split_once('=') {
            let name = name.trim();
            check_constant_name(name).map_err(err)?;
            layout.constants.push(Constant {
                name: name.to_owned(),
                ty,
                value: value.trim().to_owned(),
            });
            continue;
        }
        // What follows the name, if anything, is a default value: no part of the layout.
        let (name, _default) = split_token(rest);
        check_field_name(name).map_err(err)?;
        if layout.fields.iter().any(|f| f.name == name) {
            return Err(err(format!("field `{name}` is declared twice")));
        }
        layout.fields.push(Field {
            name: name.to_owned(),
            ty,
        });
    }
    Ok(layout)
}

/// Drops a `#` comment, unless the `#` is inside a quoted string value.
fn strip_comment(line: &str) -> &str {
    let mut quote = None;
    for (i, c) in line.char_indices() {
        match (c, quote) {
            ('"' | '\'', None) => quote = Some(c),
            (c, Some(q)) if c == q => quote = None,
            ('#', None) => return &line[..i],
            _ => {}
        }
    }
    line
}

fn split_token(s: &str) -> (&str, &str) {
    match s.find(char::is_whitespace) {
        Some(i) => (&s[..i], &s[i..]),
        None => (s, ""),
    }
}

fn parse_type(token: &str, package: &str, keep_byte: bool) -> Result<RosType, String> {
    if let Some(open) = token.find('[') {
        let Some(inner) = token[open + 1..].strip_suffix(']') else {
            return Err(format!("`{token}`: unbalanced `[`"));
        };
        let element = parse_type(&token[..open], package, keep_byte)?;
        if inner.is_empty() {
            return Ok(RosType::Sequence(Box::new(element)));
        }
        if let Some(bound) = inner.strip_prefix("<=") {
            return Ok(RosType::BoundedSequence(
                Box::new(element),
                parse_size(bound, token)?,
            ));
        }
        return Ok(RosType::Array(Box::new(element), parse_size(inner, token)?));
    }
    if let Some(bound) = token.strip_prefix("string<=") {
        return Ok(RosType::BoundedString(parse_size(bound, token)?));
    }
    if keep_byte && token == "byte" {
        return Ok(RosType::Primitive("byte"));
    }
    if let Some(p) = RosType::primitive(token) {
        return Ok(p);
    }
    let (pkg, ty) = match token.split('/').collect::<Vec<_>>().as_slice() {
        [ty] => (package, *ty),
        [pkg, ty] | [pkg, "msg", ty] => (*pkg, *ty),
        _ => return Err(format!("`{token}` is not a type")),
    };
    let good_pkg = pkg.starts_with(|c: char| c.is_ascii_lowercase())
        && pkg
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
    let good_ty = ty.starts_with(|c: char| c.is_ascii_uppercase())
        && ty.chars().all(|c| c.is_ascii_alphanumeric());
    if !good_pkg || !good_ty {
        return Err(format!(
            "`{token}` is neither a primitive type nor `pkg/Type`"
        ));
    }
    Ok(RosType::Message(format!("{pkg}/msg/{ty}")))
}

fn parse_size(s: &str, token: &str) -> Result<usize, String> {
    s.parse::<usize>()
        .map_err(|_| format!("`{token}`: `{s}` is not a size"))
}

fn check_field_name(name: &str) -> Result<(), String> {
    let ok = name.starts_with(|c: char| c.is_ascii_lowercase())
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !name.contains("__")
        && !name.ends_with('_');
    if ok {
        Ok(())
    } else {
        Err(format!("`{name}` is not a field name (lower_snake_case)"))
    }
}

fn check_constant_name(name: &str) -> Result<(), String> {
    let ok = name.starts_with(|c: char| c.is_ascii_uppercase())
        && name
            .chars()
            .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_');
    if ok {
        Ok(())
    } else {
        Err(format!(
            "`{name}` is not a constant name (UPPER_SNAKE_CASE)"
        ))
    }
}

/// Where a Rust mirror and its `.msg` definition disagree.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LayoutMismatch {
    #[error("{message_type}: the .msg does not parse: {source}")]
    Parse {
        message_type: String,
        #[source]
        source: ParseError,
    },
    #[error(
        "{message_type}: field {index} is `{msg_field}` in the .msg but `{rust_field}` in Rust"
    )]
    Field {
        message_type: String,
        index: usize,
        msg_field: String,
        rust_field: String,
    },
    #[error("{message_type}: the .msg has {msg_count} fields, the Rust type {rust_count}")]
    Count {
        message_type: String,
        msg_count: usize,
        rust_count: usize,
    },
}

/// Checks that `rust_fields` (from the Rust mirror) are exactly the fields of the `.msg`
/// `text`: same names, same types, same order.
pub fn check_layout(
    message_type: &str,
    text: &str,
    rust_fields: &[Field],
) -> Result<(), LayoutMismatch> {
    let layout = parse_msg(message_type, text).map_err(|source| LayoutMismatch::Parse {
        message_type: message_type.to_owned(),
        source,
    })?;
    for (index, (m, r)) in layout.fields.iter().zip(rust_fields).enumerate() {
        if m != r {
            return Err(LayoutMismatch::Field {
                message_type: message_type.to_owned(),
                index,
                msg_field: format!("{} {}", m.ty, m.name),
                rust_field: format!("{} {}", r.ty, r.name),
            });
        }
    }
    if layout.fields.len() != rust_fields.len() {
        return Err(LayoutMismatch::Count {
            message_type: message_type.to_owned(),
            msg_count: layout.fields.len(),
            rust_count: rust_fields.len(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seq(t: RosType) -> RosType {
        RosType::Sequence(Box::new(t))
    }

    #[test]
    fn parses_fields_constants_defaults_and_comments() {
        let text = "# a header comment\n\
                    uint8 OK=0   # a constant\n\
                    string GREETING=\"a#b\"\n\
                    \n\
                    Header header        # same-package type\n\
                    std_msgs/Header other\n\
                    float64[] xs\n\
                    int32[3] fixed\n\
                    byte[<=8] bounded\n\
                    string<=5 short_name\n\
                    float32 gain 1.5     # with a default\n";
        let layout = parse_msg("pkg/msg/Thing", text).unwrap();
        let names: Vec<_> = layout.fields.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "header",
                "other",
                "xs",
                "fixed",
                "bounded",
                "short_name",
                "gain"
            ]
        );
        assert_eq!(
            layout.fields[0].ty,
            RosType::Message("pkg/msg/Header".into())
        );
        assert_eq!(
            layout.fields[1].ty,
            RosType::Message("std_msgs/msg/Header".into())
        );
        assert_eq!(layout.fields[2].ty, seq(RosType::Primitive("float64")));
        assert_eq!(
            layout.fields[3].ty,
            RosType::Array(Box::new(RosType::Primitive("int32")), 3)
        );
        assert_eq!(
            layout.fields[4].ty,
            RosType::BoundedSequence(Box::new(RosType::Primitive("uint8")), 8)
        );
        assert_eq!(layout.fields[5].ty, RosType::BoundedString(5));
        assert_eq!(layout.constants.len(), 2);
        assert_eq!(layout.constants[1].value, "\"a#b\"");
    }

    #[test]
    fn rejects_bad_lines_with_their_line_number() {
        let err = parse_msg("pkg/msg/T", "float64 x\nfloat65 y\n").unwrap_err();
        assert_eq!(err.line, 2);
        assert!(err.problem.contains("float65"), "{err}");
        assert!(parse_msg("pkg/msg/T", "float64\n").is_err());
        assert!(parse_msg("pkg/msg/T", "float64 BadName\n").is_err());
        assert!(parse_msg("pkg/msg/T", "float64 x\nint8 x\n").is_err());
        assert!(parse_msg("pkg/msg/T", "float64[ x\n").is_err());
    }

    #[test]
    fn layout_check_catches_order_type_and_count() {
        let text = "uint32 a\nfloat64[] b\n";
        let field = |name: &str, ty: RosType| Field {
            name: name.into(),
            ty,
        };
        let good = [
            field("a", RosType::Primitive("uint32")),
            field("b", seq(RosType::Primitive("float64"))),
        ];
        check_layout("p/msg/T", text, &good).unwrap();

        let swapped = [good[1].clone(), good[0].clone()];
        let err = check_layout("p/msg/T", text, &swapped).unwrap_err();
        assert!(
            matches!(err, LayoutMismatch::Field { index: 0, .. }),
            "{err}"
        );

        let wrong_type = [
            good[0].clone(),
            field("b", seq(RosType::Primitive("float32"))),
        ];
        assert!(matches!(
            check_layout("p/msg/T", text, &wrong_type),
            Err(LayoutMismatch::Field { index: 1, .. })
        ));

        let short = [good[0].clone()];
        assert!(matches!(
            check_layout("p/msg/T", text, &short),
            Err(LayoutMismatch::Count {
                msg_count: 2,
                rust_count: 1,
                ..
            })
        ));
    }
}
