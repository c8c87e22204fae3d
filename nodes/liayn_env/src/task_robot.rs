//! A task file whose `model:` is a URDF: its `robot:` section, and the MJCF compiled from
//! the URDF with the actuators of the robot's ros2_control description.
//!
//! ```yaml
//! model: ${ROBOTS}/go2_description/urdf/go2.urdf
//! robot:
//!   base: floating               # floating (free joint `floating_base`, over a floor) | fixed
//!   base_height: 0.45            # floating: the root link's start height (m)
//!   package_paths: [${ROBOTS}/..]  # where package://NAME resolves (DIR/NAME), before
//!                                # AMENT_PREFIX_PATH's share/ and ROS_PACKAGE_PATH
//!   ros2_control: go2.ros2_control.xml   # optional: the hardware description, else the
//!                                # URDF's own <ros2_control>, else actuated_joints, else
//!                                # its <transmission> elements
//!   actuated_joints: all         # without a description: `all` movable joints, or a list
//!   timestep: 0.002              # the physics step (s)
//!   servo: {kp: 40, kv: 1}       # position servos: stiffness, damping; velocity servos: kv
//!   armature: 0.0                # rotor inertia added to every movable joint
//!   floor: true
//!   self_collision: true         # false: only the world (the floor) touches the robot
//!   unreadable_collision: refuse # or drop, or inertia_box: a collision mesh MuJoCo cannot read (.dae)
//!   target: [0.5, 0.0, 0.4]      # optional: a body `target` on slides target_x/y/z there
//! ```

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::robot_mjcf::{self, Base, Options, Unreadable};
use crate::ros2_control::{self, CommandSpec, Hardware, HardwareJoint};
use crate::urdf::{self, PackagePath, Robot};
use crate::CommandInterface;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RobotText {
    base: BaseText,
    base_height: Option<f64>,
    #[serde(default)]
    package_paths: Vec<String>,
    ros2_control: Option<String>,
    actuated_joints: Option<JointSelection>,
    #[serde(default = "default_timestep")]
    timestep: f64,
    servo: Option<ServoText>,
    #[serde(default)]
    armature: f64,
    #[serde(default = "yes")]
    floor: bool,
    #[serde(default = "yes")]
    self_collision: bool,
    #[serde(default)]
    unreadable_collision: UnreadableText,
    target: Option<[f64; 3]>,
}

fn default_timestep() -> f64 {
    0.002
}

fn yes() -> bool {
    true
}

#[derive(Deserialize, Clone, Copy)]
#[serde(rename_all = "snake_case")]
enum BaseText {
    Floating,
    Fixed,
}

#[derive(Deserialize, Default, Clone, Copy)]
#[serde(rename_all = "snake_case")]
enum UnreadableText {
    #[default]
    Refuse,
    Drop,
    InertiaBox,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum JointSelection {
    Keyword(String),
    Names(Vec<String>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ServoText {
    #[serde(default)]
    kp: f64,
    #[serde(default)]
    kv: f64,
}

/// Whether a task's `model:` names a URDF.
pub(crate) fn is_urdf(model: &Path) -> bool {
    model.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("urdf"))
}

/// The compiled MJCF text, and notes on what was left out.
pub(crate) fn compile(
    urdf_path: &Path,
    text: Option<&RobotText>,
    task_dir: &Path,
    interface: CommandInterface,
    expand: impl Fn(&str) -> Result<String, String>,
) -> Result<(String, Vec<String>), String> {
    let text = text.ok_or(
        "robot: the model is a URDF, so the task file needs a `robot:` section (at least `base: floating` \
         or `base: fixed`; docs/robots.md)",
    )?;
    let roots = text
        .package_paths
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let dir = task_dir.join(expand(p).map_err(|e| format!("robot.package_paths[{k}]: {e}"))?);
            Ok(dir.canonicalize().unwrap_or(dir))
        })
        .collect::<Result<Vec<PathBuf>, String>>()?;
    let packages = PackagePath::with_ros_environment(roots);
    // Read once: the robot and its `<ros2_control>` come from the same text.
    let (robot, urdf_text) = urdf::read(urdf_path, &packages)?;
    let hardware = hardware(&robot, (urdf_path, &urdf_text), text, task_dir, interface)?;
    let base = match text.base {
        BaseText::Fixed => Base::Fixed,
        BaseText::Floating => Base::Floating {
            height: text
                .base_height
                .ok_or("robot.base_height: a floating base needs its start height (m)")?,
        },
    };
    if !(text.timestep > 0.0 && text.timestep.is_finite()) {
        return Err(format!("robot.timestep: {} is not a positive time step", text.timestep));
    }
    let servo = text.servo.as_ref();
    let needs_gain = match interface {
        CommandInterface::Position => servo.is_none_or(|s| s.kp <= 0.0).then_some("kp"),
        CommandInterface::Velocity => servo.is_none_or(|s| s.kv <= 0.0).then_some("kv"),
        CommandInterface::Effort => None,
    };
    if let Some(gain) = needs_gain {
        return Err(format!(
            "robot.servo.{gain}: {} servos need a positive gain (e.g. servo: {{kp: 40, kv: 1}})",
            interface.as_str()
        ));
    }
    let options = Options {
        base,
        timestep: text.timestep,
        interface,
        position_kp: servo.map_or(0.0, |s| s.kp),
        position_kv: servo.map_or(0.0, |s| s.kv),
        velocity_kv: servo.map_or(0.0, |s| s.kv),
        armature: text.armature,
        floor: text.floor,
        self_collision: text.self_collision,
        unreadable_collision: match text.unreadable_collision {
            UnreadableText::Refuse => Unreadable::Refuse,
            UnreadableText::Drop => Unreadable::Drop,
            UnreadableText::InertiaBox => Unreadable::InertiaBox,
        },
        target: text.target,
    };
    robot_mjcf::compile(&robot, &hardware, &options)
}

/// The driven joints: the named ros2_control file, the URDF's own `<ros2_control>`, the
/// task file's `actuated_joints`, or the URDF's `<transmission>` elements, in that order.
fn hardware(
    robot: &Robot,
    (urdf_path, urdf_text): (&Path, &str),
    text: &RobotText,
    task_dir: &Path,
    interface: CommandInterface,
) -> Result<Hardware, String> {
    let read = |path: &Path| std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()));
    if let Some(file) = &text.ros2_control {
        let path = task_dir.join(file);
        let described = ros2_control::from_text(&read(&path)?, &path.display().to_string())?;
        return described.ok_or_else(|| format!("robot.ros2_control: {} holds no <ros2_control> element", path.display()));
    }
    let source = urdf_path.display().to_string();
    if let Some(described) = ros2_control::from_text(urdf_text, &source)? {
        return Ok(described);
    }
    if let Some(selection) = &text.actuated_joints {
        let movable = robot.movable_joints();
        let names: Vec<String> = match selection {
            JointSelection::Keyword(k) if k == "all" => {
                // A mimic joint follows another; it has no motor of its own.
                let mimics: Vec<&str> =
                    robot.joints.iter().filter(|j| j.mimic.is_some()).map(|j| j.name.as_str()).collect();
                movable.iter().filter(|j| !mimics.contains(j)).map(|j| j.to_string()).collect()
            }
            JointSelection::Keyword(k) => return Err(format!("robot.actuated_joints: {k:?}: say `all` or list joint names")),
            JointSelection::Names(names) => names.clone(),
        };
        let joints = names
            .into_iter()
            .map(|name| HardwareJoint {
                name,
                command_interfaces: vec![CommandSpec {
                    name: interface.as_str().to_string(),
                    min: None,
                    max: None,
                }],
                state_interfaces: vec!["position".into(), "velocity".into()],
            })
            .collect();
        return Ok(Hardware {
            joints,
            source: "robot.actuated_joints".into(),
        });
    }
    ros2_control::from_transmissions(&urdf_text, &source)?.ok_or_else(|| {
        format!(
            "robot: {source} has no <ros2_control> or <transmission>, and the task file names neither \
             robot.ros2_control nor robot.actuated_joints: nothing says which joints are driven"
        )
    })
}
