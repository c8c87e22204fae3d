"""The README's own-robot example end to end (launch_scripts/example_own_robot.sh), at a
small budget: a scripted controller in rclpy drives Gymnasium's reacher under its task file
in the free-running simulator, `liayn record` records its joint states and commands, `liayn
bag convert` makes demonstrations, SAM trains from them, and `liayn deploy` runs the result.
The recording is read back by `rosbags`.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import math
import os
import re
import subprocess

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from conftest import ROOT, next_domain_id

pytest.importorskip("rclpy")
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def test_own_robot_example_from_demonstrations_to_deployment(tmp_path):
    out = tmp_path / "example"
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id()))
    run = subprocess.run(["bash", str(ROOT / "launch_scripts" / "example_own_robot.sh"), str(out), "4", "1500"],
                         capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
    assert run.returncode == 0, run.stdout + run.stderr

    # The recording: the controller's commands as rclpy sent them, decoded by rosbags from
    # the schemas the recorder stored.
    with AnyReader([out / "plain"], default_typestore=TYPESTORE) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {"/reacher/joint_states": "sensor_msgs/msg/JointState",
                         "/reacher/forward_effort_controller/commands": "std_msgs/msg/Float64MultiArray"}, types
        counts = {c.topic: c.msgcount for c in reader.connections}
        commands = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                    if c.topic.endswith("/commands")]
    assert counts["/reacher/joint_states"] >= 4 * 50 and len(commands) >= 4 * 50, counts
    assert all(len(c.data) == 2 and all(-1 <= v <= 1 for v in c.data) for c in commands)

    # The demonstrations: whole episodes split at the simulator's pauses.
    convert = (out / "convert.log").read_text()
    episodes = int(re.search(r"-> (\d+) episodes", convert).group(1))
    assert episodes >= 4, convert
    assert "joint0 <- joint0" in convert and "joint1 <- joint1" in convert, convert

    # The report: the scripted controller beats doing nothing; the deploy node drove the
    # robot. 1500 env steps of SAM are too few to learn the reacher (the README's table has
    # the budgets that do), so the test asserts what this budget can show: the deployed
    # policy's commands reached the robot and moved it otherwise than zero commands did on
    # the same episodes (here -40 against -7.4), and every one was a number.
    report = (out / "report.txt").read_text()
    m = re.search(r"scripted controller ([-0-9.]+), imitation deployed ([-0-9.]+), zero commands ([-0-9.]+)", report)
    assert m, report
    scripted, deployed, zero = map(float, m.groups())
    assert scripted > zero + 0.5, report
    assert math.isfinite(deployed) and abs(deployed - zero) > 0.5, report
    assert re.search(r"bad_ticks=0 bad_states=0", report), report
    assert re.search(r"commands=(\d+)", report) and int(re.search(r"commands=(\d+)", report).group(1)) > 100, report
