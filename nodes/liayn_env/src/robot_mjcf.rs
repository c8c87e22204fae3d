//! A URDF robot compiled into an MJCF model MuJoCo simulates: one body per link (named as
//! the link), one MuJoCo joint per movable URDF joint (named as the joint), one actuator per
//! driven joint (named as the joint, in the hardware description's order), a floor, and a
//! free joint for a floating base.
//!
//! | URDF | MJCF |
//! |---|---|
//! | link, `<inertial>` | body; `inertial` with the tensor turned into the body frame |
//! | `<collision>` box, cylinder, sphere, STL/OBJ mesh | geom (contacts) |
//! | `<visual>` STL/OBJ mesh or primitive | geom in group 1, no contacts, no mass |
//! | revolute, continuous, prismatic | hinge (limited), hinge, slide (limited) |
//! | fixed | the child body without a joint (welded) |
//! | floating, or the root of a floating base | free joint `floating_base` |
//! | `<limit effort>` | the joint's `actuatorfrcrange` (the motor's torque bound) |
//! | `<dynamics damping friction>` | `damping`, `frictionloss` |
//! | `<mimic>` | a joint equality (`polycoef` = offset, multiplier) |
//! | ros2_control effort / position / velocity | `motor` / `position` (kp, kv) / `velocity` (kv) |
//!
//! The command range is the ros2_control `min`/`max` params when given, else the URDF's
//! limits: `±effort`, `[lower, upper]`, `±velocity`. Meshes MuJoCo cannot read (COLLADA
//! `.dae`, say) are left out of the visuals with a note; as collision geometry they are
//! refused, left out when the task file says `unreadable_collision: drop`, or replaced by
//! the box of the link's mass and inertia with `inertia_box`.

use std::fmt::Write;

use crate::ros2_control::Hardware;
use crate::urdf::{Geometry, Inertial, Joint, JointKind, Link, Pose, Robot, Shape};
use crate::CommandInterface;

/// How the robot meets the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Base {
    /// The root link on a free joint, starting `height` metres above the floor.
    Floating { height: f64 },
    /// The root link welded to the world at the origin.
    Fixed,
}

/// What to do with a collision mesh MuJoCo cannot read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unreadable {
    Refuse,
    Drop,
    /// The solid box of the link's mass and inertia ([`inertia_box`]), at its inertial frame.
    InertiaBox,
}

/// The choices URDF leaves open, from the task file's `robot:` section.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    pub base: Base,
    pub timestep: f64,
    pub interface: CommandInterface,
    /// Position servos: stiffness and damping.
    pub position_kp: f64,
    pub position_kv: f64,
    /// Velocity servos: gain.
    pub velocity_kv: f64,
    /// Rotor inertia added to every movable joint.
    pub armature: f64,
    pub floor: bool,
    /// Contacts between the robot's own links (beyond parent and child, which MuJoCo never
    /// checks). Off, only the world (the floor) collides with the robot.
    pub self_collision: bool,
    pub unreadable_collision: Unreadable,
    /// A target to reach, at this centre: a body `target` on three slides `target_x`,
    /// `target_y`, `target_z` (no contacts, gravity compensated, so it stays where a reset
    /// puts it), whose positions a JointState carries like any joint's.
    pub target: Option<[f64; 3]>,
}

/// The MJCF text, and notes on what was left out.
pub fn compile(robot: &Robot, hardware: &Hardware, options: &Options) -> Result<(String, Vec<String>), String> {
    let mut writer = Writer {
        robot,
        options,
        assets: String::new(),
        meshes: Default::default(),
        notes: robot.notes.clone(),
        dropped_visuals: Vec::new(),
    };
    let mut world = String::new();
    if options.floor {
        world.push_str(
            "    <geom name=\"floor\" type=\"plane\" size=\"0 0 0.05\" rgba=\"0.8 0.8 0.8 1\" contype=\"1\" conaffinity=\"3\"/>\n",
        );
    }
    world.push_str("    <light pos=\"0 0 4\" dir=\"0 0 -1\" directional=\"true\"/>\n");
    if let Some([x, y, z]) = options.target {
        if robot.link("target").is_some() {
            return Err("robot.target: the URDF already has a link named `target`".into());
        }
        let _ = write!(
            world,
            "    <body name=\"target\" pos=\"{x} {y} {z}\" gravcomp=\"1\">\n\
             \x20     <joint name=\"target_x\" type=\"slide\" axis=\"1 0 0\"/>\n\
             \x20     <joint name=\"target_y\" type=\"slide\" axis=\"0 1 0\"/>\n\
             \x20     <joint name=\"target_z\" type=\"slide\" axis=\"0 0 1\"/>\n\
             \x20     <inertial pos=\"0 0 0\" mass=\"0.01\" diaginertia=\"1e-6 1e-6 1e-6\"/>\n\
             \x20     <geom type=\"sphere\" size=\"0.02\" contype=\"0\" conaffinity=\"0\" rgba=\"0.9 0.2 0.2 0.6\"/>\n\
             \x20   </body>\n"
        );
    }
    if robot.root == "world" {
        // The URDF convention for a robot fixed to the world: the link `world` has no body.
        if let Base::Floating { .. } = options.base {
            return Err("robot.base: floating, but the URDF's root link is `world` (the robot is fixed to it); \
                        say base: fixed"
                .into());
        }
        writer.link_geoms(robot.link("world").expect("the root is a link"), 2, &mut world)?;
        for joint in robot.children_of("world") {
            writer.body(joint, 2, &mut world)?;
        }
    } else {
        writer.root_body(&mut world)?;
    }
    let actuators = actuators(robot, hardware, options.interface)?;
    let mut text = String::new();
    let name = xml_escape(&robot.name);
    let _ = writeln!(text, "<mujoco model=\"{name}\">");
    text.push_str("  <!-- Compiled by liayn from the URDF (liayn_env::robot_mjcf); edit the URDF or the task file. -->\n");
    text.push_str("  <compiler angle=\"radian\" autolimits=\"true\" inertiafromgeom=\"false\"/>\n");
    let _ = writeln!(text, "  <option timestep=\"{}\" integrator=\"implicitfast\"/>", options.timestep);
    // Robot geoms are contype 2 and collide with the world's conaffinity 2; with self-collision
    // they also take conaffinity 2 themselves.
    let affinity = if options.self_collision { 3 } else { 1 };
    let _ = writeln!(text, "  <default>\n    <geom contype=\"2\" conaffinity=\"{affinity}\"/>\n  </default>");
    if !writer.assets.is_empty() {
        let _ = write!(text, "  <asset>\n{}  </asset>\n", writer.assets);
    }
    let _ = write!(text, "  <worldbody>\n{world}  </worldbody>\n");
    let equalities = mimics(robot);
    if !equalities.is_empty() {
        let _ = write!(text, "  <equality>\n{equalities}  </equality>\n");
    }
    let _ = write!(text, "  <actuator>\n{}  </actuator>\n", actuator_elements(&actuators, options));
    text.push_str("</mujoco>\n");
    let mut notes = writer.notes;
    if !writer.dropped_visuals.is_empty() {
        notes.push(format!(
            "{} visual meshes are in formats MuJoCo does not read (STL, OBJ, MSH) and are left out; \
             the physics uses the collision geometry: {}",
            writer.dropped_visuals.len(),
            writer.dropped_visuals.join(", ")
        ));
    }
    Ok((text, notes))
}

/// One driven joint: its command's range.
struct Actuated<'a> {
    joint: &'a str,
    range: [f64; 2],
}

fn actuators<'a>(robot: &'a Robot, hardware: &'a Hardware, interface: CommandInterface) -> Result<Vec<Actuated<'a>>, String> {
    let movable = robot.movable_joints();
    let all: Vec<&str> = robot.joints.iter().map(|j| j.name.as_str()).collect();
    hardware.check(&movable, &all, interface.as_str())?;
    hardware
        .joints
        .iter()
        .map(|hw| {
            let joint = robot.joint(&hw.name).expect("checked above");
            let command = hw.command(interface.as_str()).expect("checked above");
            let limit = joint.limit.unwrap_or_default();
            let from_urdf = match interface {
                CommandInterface::Effort => (limit.effort > 0.0).then_some([-limit.effort, limit.effort]),
                CommandInterface::Velocity => (limit.velocity > 0.0).then_some([-limit.velocity, limit.velocity]),
                CommandInterface::Position => {
                    (joint.kind != JointKind::Continuous && limit.lower < limit.upper).then_some([limit.lower, limit.upper])
                }
            };
            let range = match (command.min, command.max, from_urdf) {
                (Some(lo), Some(hi), _) => [lo, hi],
                (lo, hi, Some([ulo, uhi])) => [lo.unwrap_or(ulo), hi.unwrap_or(uhi)],
                _ => {
                    return Err(format!(
                        "{}: joint {:?}: its {} command has no range: give min and max params in ros2_control, \
                         or the URDF's <limit> ({})",
                        hardware.source,
                        hw.name,
                        interface.as_str(),
                        match interface {
                            CommandInterface::Effort => "effort",
                            CommandInterface::Velocity => "velocity",
                            CommandInterface::Position => "lower and upper",
                        }
                    ))
                }
            };
            if !(range[0] < range[1]) {
                return Err(format!("{}: joint {:?}: the command range {range:?} is empty", hardware.source, hw.name));
            }
            Ok(Actuated { joint: &joint.name, range })
        })
        .collect()
}

fn actuator_elements(actuators: &[Actuated], options: &Options) -> String {
    let mut text = String::new();
    for a in actuators {
        let name = xml_escape(a.joint);
        let [lo, hi] = a.range;
        let _ = match options.interface {
            CommandInterface::Effort => writeln!(text, "    <motor name=\"{name}\" joint=\"{name}\" ctrlrange=\"{lo} {hi}\"/>"),
            CommandInterface::Position => writeln!(
                text,
                "    <position name=\"{name}\" joint=\"{name}\" kp=\"{}\" kv=\"{}\" ctrlrange=\"{lo} {hi}\"/>",
                options.position_kp, options.position_kv
            ),
            CommandInterface::Velocity => writeln!(
                text,
                "    <velocity name=\"{name}\" joint=\"{name}\" kv=\"{}\" ctrlrange=\"{lo} {hi}\"/>",
                options.velocity_kv
            ),
        };
    }
    text
}

fn mimics(robot: &Robot) -> String {
    let mut text = String::new();
    for joint in robot.joints.iter().filter(|j| j.kind.is_movable()) {
        if let Some(m) = &joint.mimic {
            let _ = writeln!(
                text,
                "    <joint joint1=\"{}\" joint2=\"{}\" polycoef=\"{} {} 0 0 0\"/>",
                xml_escape(&joint.name),
                xml_escape(&m.joint),
                m.offset,
                m.multiplier
            );
        }
    }
    text
}

struct Writer<'r> {
    robot: &'r Robot,
    options: &'r Options,
    assets: String,
    /// Mesh assets by file and scale: their index in `assets`.
    meshes: std::collections::HashMap<(std::path::PathBuf, [u64; 3]), usize>,
    notes: Vec<String>,
    /// Links whose visual mesh MuJoCo cannot read: one note for all of them.
    dropped_visuals: Vec<String>,
}

impl Writer<'_> {
    fn root_body(&mut self, out: &mut String) -> Result<(), String> {
        let root = self.robot.link(&self.robot.root).expect("the root is a link");
        let indent = "    ";
        match self.options.base {
            Base::Floating { height } => {
                let _ = writeln!(out, "{indent}<body name=\"{}\" pos=\"0 0 {height}\">", xml_escape(&root.name));
                let _ = writeln!(out, "{indent}  <freejoint name=\"floating_base\"/>");
            }
            Base::Fixed => {
                let _ = writeln!(out, "{indent}<body name=\"{}\">", xml_escape(&root.name));
            }
        }
        self.link_contents(root, 3, out)?;
        let _ = writeln!(out, "{indent}</body>");
        Ok(())
    }

    /// The child link of `joint` as a body, with the links below it.
    fn body(&mut self, joint: &Joint, depth: usize, out: &mut String) -> Result<(), String> {
        let indent = "  ".repeat(depth);
        let link = self.robot.link(&joint.child).expect("checked by the URDF reader");
        let _ = writeln!(out, "{indent}<body name=\"{}\"{}>", xml_escape(&link.name), placement(&joint.origin));
        let joint_indent = "  ".repeat(depth + 1);
        let name = xml_escape(&joint.name);
        let axis = joint.axis.map(|x| x.to_string()).join(" ");
        let common = format!("damping=\"{}\" frictionloss=\"{}\" armature=\"{}\"", joint.damping, joint.friction, self.options.armature);
        let limit = joint.limit.unwrap_or_default();
        let force = if limit.effort > 0.0 {
            format!(" actuatorfrcrange=\"{} {}\"", -limit.effort, limit.effort)
        } else {
            String::new()
        };
        let range = format!(" range=\"{} {}\"", limit.lower, limit.upper);
        match joint.kind {
            JointKind::Revolute | JointKind::Prismatic => {
                let kind = if joint.kind == JointKind::Revolute { "hinge" } else { "slide" };
                let range = if limit.lower < limit.upper { range } else { String::new() };
                let _ = writeln!(out, "{joint_indent}<joint name=\"{name}\" type=\"{kind}\" axis=\"{axis}\"{range}{force} {common}/>");
            }
            JointKind::Continuous => {
                let _ = writeln!(out, "{joint_indent}<joint name=\"{name}\" type=\"hinge\" axis=\"{axis}\"{force} {common}/>");
            }
            JointKind::Floating => {
                let _ = writeln!(out, "{joint_indent}<freejoint name=\"{name}\"/>");
            }
            JointKind::Fixed => {}
            JointKind::Planar => {
                return Err(format!(
                    "URDF {}: joint {:?}: planar joints are not supported (write it as two prismatic joints and a revolute one)",
                    self.robot.source, joint.name
                ))
            }
        }
        self.link_contents(link, depth + 1, out)?;
        let _ = writeln!(out, "{indent}</body>");
        Ok(())
    }

    fn link_contents(&mut self, link: &Link, depth: usize, out: &mut String) -> Result<(), String> {
        let indent = "  ".repeat(depth);
        if let Some(inertial) = link.inertial.as_ref().filter(|i| i.mass > 0.0) {
            let [ixx, ixy, ixz, iyy, iyz, izz] = inertial.inertia;
            let tensor = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]];
            let i = rotate_tensor(&inertial.origin.rotation(), &tensor);
            let [x, y, z] = inertial.origin.xyz;
            let _ = writeln!(
                out,
                "{indent}<inertial pos=\"{x} {y} {z}\" mass=\"{}\" fullinertia=\"{} {} {} {} {} {}\"/>",
                inertial.mass, i[0][0], i[1][1], i[2][2], i[0][1], i[0][2], i[1][2]
            );
        }
        self.link_geoms(link, depth, out)?;
        for joint in self.robot.children_of(&link.name) {
            self.body(joint, depth, out)?;
        }
        Ok(())
    }

    fn link_geoms(&mut self, link: &Link, depth: usize, out: &mut String) -> Result<(), String> {
        let indent = "  ".repeat(depth);
        for geometry in &link.collisions {
            match self.shape(geometry, link, "collision")? {
                Some(shape) => {
                    let _ = writeln!(out, "{indent}<geom{shape}{}/>", placement(&geometry.origin));
                }
                None if self.options.unreadable_collision == Unreadable::InertiaBox => {
                    let inertial = link.inertial.as_ref().ok_or_else(|| {
                        format!("URDF {}: link {:?}: no <inertial> to size a box from (robot.unreadable_collision: inertia_box)", self.robot.source, link.name)
                    })?;
                    let [x, y, z] = inertia_box(inertial);
                    let _ = writeln!(out, "{indent}<geom type=\"box\" size=\"{x} {y} {z}\"{}/>", placement(&inertial.origin));
                    self.notes.push(format!("link {:?}: its collision mesh replaced by the box of its inertia, {:.3} x {:.3} x {:.3} m", link.name, 2.0 * x, 2.0 * y, 2.0 * z));
                }
                None => continue,
            }
        }
        for geometry in &link.visuals {
            if let Some(shape) = self.shape(geometry, link, "visual")? {
                let _ = writeln!(
                    out,
                    "{indent}<geom{shape}{} contype=\"0\" conaffinity=\"0\" group=\"1\"/>",
                    placement(&geometry.origin)
                );
            }
        }
        Ok(())
    }

    /// The geom's type and size attributes; `None` for a mesh left out (with a note).
    fn shape(&mut self, geometry: &Geometry, link: &Link, role: &str) -> Result<Option<String>, String> {
        Ok(Some(match &geometry.shape {
            Shape::Box([x, y, z]) => format!(" type=\"box\" size=\"{} {} {}\"", x / 2.0, y / 2.0, z / 2.0),
            Shape::Cylinder { radius, length } => format!(" type=\"cylinder\" size=\"{radius} {}\"", length / 2.0),
            Shape::Sphere(radius) => format!(" type=\"sphere\" size=\"{radius}\""),
            Shape::Mesh { uri, path, scale } => {
                let extension = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
                if !matches!(extension.as_str(), "stl" | "obj" | "msh") {
                    let what = format!(
                        "link {:?}: {role} mesh {uri} is a .{extension} file, which MuJoCo does not read (STL, OBJ, MSH)",
                        link.name
                    );
                    if role == "visual" {
                        self.dropped_visuals.push(format!("{} (.{extension})", link.name));
                        return Ok(None);
                    }
                    if self.options.unreadable_collision == Unreadable::Refuse {
                        return Err(format!(
                            "URDF {}: {what}; convert it, or say robot.unreadable_collision: drop (or inertia_box)",
                            self.robot.source
                        ));
                    }
                    if self.options.unreadable_collision == Unreadable::Drop {
                        self.notes.push(format!("{what}: left out"));
                    }
                    return Ok(None);
                }
                // One asset per file and scale, however many links use it.
                let key = (path.clone(), scale.map(f64::to_bits));
                let next = self.meshes.len();
                let id = *self.meshes.entry(key).or_insert(next);
                let name = format!("mesh{id}");
                if id == next {
                    let [sx, sy, sz] = scale;
                    let _ = writeln!(
                        self.assets,
                        "    <mesh name=\"{name}\" file=\"{}\" scale=\"{sx} {sy} {sz}\"/>",
                        xml_escape(&path.display().to_string())
                    );
                }
                format!(" type=\"mesh\" mesh=\"{name}\"")
            }
        }))
    }
}

/// The half sides of the solid box with the link's mass and the diagonal of its inertia
/// (in the inertial frame; products of inertia left out): `I_xx = m (b^2 + c^2) / 12` and
/// its two likes, solved for the sides. A side the inertia leaves at or below zero (a
/// diagonal that breaks the triangle inequality) is 1 mm.
pub fn inertia_box(inertial: &Inertial) -> [f64; 3] {
    let [ixx, _, _, iyy, _, izz] = inertial.inertia;
    let m = inertial.mass.max(f64::MIN_POSITIVE);
    let side = |a: f64, b: f64, c: f64| (6.0 * (b + c - a) / m).max(1e-6).sqrt() / 2.0;
    [side(ixx, iyy, izz), side(iyy, ixx, izz), side(izz, ixx, iyy)]
}

/// ` pos="..." quat="..."` of a pose (each left out when it is the identity).
fn placement(pose: &Pose) -> String {
    let mut text = String::new();
    if pose.xyz != [0.0; 3] {
        let [x, y, z] = pose.xyz;
        let _ = write!(text, " pos=\"{x} {y} {z}\"");
    }
    if !pose.is_identity_rotation() {
        let [w, x, y, z] = pose.quat();
        let _ = write!(text, " quat=\"{w} {x} {y} {z}\"");
    }
    text
}

/// `R I Rᵀ`: an inertia tensor given in a rotated frame, in the body frame.
fn rotate_tensor(r: &[[f64; 3]; 3], i: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut out = [[0.0; 3]; 3];
    for a in 0..3 {
        for b in 0..3 {
            out[a][b] = (0..3)
                .flat_map(|k| (0..3).map(move |l| (k, l)))
                .map(|(k, l)| r[a][k] * i[k][l] * r[b][l])
                .sum();
        }
    }
    out
}

fn xml_escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('"', "&quot;").replace('<', "&lt;").replace('>', "&gt;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2_control;
    use crate::urdf::{self, PackagePath};
    use mujoco_rs::prelude::{MjModel, MjtObjBase};
    use std::path::Path;

    /// A base, an upper arm on a revolute shoulder, a forearm on a continuous elbow, a tool
    /// fixed to the forearm, and a finger that mimics the elbow.
    const ARM: &str = r#"<robot name="arm">
      <link name="base"><inertial><mass value="2"/><inertia ixx="0.1" iyy="0.1" izz="0.1"/></inertial>
        <collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
      <link name="upper"><inertial><origin xyz="0 0 0.25" rpy="0 0.4 0"/><mass value="1"/>
        <inertia ixx="0.02" iyy="0.021" izz="0.002"/></inertial>
        <collision><origin xyz="0 0 0.25"/><geometry><cylinder radius="0.03" length="0.5"/></geometry></collision></link>
      <link name="fore"><inertial><mass value="0.5"/><inertia ixx="0.01" iyy="0.01" izz="0.001"/></inertial></link>
      <link name="tool"><collision><geometry><sphere radius="0.02"/></geometry></collision></link>
      <link name="finger"><inertial><mass value="0.05"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4"/></inertial></link>
      <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
        <origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/><axis xyz="0 1 0"/>
        <limit lower="-1.5" upper="1.5" effort="30" velocity="4"/><dynamics damping="0.5" friction="0.1"/></joint>
      <joint name="elbow" type="continuous"><parent link="upper"/><child link="fore"/>
        <origin xyz="0 0 0.5"/><axis xyz="0 1 0"/><limit effort="10" velocity="6"/></joint>
      <joint name="tool_mount" type="fixed"><parent link="fore"/><child link="tool"/><origin xyz="0 0 0.3"/></joint>
      <joint name="finger" type="prismatic"><parent link="tool"/><child link="finger"/>
        <limit lower="0" upper="0.04" effort="5" velocity="0.1"/><mimic joint="elbow" multiplier="0.01" offset="0.02"/></joint>
    </robot>"#;

    const CONTROL: &str = r#"<ros2_control name="Arm" type="system">
      <joint name="elbow"><command_interface name="effort"/><command_interface name="velocity"/></joint>
      <joint name="shoulder"><command_interface name="effort"><param name="max">25</param></command_interface>
        <command_interface name="position"/></joint>
    </ros2_control>"#;

    fn options(interface: CommandInterface, base: Base) -> Options {
        Options {
            base,
            timestep: 0.002,
            interface,
            position_kp: 50.0,
            position_kv: 2.0,
            velocity_kv: 1.0,
            armature: 0.01,
            floor: true,
            self_collision: true,
            unreadable_collision: Unreadable::Refuse,
            target: None,
        }
    }

    fn compiled(interface: CommandInterface, base: Base) -> Result<MjModel, String> {
        let robot = urdf::parse(ARM, "arm.urdf", Path::new("."), &PackagePath::default())?;
        let hardware = ros2_control::from_text(CONTROL, "arm.xml")?.unwrap();
        let (text, _) = compile(&robot, &hardware, &options(interface, base))?;
        MjModel::from_xml_string(&text).map_err(|e| format!("{e}\n{text}"))
    }

    #[test]
    fn the_compiled_model_has_the_urdfs_joints_limits_and_the_described_actuators() {
        let model = compiled(CommandInterface::Effort, Base::Floating { height: 1.0 }).unwrap();
        let name = |kind, i| model.id_to_name(kind, i).unwrap_or_default().to_string();
        let joints: Vec<String> = (0..model.njnt() as usize).map(|j| name(MjtObjBase::mjOBJ_JOINT, j)).collect();
        assert_eq!(joints, ["floating_base", "shoulder", "elbow", "finger"]);
        let actuators: Vec<String> = (0..model.nu() as usize).map(|a| name(MjtObjBase::mjOBJ_ACTUATOR, a)).collect();
        assert_eq!(actuators, ["elbow", "shoulder"], "the ros2_control description's order");
        assert_eq!(model.actuator_ctrlrange()[0], [-10.0, 10.0], "elbow: the URDF's effort limit");
        assert_eq!(model.actuator_ctrlrange()[1], [-30.0, 25.0], "shoulder: ros2_control's max, the URDF's min");
        assert_eq!(model.jnt_range()[1], [-1.5, 1.5]);
        assert!(model.jnt_limited()[1] && !model.jnt_limited()[2], "a continuous joint has no range");
        assert_eq!(model.jnt_actfrcrange()[1], [-30.0, 30.0]);
        assert_eq!(model.dof_damping()[6], 0.5);
        assert_eq!(model.dof_frictionloss()[6], 0.1);
        assert_eq!(model.neq(), 1, "the mimic");
        // Mass: every link's, the massless tool welded to the forearm.
        let total: f64 = model.body_mass().iter().sum();
        assert!((total - 3.55).abs() < 1e-12, "{total}");
    }

    #[test]
    fn without_self_collision_only_the_floor_touches_the_robot() {
        let robot = urdf::parse(ARM, "arm.urdf", Path::new("."), &PackagePath::default()).unwrap();
        let hardware = ros2_control::from_text(CONTROL, "arm.xml").unwrap().unwrap();
        for self_collision in [true, false] {
            let mut opts = options(CommandInterface::Effort, Base::Fixed);
            opts.self_collision = self_collision;
            let model = MjModel::from_xml_string(&compile(&robot, &hardware, &opts).unwrap().0).unwrap();
            let collide = |a: usize, b: usize| {
                let (t, c) = (model.geom_contype(), model.geom_conaffinity());
                (t[a] & c[b]) != 0 || (t[b] & c[a]) != 0
            };
            let floor = model.name_to_id(MjtObjBase::mjOBJ_GEOM, "floor").unwrap();
            let robot_geoms: Vec<usize> = (0..model.ngeom() as usize).filter(|&g| g != floor).collect();
            assert!(robot_geoms.iter().all(|&g| collide(g, floor)));
            assert_eq!(collide(robot_geoms[0], robot_geoms[1]), self_collision);
        }
    }

    #[test]
    fn a_rotated_inertia_keeps_its_principal_moments() {
        let model = compiled(CommandInterface::Effort, Base::Fixed).unwrap();
        let upper = model.name_to_id(MjtObjBase::mjOBJ_BODY, "upper").unwrap();
        let mut moments = model.body_inertia()[upper];
        moments.sort_by(f64::total_cmp);
        for (got, want) in moments.iter().zip([0.002, 0.02, 0.021]) {
            assert!((got - want).abs() < 1e-12, "{moments:?}");
        }
    }

    #[test]
    fn servos_take_their_gains_and_the_limits_as_their_range() {
        let model = compiled(CommandInterface::Velocity, Base::Fixed);
        let e = model.unwrap_err();
        assert!(e.contains(r#"joint "shoulder": control.command_interface is velocity, but it offers effort, position"#), "{e}");
        let robot = urdf::parse(ARM, "arm.urdf", Path::new("."), &PackagePath::default()).unwrap();
        let position_only = ros2_control::from_text(
            r#"<ros2_control name="A" type="system"><joint name="shoulder"><command_interface name="position"/></joint></ros2_control>"#,
            "a.xml",
        )
        .unwrap()
        .unwrap();
        let (text, _) = compile(&robot, &position_only, &options(CommandInterface::Position, Base::Fixed)).unwrap();
        let model = MjModel::from_xml_string(&text).unwrap();
        assert_eq!(model.actuator_ctrlrange()[0], [-1.5, 1.5]);
        assert_eq!(model.actuator_gainprm()[0][0], 50.0);
        assert_eq!(model.actuator_biasprm()[0][1], -50.0);
        assert_eq!(model.actuator_biasprm()[0][2], -2.0);
        let continuous = ros2_control::from_text(
            r#"<ros2_control name="A" type="system"><joint name="elbow"><command_interface name="position"/></joint></ros2_control>"#,
            "a.xml",
        )
        .unwrap()
        .unwrap();
        let e = compile(&robot, &continuous, &options(CommandInterface::Position, Base::Fixed)).unwrap_err();
        assert!(e.contains(r#"joint "elbow": its position command has no range"#), "{e}");
    }

    #[test]
    fn an_unreadable_collision_mesh_is_refused_or_dropped_and_a_world_root_is_fixed() {
        let dir = std::env::temp_dir().join(format!("liayn_robot_mjcf_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("base.dae"), "<COLLADA/>").unwrap();
        let text = ARM.replace(r#"<box size="0.2 0.2 0.1"/>"#, r#"<mesh filename="base.dae"/>"#);
        let robot = urdf::parse(&text, "arm.urdf", &dir, &PackagePath::default()).unwrap();
        let hardware = ros2_control::from_text(CONTROL, "arm.xml").unwrap().unwrap();
        let mut opts = options(CommandInterface::Effort, Base::Fixed);
        let e = compile(&robot, &hardware, &opts).unwrap_err();
        assert!(e.contains(r#"link "base": collision mesh base.dae is a .dae file, which MuJoCo does not read"#), "{e}");
        opts.unreadable_collision = Unreadable::Drop;
        let (_, notes) = compile(&robot, &hardware, &opts).unwrap();
        assert!(notes.iter().any(|n| n.contains("base.dae") && n.contains("left out")), "{notes:?}");
        // inertia_box: the box MuJoCo's own inertia of a solid box gives back.
        opts.unreadable_collision = Unreadable::InertiaBox;
        let (mjcf, notes) = compile(&robot, &hardware, &opts).unwrap();
        assert!(notes.iter().any(|n| n.contains("\"base\"") && n.contains("box of its inertia")), "{notes:?}");
        let model = MjModel::from_xml_string(&mjcf).unwrap();
        let base = robot.links.iter().find(|l| l.name == "base").unwrap().inertial.clone().unwrap();
        let g = (0..model.ngeom() as usize).find(|&g| model.geom_bodyid()[g] == 1 && model.geom_contype()[g] != 0).unwrap();
        let [a, b, c] = model.geom_size()[g].map(|h| 2.0 * h);
        let m = base.mass;
        let want = [m * (b * b + c * c) / 12.0, m * (a * a + c * c) / 12.0, m * (a * a + b * b) / 12.0];
        let got = [base.inertia[0], base.inertia[3], base.inertia[5]];
        for (w, g) in want.iter().zip(got) {
            assert!((w - g).abs() < 1e-9 * g.max(1e-12), "{want:?} {got:?}");
        }
        // The tool has no <inertial>: nothing to size its box from.
        let bare = ARM.replace(r#"<sphere radius="0.02"/>"#, r#"<mesh filename="base.dae"/>"#);
        let robot_bare = urdf::parse(&bare, "arm.urdf", &dir, &PackagePath::default()).unwrap();
        let e = compile(&robot_bare, &hardware, &opts).unwrap_err();
        assert!(e.contains(r#"link "tool": no <inertial> to size a box from"#), "{e}");
        std::fs::remove_dir_all(&dir).ok();

        let world = ARM.replace(
            "</robot>",
            r#"<link name="world"/><joint name="anchor" type="fixed"><parent link="world"/><child link="base"/></joint></robot>"#,
        );
        let robot = urdf::parse(&world, "arm.urdf", Path::new("."), &PackagePath::default()).unwrap();
        let e = compile(&robot, &hardware, &options(CommandInterface::Effort, Base::Floating { height: 1.0 })).unwrap_err();
        assert!(e.contains("root link is `world`"), "{e}");
        let (text, _) = compile(&robot, &hardware, &options(CommandInterface::Effort, Base::Fixed)).unwrap();
        let model = MjModel::from_xml_string(&text).unwrap();
        assert_eq!(model.njnt(), 3, "no free joint: base welded to the world");
    }
}
