"""The rclpy side of the scripted demonstrators (scripted_arm.py, scripted_reacher.py): a
node that answers each `sensor_msgs/JointState` on `joint_states` with the commands a
control law computes from it, as a `std_msgs/Float64MultiArray` on a ros2_control forward
controller's command topic, until Ctrl-C or `--seconds`.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Callable, Optional, Sequence


def run(node_name: str, command_topic: str, answer: Callable[[object], Optional[Sequence[float]]],
        seconds: float, ros_args: list[str]) -> int:
    """Spins the node; `answer(joint_state)` gives the command, or None (with the reason
    logged through `node.get_logger()`, passed as its second argument) for a state it
    cannot answer. Prints `summary: answered=N` at the end."""
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    rclpy.init(args=[sys.argv[0], *ros_args])
    node = rclpy.create_node(node_name)
    commands = node.create_publisher(Float64MultiArray, command_topic, 10)
    answered = [0]

    def on_state(msg: JointState) -> None:
        command = answer(msg, node.get_logger())
        if command is None:
            return
        commands.publish(Float64MultiArray(data=list(command)))
        answered[0] += 1

    node.create_subscription(JointState, "joint_states", on_state, 10)
    end = time.monotonic() + seconds if seconds > 0 else math.inf
    try:
        while rclpy.ok() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        pass
    node.get_logger().info(f"answered {answered[0]} joint states")
    print(f"summary: answered={answered[0]}")
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def positions(msg, names: Sequence[str], field: str = "position") -> Optional[list[float]]:
    """The values of `field` for the joints `names` of a JointState, in that order; None
    when one is missing."""
    at = {n: i for i, n in enumerate(msg.name)}
    values = getattr(msg, field)
    try:
        return [values[at[n]] for n in names]
    except (KeyError, IndexError):
        return None
