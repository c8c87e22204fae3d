#!/usr/bin/env python3
"""A scripted controller for Gymnasium's reacher (tasks/gym_reacher.yaml), as a ROS 2 node
in rclpy: it answers each `sensor_msgs/JointState` on `joint_states` with the effort
commands of a Jacobian-transpose PD law towards the target, as a `std_msgs/Float64MultiArray`
on `forward_effort_controller/commands` (joints `joint0`, `joint1`), what a ros2_control
forward effort controller takes. The demonstrator of launch_scripts/example_own_robot.sh.

    .venv/bin/python launch_scripts/scripted_reacher.py [--seconds S] [--ros-args ...]
"""

from __future__ import annotations

import argparse
import math
import sys

from scripted_node import positions, run

# reacher.xml: links of 0.1 m and 0.11 m (to the fingertip); the target body sits at
# (0.1, -0.1) and moves with its slides target_x, target_y.
LINKS = (0.1, 0.11)
TARGET_ORIGIN = (0.1, -0.1)
KP, KD = 2.0, 0.02


def control(q0: float, q1: float, qd0: float, qd1: float, tx: float, ty: float) -> list[float]:
    s0, c0, s01, c01 = math.sin(q0), math.cos(q0), math.sin(q0 + q1), math.cos(q0 + q1)
    tip = (LINKS[0] * c0 + LINKS[1] * c01, LINKS[0] * s0 + LINKS[1] * s01)
    ex, ey = KP * (TARGET_ORIGIN[0] + tx - tip[0]), KP * (TARGET_ORIGIN[1] + ty - tip[1])
    # J^T e - kd qd, J the fingertip's Jacobian in the plane.
    t0 = (-LINKS[0] * s0 - LINKS[1] * s01) * ex + (LINKS[0] * c0 + LINKS[1] * c01) * ey - KD * qd0
    t1 = -LINKS[1] * s01 * ex + LINKS[1] * c01 * ey - KD * qd1
    return [max(-1.0, min(1.0, t0)), max(-1.0, min(1.0, t1))]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: on Ctrl-C)")
    args, ros_args = parser.parse_known_args()

    def answer(msg, logger):
        q = positions(msg, ("joint0", "joint1", "target_x", "target_y"))
        qd = positions(msg, ("joint0", "joint1"), "velocity")
        if q is None or qd is None:
            logger.error(f"joint state without the reacher's joints: {list(msg.name)}")
            return None
        return control(q[0], q[1], qd[0], qd[1], q[2], q[3])

    return run("scripted_reacher", "forward_effort_controller/commands", answer, args.seconds, ros_args)


if __name__ == "__main__":
    sys.exit(main())
