#!/usr/bin/env python3
"""A scripted reaching controller for the Panda of tasks/robots/panda.yaml, as a ROS 2 node
in rclpy: it answers each `sensor_msgs/JointState` on `joint_states` with the position
commands of a damped least-squares step of the hand's tool centre point towards the target,
as a `std_msgs/Float64MultiArray` on `forward_position_controller/commands` (the seven arm
joints, in order): what a ros2_control forward position controller takes. The kinematics
come from the MJCF liayn compiled from the URDF (`liayn envs --mjcf tasks/robots/panda.yaml`),
read with MuJoCo's Python bindings. The demonstrator of launch_scripts/example_own_robot.sh's
Panda run.

    .venv/bin/python launch_scripts/scripted_arm.py --mjcf panda.xml [--seconds S] [--ros-args ...]
"""

from __future__ import annotations

import argparse
import sys

import mujoco
import numpy as np

ARM = [f"panda_joint{k}" for k in range(1, 8)]
TARGET = ["target_x", "target_y", "target_z"]
GAIN = 0.3        # the share of the remaining Cartesian error asked for in one 20 ms step
DAMPING = 0.05    # the least squares' damping (m), keeps the step bounded near singularities
MAX_STEP = 0.08   # rad per joint and step
MAX_LEAD = 0.1    # rad: how far a command may run ahead of the measured position


class ReachController:
    """`command(q, target)`: the arm's next joint targets, from its joint positions and the
    target's offsets on its slides. The step goes onto the last command, not onto the
    measured position, which gravity holds below the command: an integral action, so the
    hand reaches the target instead of stopping where the servos' sag balances the step. The
    integral is kept within MAX_LEAD of the measured position (anti-windup): a servo at its
    effort limit cannot follow, and a target a radian ahead of a real arm is a hazard. A
    new target (a new episode) starts again from the measured position."""

    def __init__(self, mjcf_text: str):
        self.model = mujoco.MjModel.from_xml_string(mjcf_text)
        self.data = mujoco.MjData(self.model)
        self.arm_q = [self.model.joint(n).qposadr[0] for n in ARM]
        self.arm_v = [self.model.joint(n).dofadr[0] for n in ARM]
        self.tcp = self.model.body("panda_hand_tcp").id
        self.centre = self.model.body("target").pos.copy()
        self.last_command = None
        self.last_target = None

    def command(self, q: np.ndarray, target_offset: np.ndarray) -> np.ndarray:
        self.data.qpos[self.arm_q] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        error = self.centre + target_offset - self.data.xpos[self.tcp]
        jac = np.zeros((3, self.model.nv))
        mujoco.mj_jacBody(self.model, self.data, jac, None, self.tcp)
        j = jac[:, self.arm_v]
        dq = j.T @ np.linalg.solve(j @ j.T + DAMPING**2 * np.eye(3), GAIN * error)
        limits = self.model.jnt_range[[self.model.joint(n).id for n in ARM]]
        if self.last_target is None or np.abs(target_offset - self.last_target).max() > 1e-9:
            self.last_command = q.copy()
        self.last_target = target_offset.copy()
        command = np.clip(self.last_command + np.clip(dq, -MAX_STEP, MAX_STEP), q - MAX_LEAD, q + MAX_LEAD)
        self.last_command = np.clip(command, limits[:, 0], limits[:, 1])
        return self.last_command


def main() -> int:
    from scripted_node import positions, run

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mjcf", required=True, help="the compiled model (liayn envs --mjcf TASK)")
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: on Ctrl-C)")
    args, ros_args = parser.parse_known_args()
    controller = ReachController(open(args.mjcf).read())

    def answer(msg, logger):
        q, target = positions(msg, ARM), positions(msg, TARGET)
        if q is None or target is None:
            logger.error(f"joint state without the arm's and the target's joints: {list(msg.name)}")
            return None
        return controller.command(np.array(q), np.array(target)).tolist()

    return run("scripted_arm", "forward_position_controller/commands", answer, args.seconds, ros_args)


if __name__ == "__main__":
    sys.exit(main())
