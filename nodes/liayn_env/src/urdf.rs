//! A robot's URDF (its `robot_description`), read as MuJoCo needs it: the link tree with
//! each link's inertia and collision and visual geometry, the joints with their frames,
//! axes, limits, dynamics and mimics, and mesh files resolved from `package://` URIs.
//!
//! What URDF leaves to the reader, and what this one does:
//! - A `package://NAME/rest` URI resolves to `DIR/NAME/rest` for the first directory of the
//!   search path ([`PackagePath`]) that has it: the task file's `package_paths`, then
//!   `share/` under each prefix of `AMENT_PREFIX_PATH` (the ROS 2 install layout), then each
//!   directory of `ROS_PACKAGE_PATH`. `file://` URIs and plain paths are taken relative to
//!   the URDF's own folder.
//! - `<gazebo>`, `<transmission>` and `<ros2_control>` elements are not links or joints;
//!   the last two are read by [`crate::ros2_control`].
//! - Every error names the element (with its line), the link or joint, and the file.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use roxmltree::{Document, Node};

/// A pose as URDF writes it: a translation, then fixed-axis roll, pitch, yaw (radians).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    pub xyz: [f64; 3],
    pub rpy: [f64; 3],
}

impl Pose {
    /// The rotation as a unit quaternion (w, x, y, z): `Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn quat(&self) -> [f64; 4] {
        let [r, p, y] = self.rpy.map(|a| a / 2.0);
        let (sr, cr) = r.sin_cos();
        let (sp, cp) = p.sin_cos();
        let (sy, cy) = y.sin_cos();
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    }

    /// The rotation as a 3x3 matrix (rows).
    pub fn rotation(&self) -> [[f64; 3]; 3] {
        let [r, p, y] = self.rpy;
        let (sr, cr) = r.sin_cos();
        let (sp, cp) = p.sin_cos();
        let (sy, cy) = y.sin_cos();
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    }

    pub fn is_identity_rotation(&self) -> bool {
        self.rpy == [0.0; 3]
    }
}

/// A link's mass properties: mass at `origin`, the inertia tensor in that frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Inertial {
    pub origin: Pose,
    pub mass: f64,
    /// ixx, ixy, ixz, iyy, iyz, izz.
    pub inertia: [f64; 6],
}

#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Full side lengths, as URDF writes them.
    Box([f64; 3]),
    /// Along the local z axis, as in MuJoCo.
    Cylinder { radius: f64, length: f64 },
    Sphere(f64),
    /// A mesh file, resolved to a path that exists; `uri` as written.
    Mesh { uri: String, path: PathBuf, scale: [f64; 3] },
}

/// A collision or visual element of a link.
#[derive(Debug, Clone, PartialEq)]
pub struct Geometry {
    pub origin: Pose,
    pub shape: Shape,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    pub inertial: Option<Inertial>,
    pub collisions: Vec<Geometry>,
    pub visuals: Vec<Geometry>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    Revolute,
    Continuous,
    Prismatic,
    Fixed,
    Floating,
    Planar,
}

impl JointKind {
    pub fn as_str(self) -> &'static str {
        match self {
            JointKind::Revolute => "revolute",
            JointKind::Continuous => "continuous",
            JointKind::Prismatic => "prismatic",
            JointKind::Fixed => "fixed",
            JointKind::Floating => "floating",
            JointKind::Planar => "planar",
        }
    }

    /// One degree of freedom: what a JointState and an actuator address.
    pub fn is_movable(self) -> bool {
        matches!(self, JointKind::Revolute | JointKind::Continuous | JointKind::Prismatic)
    }
}

/// `<limit>`: position bounds (revolute, prismatic), effort and velocity bounds.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Limit {
    pub lower: f64,
    pub upper: f64,
    pub effort: f64,
    pub velocity: f64,
}

/// `<mimic>`: this joint's position is `multiplier × joint + offset`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mimic {
    pub joint: String,
    pub multiplier: f64,
    pub offset: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Joint {
    pub name: String,
    pub kind: JointKind,
    pub parent: String,
    pub child: String,
    /// The child link's frame in the parent link's frame.
    pub origin: Pose,
    /// Unit axis in the child frame (default x, as URDF says).
    pub axis: [f64; 3],
    pub limit: Option<Limit>,
    pub damping: f64,
    pub friction: f64,
    pub mimic: Option<Mimic>,
}

/// A robot description as read from its URDF.
#[derive(Debug, Clone)]
pub struct Robot {
    pub name: String,
    /// In document order.
    pub links: Vec<Link>,
    /// In document order.
    pub joints: Vec<Joint>,
    /// The link that is no joint's child.
    pub root: String,
    /// Where the description came from, for errors.
    pub source: String,
    /// What was left out and why (DAE visual meshes, say): said once when the task loads.
    pub notes: Vec<String>,
}

impl Robot {
    pub fn link(&self, name: &str) -> Option<&Link> {
        self.links.iter().find(|l| l.name == name)
    }

    pub fn joint(&self, name: &str) -> Option<&Joint> {
        self.joints.iter().find(|j| j.name == name)
    }

    /// The joints whose parent is `link`, in document order.
    pub fn children_of<'a>(&'a self, link: &'a str) -> impl Iterator<Item = &'a Joint> + 'a {
        self.joints.iter().filter(move |j| j.parent == link)
    }

    /// The movable (one-degree-of-freedom) joints' names, in document order.
    pub fn movable_joints(&self) -> Vec<&str> {
        self.joints.iter().filter(|j| j.kind.is_movable()).map(|j| j.name.as_str()).collect()
    }
}

/// Where `package://NAME/...` URIs are looked for, in order.
#[derive(Debug, Clone, Default)]
pub struct PackagePath {
    /// Directories holding packages as subfolders (a task file's `package_paths`).
    pub roots: Vec<PathBuf>,
}

impl PackagePath {
    /// The task file's roots, then `AMENT_PREFIX_PATH`'s `share/` folders, then
    /// `ROS_PACKAGE_PATH`, as ROS 2 and ROS 1 tools look packages up.
    pub fn with_ros_environment(mut roots: Vec<PathBuf>) -> Self {
        let split = |var: &str| -> Vec<PathBuf> {
            std::env::var_os(var)
                .map(|v| std::env::split_paths(&v).filter(|p| !p.as_os_str().is_empty()).collect())
                .unwrap_or_default()
        };
        roots.extend(split("AMENT_PREFIX_PATH").into_iter().map(|p| p.join("share")));
        roots.extend(split("ROS_PACKAGE_PATH"));
        PackagePath { roots }
    }

    /// The file a URI names, relative URIs against `base_dir`. The error says where it looked.
    pub fn resolve(&self, uri: &str, base_dir: &Path) -> Result<PathBuf, String> {
        let path = if let Some(rest) = uri.strip_prefix("package://") {
            let (package, relative) = rest.split_once('/').unwrap_or((rest, ""));
            let found = self.roots.iter().map(|root| root.join(package)).find(|dir| dir.is_dir());
            match found {
                Some(dir) => dir.join(relative),
                None => {
                    let looked: Vec<String> = self.roots.iter().map(|r| r.display().to_string()).collect();
                    return Err(format!(
                        "{uri}: no package {package:?} in the package path ({}; set robot.package_paths \
                         in the task file, AMENT_PREFIX_PATH or ROS_PACKAGE_PATH)",
                        if looked.is_empty() { "empty".to_string() } else { looked.join(", ") }
                    ));
                }
            }
        } else if let Some(rest) = uri.strip_prefix("file://") {
            base_dir.join(rest)
        } else if uri.contains("://") {
            return Err(format!("{uri}: only package:// and file:// URIs (or plain paths) are read"));
        } else {
            base_dir.join(uri)
        };
        if !path.is_file() {
            return Err(format!("{uri} resolves to {}, which does not exist", path.display()));
        }
        Ok(path.canonicalize().unwrap_or(path))
    }
}

/// Reads a URDF file (mesh URIs are resolved through `packages` and must exist): the robot,
/// and the text it was read from (which may hold its `<ros2_control>` too).
pub fn read(path: &Path, packages: &PackagePath) -> Result<(Robot, String), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("URDF {}: {e}", path.display()))?;
    let base_dir = path.parent().unwrap_or(Path::new("."));
    let robot = parse(&text, &path.display().to_string(), base_dir, packages)?;
    Ok((robot, text))
}

/// Parses a URDF document; `source` names it in errors, `base_dir` anchors relative URIs.
pub fn parse(text: &str, source: &str, base_dir: &Path, packages: &PackagePath) -> Result<Robot, String> {
    let doc = Document::parse(text).map_err(|e| format!("URDF {source}: not XML: {e}"))?;
    let robot = doc.root_element();
    let at = |node: Node| format!("URDF {source} line {}", doc.text_pos_at(node.range().start).row);
    if robot.tag_name().name() != "robot" {
        return Err(format!("{}: the root element is <{}>, not <robot>", at(robot), robot.tag_name().name()));
    }
    let name = robot.attribute("name").unwrap_or("robot").to_string();
    let mut notes = Vec::new();
    let mut links = Vec::new();
    let mut joints = Vec::new();
    for node in robot.children().filter(Node::is_element) {
        match node.tag_name().name() {
            "link" => links.push(
                parse_link(node, base_dir, packages, &mut notes).map_err(|e| format!("{}: {e}", at(node)))?,
            ),
            "joint" => joints.push(parse_joint(node).map_err(|e| format!("{}: {e}", at(node)))?),
            _ => {}
        }
    }
    let root = check_tree(&links, &joints).map_err(|e| format!("URDF {source}: {e}"))?;
    Ok(Robot {
        name,
        links,
        joints,
        root,
        source: source.to_string(),
        notes,
    })
}

/// Every joint joins two known links, every link has at most one parent, names are unique,
/// and exactly one link (the root) has none. Returns the root's name.
fn check_tree(links: &[Link], joints: &[Joint]) -> Result<String, String> {
    let mut link_names = HashSet::new();
    for link in links {
        if !link_names.insert(link.name.as_str()) {
            return Err(format!("two links are named {:?}", link.name));
        }
    }
    let mut joint_names = HashSet::new();
    let mut parent_of: HashMap<&str, &str> = HashMap::new();
    for joint in joints {
        if !joint_names.insert(joint.name.as_str()) {
            return Err(format!("two joints are named {:?}", joint.name));
        }
        for (role, link) in [("parent", &joint.parent), ("child", &joint.child)] {
            if !link_names.contains(link.as_str()) {
                return Err(format!("joint {:?}: its {role} link {link:?} is not a <link>", joint.name));
            }
        }
        if let Some(other) = parent_of.insert(&joint.child, &joint.name) {
            return Err(format!(
                "link {:?} is the child of two joints, {other:?} and {:?}",
                joint.child, joint.name
            ));
        }
        if let Some(m) = &joint.mimic {
            if !joints.iter().any(|j| j.name == m.joint) {
                return Err(format!("joint {:?}: it mimics {:?}, which is not a <joint>", joint.name, m.joint));
            }
        }
    }
    let roots: Vec<&str> = links
        .iter()
        .map(|l| l.name.as_str())
        .filter(|l| !parent_of.contains_key(l))
        .collect();
    match roots.as_slice() {
        [root] => Ok(root.to_string()),
        [] if links.is_empty() => Err("it has no <link>".into()),
        [] => Err("every link is some joint's child: the joints make a loop".into()),
        many => Err(format!("{} links have no parent joint ({}); a URDF is one tree", many.len(), many.join(", "))),
    }
}

fn numbers<const N: usize>(text: &str, what: &str) -> Result<[f64; N], String> {
    let values: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().map_err(|_| format!("{what}={text:?}: {t:?} is not a number")))
        .collect::<Result<_, _>>()?;
    let array: [f64; N] = values
        .try_into()
        .map_err(|v: Vec<f64>| format!("{what}={text:?}: {} numbers, expected {N}", v.len()))?;
    if array.iter().any(|x| !x.is_finite()) {
        return Err(format!("{what}={text:?}: not finite"));
    }
    Ok(array)
}

fn number(node: Node, attribute: &str, default: Option<f64>) -> Result<f64, String> {
    match node.attribute(attribute) {
        Some(text) => numbers::<1>(text, &format!("<{} {attribute}>", node.tag_name().name())).map(|[x]| x),
        None => default.ok_or_else(|| format!("<{}> lacks its {attribute}", node.tag_name().name())),
    }
}

fn child<'a, 'i>(node: Node<'a, 'i>, tag: &str) -> Option<Node<'a, 'i>> {
    node.children().find(|c| c.has_tag_name(tag))
}

fn pose_of(node: Node) -> Result<Pose, String> {
    let Some(origin) = child(node, "origin") else {
        return Ok(Pose::default());
    };
    Ok(Pose {
        xyz: origin.attribute("xyz").map(|t| numbers(t, "<origin xyz>")).transpose()?.unwrap_or_default(),
        rpy: origin.attribute("rpy").map(|t| numbers(t, "<origin rpy>")).transpose()?.unwrap_or_default(),
    })
}

fn parse_link(node: Node, base_dir: &Path, packages: &PackagePath, notes: &mut Vec<String>) -> Result<Link, String> {
    let name = node.attribute("name").ok_or("a <link> without a name")?.to_string();
    let inertial = child(node, "inertial")
        .map(|i| parse_inertial(i).map_err(|e| format!("link {name:?}: {e}")))
        .transpose()?;
    let mut collisions = Vec::new();
    let mut visuals = Vec::new();
    for element in node.children().filter(Node::is_element) {
        let kind = element.tag_name().name();
        if kind != "collision" && kind != "visual" {
            continue;
        }
        let geometry = parse_geometry(element, base_dir, packages).map_err(|e| format!("link {name:?}: <{kind}>: {e}"))?;
        match geometry {
            Some(g) if kind == "collision" => collisions.push(g),
            Some(g) => visuals.push(g),
            None => notes.push(format!("link {name:?}: a <{kind}> without <geometry> is left out")),
        }
    }
    Ok(Link {
        name,
        inertial,
        collisions,
        visuals,
    })
}

fn parse_inertial(node: Node) -> Result<Inertial, String> {
    let mass = child(node, "mass").map(|m| number(m, "value", None)).transpose()?.unwrap_or(0.0);
    if mass < 0.0 {
        return Err(format!("<mass value> is {mass}; a mass is not negative"));
    }
    let inertia = match child(node, "inertia") {
        Some(i) => {
            let mut values = [0.0; 6];
            for (k, key) in ["ixx", "ixy", "ixz", "iyy", "iyz", "izz"].iter().enumerate() {
                values[k] = number(i, key, Some(0.0))?;
            }
            values
        }
        None => [0.0; 6],
    };
    Ok(Inertial {
        origin: pose_of(node)?,
        mass,
        inertia,
    })
}

/// `None` for an element without `<geometry>`.
fn parse_geometry(element: Node, base_dir: &Path, packages: &PackagePath) -> Result<Option<Geometry>, String> {
    let Some(geometry) = child(element, "geometry") else {
        return Ok(None);
    };
    let Some(shape) = geometry.children().find(Node::is_element) else {
        return Err("<geometry> is empty".into());
    };
    let shape = match shape.tag_name().name() {
        "box" => Shape::Box(numbers(shape.attribute("size").ok_or("<box> lacks its size")?, "<box size>")?),
        "cylinder" => Shape::Cylinder {
            radius: number(shape, "radius", None)?,
            length: number(shape, "length", None)?,
        },
        "sphere" => Shape::Sphere(number(shape, "radius", None)?),
        "mesh" => {
            let uri = shape.attribute("filename").ok_or("<mesh> lacks its filename")?;
            Shape::Mesh {
                uri: uri.to_string(),
                path: packages.resolve(uri, base_dir).map_err(|e| format!("mesh {e}"))?,
                scale: shape.attribute("scale").map(|s| numbers(s, "<mesh scale>")).transpose()?.unwrap_or([1.0; 3]),
            }
        }
        other => return Err(format!("<{other}> is not a URDF geometry (box, cylinder, sphere, mesh)")),
    };
    Ok(Some(Geometry {
        origin: pose_of(element)?,
        shape,
    }))
}

fn parse_joint(node: Node) -> Result<Joint, String> {
    let name = node.attribute("name").ok_or("a <joint> without a name")?.to_string();
    let fail = |e: String| format!("joint {name:?}: {e}");
    let kind = match node.attribute("type").ok_or_else(|| fail("it has no type".into()))? {
        "revolute" => JointKind::Revolute,
        "continuous" => JointKind::Continuous,
        "prismatic" => JointKind::Prismatic,
        "fixed" => JointKind::Fixed,
        "floating" => JointKind::Floating,
        "planar" => JointKind::Planar,
        other => return Err(fail(format!("type {other:?} is not a URDF joint type"))),
    };
    let link_of = |tag: &str| -> Result<String, String> {
        child(node, tag)
            .and_then(|n| n.attribute("link"))
            .map(str::to_string)
            .ok_or_else(|| fail(format!("it has no <{tag} link>")))
    };
    let axis = match child(node, "axis").and_then(|a| a.attribute("xyz")) {
        Some(text) => {
            let axis: [f64; 3] = numbers(text, "<axis xyz>").map_err(fail)?;
            let norm = axis.iter().map(|x| x * x).sum::<f64>().sqrt();
            match (norm < 1e-9, kind.is_movable()) {
                (false, _) => axis.map(|x| x / norm),
                (true, true) => return Err(fail("its <axis xyz> is zero".into())),
                // Exporters write `0 0 0` on fixed joints, whose axis means nothing.
                (true, false) => [1.0, 0.0, 0.0],
            }
        }
        None => [1.0, 0.0, 0.0],
    };
    let limit = child(node, "limit")
        .map(|l| -> Result<Limit, String> {
            Ok(Limit {
                lower: number(l, "lower", Some(0.0))?,
                upper: number(l, "upper", Some(0.0))?,
                effort: number(l, "effort", Some(0.0))?,
                velocity: number(l, "velocity", Some(0.0))?,
            })
        })
        .transpose()
        .map_err(fail)?;
    if matches!(kind, JointKind::Revolute | JointKind::Prismatic) && limit.is_none() {
        return Err(fail(format!("a {} joint needs a <limit>", kind.as_str())));
    }
    let dynamics = child(node, "dynamics");
    let mimic = child(node, "mimic")
        .map(|m| -> Result<Mimic, String> {
            Ok(Mimic {
                joint: m.attribute("joint").ok_or("<mimic> lacks its joint")?.to_string(),
                multiplier: number(m, "multiplier", Some(1.0))?,
                offset: number(m, "offset", Some(0.0))?,
            })
        })
        .transpose()
        .map_err(fail)?;
    Ok(Joint {
        kind,
        parent: link_of("parent")?,
        child: link_of("child")?,
        origin: pose_of(node).map_err(fail)?,
        axis,
        limit,
        damping: dynamics.map(|d| number(d, "damping", Some(0.0))).transpose().map_err(fail)?.unwrap_or(0.0),
        friction: dynamics.map(|d| number(d, "friction", Some(0.0))).transpose().map_err(fail)?.unwrap_or(0.0),
        mimic,
        name,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_LINKS: &str = r#"<robot name="arm">
      <link name="base"><inertial><mass value="2"/><inertia ixx="0.1" iyy="0.1" izz="0.1"/></inertial>
        <collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
      <link name="upper"><inertial><origin xyz="0 0 0.25"/><mass value="1"/>
        <inertia ixx="0.02" ixy="0.001" iyy="0.02" izz="0.001"/></inertial>
        <collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.03" length="0.5"/></geometry></collision></link>
      <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
        <origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/><axis xyz="0 2 0"/>
        <limit lower="-1.5" upper="1.5" effort="30" velocity="4"/><dynamics damping="0.5" friction="0.1"/></joint>
    </robot>"#;

    fn parse_text(text: &str) -> Result<Robot, String> {
        parse(text, "arm.urdf", Path::new("."), &PackagePath::default())
    }

    #[test]
    fn links_and_joints_are_read_with_their_frames_limits_and_dynamics() {
        let robot = parse_text(TWO_LINKS).unwrap();
        assert_eq!(robot.name, "arm");
        assert_eq!(robot.root, "base");
        let joint = robot.joint("shoulder").unwrap();
        assert_eq!(joint.kind, JointKind::Revolute);
        assert_eq!(joint.axis, [0.0, 1.0, 0.0], "the axis is normalised");
        assert_eq!(joint.limit.unwrap().effort, 30.0);
        assert_eq!((joint.damping, joint.friction), (0.5, 0.1));
        assert_eq!(robot.link("upper").unwrap().inertial.as_ref().unwrap().inertia, [0.02, 0.001, 0.0, 0.02, 0.0, 0.001]);
        assert_eq!(robot.movable_joints(), vec!["shoulder"]);
    }

    #[test]
    fn the_quaternion_and_the_matrix_are_the_same_rotation() {
        let pose = Pose {
            xyz: [0.0; 3],
            rpy: [0.3, -0.7, 1.1],
        };
        let [w, x, y, z] = pose.quat();
        // The matrix of the quaternion, against the matrix of the angles.
        let from_quat = [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ];
        let m = pose.rotation();
        for r in 0..3 {
            for c in 0..3 {
                assert!((m[r][c] - from_quat[r][c]).abs() < 1e-12, "{m:?} vs {from_quat:?}");
            }
        }
        // Roll alone turns y into z.
        let roll = Pose { xyz: [0.0; 3], rpy: [std::f64::consts::FRAC_PI_2, 0.0, 0.0] }.rotation();
        assert!((roll[2][1] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_broken_tree_is_refused_with_the_joint_or_link_named() {
        let unknown_child = TWO_LINKS.replace(r#"<child link="upper"/>"#, r#"<child link="uper"/>"#);
        let e = parse_text(&unknown_child).unwrap_err();
        assert!(e.contains(r#"joint "shoulder": its child link "uper" is not a <link>"#), "{e}");
        let two_roots = TWO_LINKS.replace("</robot>", r#"<link name="loose"/></robot>"#);
        let e = parse_text(&two_roots).unwrap_err();
        assert!(e.contains("2 links have no parent joint (base, loose)"), "{e}");
        let no_limit = TWO_LINKS.replace(r#"<limit lower="-1.5" upper="1.5" effort="30" velocity="4"/>"#, "");
        let e = parse_text(&no_limit).unwrap_err();
        assert!(e.contains("line 7") && e.contains(r#"joint "shoulder": a revolute joint needs a <limit>"#), "{e}");
        let bad_number = TWO_LINKS.replace(r#"effort="30""#, r#"effort="thirty""#);
        let e = parse_text(&bad_number).unwrap_err();
        assert!(e.contains(r#"<limit effort>="thirty""#), "{e}");
    }

    #[test]
    fn package_uris_resolve_through_the_search_path_or_say_where_they_looked() {
        let dir = std::env::temp_dir().join(format!("liayn_urdf_pkg_{}", std::process::id()));
        let meshes = dir.join("share").join("my_robot").join("meshes");
        std::fs::create_dir_all(&meshes).unwrap();
        std::fs::write(meshes.join("link.stl"), b"solid x\nendsolid x\n").unwrap();
        let packages = PackagePath {
            roots: vec![dir.join("elsewhere"), dir.join("share")],
        };
        let found = packages.resolve("package://my_robot/meshes/link.stl", Path::new("/")).unwrap();
        assert_eq!(found, meshes.join("link.stl"));
        let e = packages.resolve("package://my_robot/meshes/gone.stl", Path::new("/")).unwrap_err();
        assert!(e.contains("gone.stl") && e.contains("does not exist"), "{e}");
        let e = packages.resolve("package://other_robot/meshes/link.stl", Path::new("/")).unwrap_err();
        assert!(e.contains(r#"no package "other_robot""#) && e.contains("share"), "{e}");
        let text = TWO_LINKS.replace(
            r#"<box size="0.2 0.2 0.1"/>"#,
            r#"<mesh filename="package://other_robot/base.stl"/>"#,
        );
        let e = parse(&text, "arm.urdf", Path::new("."), &packages).unwrap_err();
        assert!(e.contains(r#"link "base": <collision>: mesh package://other_robot/base.stl: no package"#), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
