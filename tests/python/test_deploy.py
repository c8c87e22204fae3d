"""`liayn deploy`, the policy as a controller node, against the free-running simulator
(`liayn sim --policy commands --rate 1`, real time, as a robot or mujoco_ros2_control runs)
and against rclpy (the ROS 2 client library on Fast DDS) as the robot's side.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import re
import time

import pytest

from conftest import ROOT

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from test_rclpy import ros  # noqa: E402,F401  (the rclpy node fixture)

HOPPER_JOINTS = ["rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint"]
# The shipped Hopper expert's return in lock-step (the first 10 episodes of its bag).
HOPPER_EXPERT_LOCK_STEP = 3337.3
# Over twice what the hopper returns when it collapses under zero torque (119-149).
ZERO_TORQUE_RETURN_BOUND = 300.0


def level(status) -> int:
    """rclpy gives a `byte` field as a one-byte bytes object."""
    return status.level[0] if isinstance(status.level, bytes) else status.level


def line_of(text: str) -> str:
    return next(line for line in text.splitlines() if line.startswith("summary:"))


def summary(text: str) -> dict[str, str]:
    return dict(kv.split("=", 1) for kv in line_of(text).split()[1:])


def test_the_deployed_expert_drives_the_free_running_simulator(liayn, ros_namespace):
    ns = ros_namespace
    sim = liayn("sim", "--env", "Hopper", "--policy", "commands", "--rate", "1", "--episodes", "2",
                "--ros-args", "-r", f"__ns:={ns}")
    deploy = liayn("deploy", "--env", "Hopper", "--policy", str(ROOT / "experts" / "Hopper"),
                   "--ros-args", "-r", f"__ns:={ns}", "-p", "state_timeout:=0.05")
    # Two episodes of 1000 steps at 8 ms: 16 s of real time, plus discovery.
    assert sim.wait(timeout=60) == 0, sim.stderr()
    deploy.interrupt()
    assert deploy.wait(timeout=15) == 0, deploy.stderr()
    s, d = summary(sim.stdout()), summary(deploy.stdout())
    # The first commands arrive after discovery: a few steps with zero torque first.
    assert int(s["rejected_commands"]) == 0 and int(s["steps_before_first_command"]) < 300, s
    assert int(s["episodes"]) == 2
    # At 125 Hz against an unsynchronised simulator the expert acts on states up to a
    # control period old, a delay that varies with the phase of the two clocks. It hops
    # through most episodes at its lock-step return, but can fall in one (CI saw 1 of 2
    # episodes end at step 441 once; 14 of 14 episodes here held, 8 of them with both cores
    # busy). So: one episode at the expert's lock-step return shows the loop holds the gait,
    # and neither episode may be a zero-torque collapse (Gymnasium's Hopper-v4 with zero
    # action returns 119-149, seeds 0-2), which is what a broken loop gives.
    returns = [float(r) for r in s["returns"].split(",")]
    report = f"sim: {line_of(sim.stdout())}\ndeploy: {line_of(deploy.stdout())}"
    assert max(returns) > 0.8 * HOPPER_EXPERT_LOCK_STEP, report
    assert min(returns) > ZERO_TORQUE_RETURN_BOUND, report
    assert abs(float(d["period_mean_ms"]) - 8.0) < 0.5, d
    assert float(d["latency_mean_ms"]) < 8.0 + 5.0, d


def test_the_watchdog_holds_a_safe_command_and_warns(liayn, ros, ros_namespace):  # noqa: F811
    ns = ros_namespace
    statuses, commands = [], []
    ros.create_subscription(DiagnosticArray, "/diagnostics", statuses.append, 50)
    ros.create_subscription(Float64MultiArray, f"{ns}/commands", commands.append, 50)
    states = ros.create_publisher(JointState, f"{ns}/joint_states", 10)
    deploy = liayn("deploy", "--env", "Hopper", "--policy", str(ROOT / "experts" / "Hopper"),
                   "--ros-args", "-r", f"__ns:={ns}", "-p", "state_timeout:=0.1", "-p", "diagnostics_period:=0.5")
    name = f"{ns}/deploy: control loop"

    def mine():
        return [s for a in statuses for s in a.status if s.name == name]

    # Before any joint state: waiting, WARN, and (effort interface) zero torques.
    assert ros.spin_until(lambda: mine() and commands, 30), deploy.stderr()
    assert level(mine()[0]) == 1 and all(v == 0.0 for v in commands[-1].data)

    # States at 100 Hz (a standing hopper): the policy's commands, and an OK status.
    def publish_for(seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            states.publish(JointState(name=HOPPER_JOINTS, position=[0.0, 1.25, 0.0, 0.0, 0.0, 0.0],
                                      velocity=[0.0] * 6, effort=[0.0] * 6))
            ros.spin_until(lambda: False, 0.01)

    publish_for(2.0)
    assert any(level(s) == 0 for s in mine()), [(level(s), s.message) for s in mine()]
    assert any(v != 0.0 for v in commands[-1].data), commands[-1].data
    assert len(commands[-1].data) == 3

    # The states stop: within the timeout (plus a tick) the command is zero and a WARN is out.
    stopped = time.monotonic()
    n = len(mine())
    assert ros.spin_until(lambda: any(level(s) == 1 for s in mine()[n:]), 5), deploy.stderr()
    assert time.monotonic() - stopped < 1.0
    assert ros.spin_until(lambda: all(v == 0.0 for v in commands[-1].data), 2)
    warn = next(s for s in mine()[n:] if level(s) == 1)
    assert "stale" in warn.message, warn.message
    keys = {kv.key for kv in warn.values}
    assert {"period_mean_ms", "jitter_std_ms", "jitter_max_ms", "latency_mean_ms", "stale_ticks"} <= keys, keys
    assert deploy.wait_for_stderr("holding the safe command", 5), deploy.stderr()
    deploy.interrupt()
    assert deploy.wait(timeout=15) == 0, deploy.stderr()
    d = summary(deploy.stdout())
    assert int(d["stale_ticks"]) > 0 and int(d["commands"]) > 200, d
    assert re.match(r"[0-9.]+", d["jitter_max_ms"])
