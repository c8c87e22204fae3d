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
import time

import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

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
    rclpy.init(args=[sys.argv[0], *ros_args])
    node = rclpy.create_node("scripted_reacher")
    commands = node.create_publisher(Float64MultiArray, "forward_effort_controller/commands", 10)
    answered = [0]

    def on_state(msg: JointState) -> None:
        at = {n: i for i, n in enumerate(msg.name)}
        try:
            q0, q1, tx, ty = (msg.position[at[n]] for n in ("joint0", "joint1", "target_x", "target_y"))
            qd0, qd1 = (msg.velocity[at[n]] for n in ("joint0", "joint1"))
        except (KeyError, IndexError):
            node.get_logger().error(f"joint state without the reacher's joints: {list(msg.name)}")
            return
        commands.publish(Float64MultiArray(data=control(q0, q1, qd0, qd1, tx, ty)))
        answered[0] += 1

    node.create_subscription(JointState, "joint_states", on_state, 10)
    end = time.monotonic() + args.seconds if args.seconds > 0 else math.inf
    try:
        while rclpy.ok() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    print(f"summary: answered={answered[0]}")
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
