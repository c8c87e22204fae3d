//! How a controller's commands line up with a task's actions: ros2_control's forward
//! command controllers take one value per joint of their `joints` parameter, in that
//! order, while the task's action has one entry per actuator. Each actuator's entry is the
//! command of the joint it drives.

use crate::Env;

/// The correspondence between command entries (per joint) and action entries (per actuator).
#[derive(Debug, Clone, PartialEq)]
pub struct CommandLayout {
    /// The joints of the command's entries, in order.
    pub joints: Vec<String>,
    /// For each action entry, the command entry it takes.
    entry_of_action: Vec<usize>,
}

impl CommandLayout {
    /// With `command_joints` empty: the actuators' joints in action order (an actuator on a
    /// tendon or site is called by its own name), a command being the action itself. Otherwise
    /// every actuator's joint must be among `command_joints`; others are allowed (a controller
    /// may drive more joints than the task does) and are not part of the action.
    pub fn new(env: &Env, command_joints: &[String]) -> Result<CommandLayout, String> {
        let joints_of_actuators = env.actuator_joint_names();
        if command_joints.is_empty() {
            let joints = joints_of_actuators
                .into_iter()
                .zip(env.actuator_names())
                .map(|(j, a)| j.unwrap_or_else(|| a.clone()))
                .collect();
            return Ok(CommandLayout {
                joints,
                entry_of_action: (0..env.spec().act_dim).collect(),
            });
        }
        let mut entry_of_action = Vec::new();
        for (joint, actuator) in joints_of_actuators.into_iter().zip(env.actuator_names()) {
            let found = joint.as_ref().and_then(|j| command_joints.iter().position(|c| c == j));
            match found {
                Some(i) => entry_of_action.push(i),
                None => {
                    return Err(format!(
                        "the joint of actuator {actuator:?} ({}) is not among the command joints ({})",
                        joint.map_or("it drives no joint".to_string(), |j| format!("{j:?}")),
                        command_joints.join(", ")
                    ))
                }
            }
        }
        Ok(CommandLayout {
            joints: command_joints.to_vec(),
            entry_of_action,
        })
    }

    /// The command joint each action entry takes, in action order.
    pub fn command_joints_of_actions(&self) -> Vec<&str> {
        self.entry_of_action.iter().map(|&i| self.joints[i].as_str()).collect()
    }

    /// The command joints no actuator drives (a command from the task's action cannot
    /// carry them).
    pub fn undriven(&self) -> Vec<&str> {
        (0..self.joints.len())
            .filter(|i| !self.entry_of_action.contains(i))
            .map(|i| self.joints[i].as_str())
            .collect()
    }

    /// A command's entries for the action's actuators, in action order, or why it cannot
    /// be one (wrong length, non-finite). That is the action itself unless the task's
    /// action is a delta; then [`Env::action_of_command`] makes it one.
    pub fn action_of(&self, command: &[f64]) -> Result<Vec<f64>, String> {
        if command.len() != self.joints.len() {
            return Err(format!(
                "{} values, expected {} ({})",
                command.len(),
                self.joints.len(),
                self.joints.join(", ")
            ));
        }
        if let Some(i) = command.iter().position(|v| !v.is_finite()) {
            return Err(format!("entry {i} ({}) is {}", self.joints[i], command[i]));
        }
        Ok(self.entry_of_action.iter().map(|&i| command[i]).collect())
    }

    /// The command holding these entries (one per action entry, as the actuators take them:
    /// [`Env::command_of_action`] for a delta action); entries of undriven joints are 0.
    pub fn command_of(&self, action: &[f64]) -> Vec<f64> {
        let mut command = vec![0.0; self.joints.len()];
        for (&i, &a) in self.entry_of_action.iter().zip(action) {
            command[i] = a;
        }
        command
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn commands_and_actions_meet_at_the_actuators_joints() {
        let env = Env::new("Hopper", 0).unwrap();
        let default = CommandLayout::new(&env, &[]).unwrap();
        assert_eq!(default.joints, ["thigh_joint", "leg_joint", "foot_joint"]);
        assert_eq!(default.action_of(&[1.0, 2.0, 3.0]).unwrap(), [1.0, 2.0, 3.0]);

        let layout = CommandLayout::new(&env, &names(&["foot_joint", "rootx", "thigh_joint", "leg_joint"])).unwrap();
        assert_eq!(layout.action_of(&[3.0, 9.0, 1.0, 2.0]).unwrap(), [1.0, 2.0, 3.0]);
        assert_eq!(layout.command_of(&[1.0, 2.0, 3.0]), [3.0, 0.0, 1.0, 2.0]);
        assert_eq!(layout.undriven(), ["rootx"]);
        assert!(layout.action_of(&[1.0, 2.0]).unwrap_err().contains("expected 4"));
        assert!(layout
            .action_of(&[1.0, f64::NAN, 1.0, 1.0])
            .unwrap_err()
            .contains("rootx"));

        let err = CommandLayout::new(&env, &names(&["foot_joint", "thigh_joint"])).unwrap_err();
        assert!(err.contains("\"leg_joint\""), "{err}");
    }
}
