//! A robot's controller_manager parameters file (the `controllers.yaml` a ros2_control
//! launch passes to `ros2_control_node`), as a task file's `control.controllers` names it:
//! the manager's `update_rate` and one controller's joints and command interface.
//!
//! ```yaml
//! controller_manager:
//!   ros__parameters:
//!     update_rate: 50
//!     arm_controller:
//!       type: position_controllers/JointGroupPositionController
//! arm_controller:
//!   ros__parameters:
//!     joints: [joint1, joint2]
//! ```
//!
//! Node keys are read as ROS writes them: `name`, `/name`, or with the `/**/` wildcard
//! (`/**/name`). The controller's interface comes from its type: the JointGroup
//! position, velocity and effort controllers name it, a `ForwardCommandController` takes
//! `interface_name`, and a `JointTrajectoryController` takes `command_interfaces`, of which
//! liayn commands one.

use serde_yaml_ng::{Mapping, Value};

/// What a task takes from the file: the manager's rate and the controller's joints and
/// command interface.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerSpec {
    pub update_rate: Option<f64>,
    pub joints: Vec<String>,
    /// `position`, `velocity` or `effort` (a ros2_control command interface's name).
    pub interface: &'static str,
    /// The controller's `type`.
    pub kind: String,
}

/// The node `name`'s `ros__parameters` in the file's top-level map.
fn node_params<'a>(top: &'a Mapping, name: &str) -> Option<&'a Mapping> {
    [name.to_string(), format!("/{name}"), format!("/**/{name}")]
        .iter()
        .find_map(|k| top.get(Value::String(k.clone())))
        .and_then(|v| v.get("ros__parameters"))
        .and_then(Value::as_mapping)
}

fn interface_named(name: &str, key: &str, source: &str) -> Result<&'static str, String> {
    match name {
        "position" => Ok("position"),
        "velocity" => Ok("velocity"),
        "effort" => Ok("effort"),
        other => Err(format!("{source}: {key}: {other:?} is not a command interface liayn drives (position, velocity or effort)")),
    }
}

/// `controller`'s spec in the controller_manager file `text` (read from `source`).
pub fn read(text: &str, source: &str, controller: &str) -> Result<ControllerSpec, String> {
    let doc: Value = serde_yaml_ng::from_str(text).map_err(|e| format!("{source}: not YAML: {e}"))?;
    let top = doc.as_mapping().ok_or_else(|| format!("{source}: expected a map of nodes' parameters"))?;
    let manager = node_params(top, "controller_manager")
        .ok_or_else(|| format!("{source}: no controller_manager: ros__parameters: (the manager's parameters)"))?;
    let update_rate = match manager.get("update_rate") {
        None => None,
        Some(v) => match v.as_f64() {
            Some(r) if r > 0.0 => Some(r),
            _ => return Err(format!("{source}: controller_manager update_rate must be a number > 0, not {v:?}")),
        },
    };
    let declared: Vec<String> = manager
        .iter()
        .filter(|(_, v)| v.get("type").is_some())
        .filter_map(|(k, _)| k.as_str().map(str::to_string))
        .collect();
    let kind = manager
        .get(controller)
        .and_then(|c| c.get("type"))
        .and_then(Value::as_str)
        .ok_or_else(|| {
            format!(
                "{source}: the controller_manager declares no controller {controller:?} (with a type); it declares: {}",
                if declared.is_empty() { "none".to_string() } else { declared.join(", ") }
            )
        })?
        .to_string();
    const SUPPORTED: [&str; 5] = [
        "position_controllers/JointGroupPositionController",
        "velocity_controllers/JointGroupVelocityController",
        "effort_controllers/JointGroupEffortController",
        "forward_command_controller/ForwardCommandController",
        "joint_trajectory_controller/JointTrajectoryController",
    ];
    if !SUPPORTED.contains(&kind.as_str()) {
        return Err(format!(
            "{source}: controller {controller:?} is a {kind}; liayn's commands suit the JointGroup position, velocity \
             and effort controllers, a ForwardCommandController or a JointTrajectoryController"
        ));
    }
    let params = node_params(top, controller)
        .ok_or_else(|| format!("{source}: no {controller}: ros__parameters: (the controller's joints)"))?;
    let joints: Vec<String> = params
        .get("joints")
        .and_then(Value::as_sequence)
        .map(|s| s.iter().map(|j| j.as_str().map(str::to_string)).collect::<Option<Vec<_>>>())
        .flatten()
        .filter(|j| !j.is_empty())
        .ok_or_else(|| format!("{source}: {controller}: joints must be a list of joint names"))?;
    let key = |k: &str| format!("{controller}.{k}");
    let interface = match kind.as_str() {
        "position_controllers/JointGroupPositionController" => "position",
        "velocity_controllers/JointGroupVelocityController" => "velocity",
        "effort_controllers/JointGroupEffortController" => "effort",
        "forward_command_controller/ForwardCommandController" => {
            let name = params
                .get("interface_name")
                .and_then(Value::as_str)
                .ok_or_else(|| format!("{source}: {}: a ForwardCommandController needs interface_name", key("interface_name")))?;
            interface_named(name, &key("interface_name"), source)?
        }
        "joint_trajectory_controller/JointTrajectoryController" => {
            let list: Vec<&str> = params
                .get("command_interfaces")
                .and_then(Value::as_sequence)
                .map(|s| s.iter().filter_map(Value::as_str).collect())
                .unwrap_or_default();
            match list.as_slice() {
                [one] => interface_named(one, &key("command_interfaces"), source)?,
                _ => {
                    return Err(format!(
                        "{source}: {}: liayn commands one interface per joint; give one of position, velocity, effort (got {list:?})",
                        key("command_interfaces")
                    ))
                }
            }
        }
        other => unreachable!("{other} is among the supported types checked above"),
    };
    Ok(ControllerSpec { update_rate, joints, interface, kind })
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "\
/**/controller_manager:
  ros__parameters:
    update_rate: 100
    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster
    arm_controller:
      type: forward_command_controller/ForwardCommandController
    trajectory_controller:
      type: joint_trajectory_controller/JointTrajectoryController
arm_controller:
  ros__parameters:
    joints: [shoulder, elbow]
    interface_name: position
trajectory_controller:
  ros__parameters:
    joints: [elbow]
    command_interfaces: [velocity]
    state_interfaces: [position, velocity]
";

    #[test]
    fn the_rate_joints_and_interface_of_a_controller() {
        let arm = read(FILE, "c.yaml", "arm_controller").unwrap();
        assert_eq!(arm.update_rate, Some(100.0));
        assert_eq!(arm.joints, ["shoulder", "elbow"]);
        assert_eq!(arm.interface, "position");
        let traj = read(FILE, "c.yaml", "trajectory_controller").unwrap();
        assert_eq!((traj.joints.as_slice(), traj.interface), (&["elbow".to_string()][..], "velocity"));
    }

    #[test]
    fn what_liayn_cannot_command_is_refused_with_the_key_named() {
        let e = read(FILE, "c.yaml", "leg_controller").unwrap_err();
        assert!(e.contains("no controller \"leg_controller\"") && e.contains("arm_controller"), "{e}");
        let e = read(FILE, "c.yaml", "joint_state_broadcaster").unwrap_err();
        assert!(e.contains("JointStateBroadcaster"), "{e}");
        let e = read(&FILE.replace("interface_name: position", "interface_name: torque"), "c.yaml", "arm_controller").unwrap_err();
        assert!(e.contains("arm_controller.interface_name") && e.contains("torque"), "{e}");
        let e = read(&FILE.replace("[velocity]", "[position, velocity]"), "c.yaml", "trajectory_controller").unwrap_err();
        assert!(e.contains("command_interfaces"), "{e}");
        let e = read("arm_controller: {}", "c.yaml", "arm_controller").unwrap_err();
        assert!(e.contains("no controller_manager"), "{e}");
    }
}
