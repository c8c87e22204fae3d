"""`liayn deploy`, the policy as a controller node, against the free-running simulator
(`liayn sim --policy commands --rate 1`, real time, as a robot or mujoco_ros2_control runs)
and against rclpy (the ROS 2 client library on Fast DDS) as the robot's side: the watchdog,
bad joint states mid-run, and SIGTERM/SIGINT, each ending with the safe command on the
command topic within one control period.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import re
import signal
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
    sim = liayn("sim", "--env", "Hopper", "--policy", "commands", "--rate", "1", "--episodes", "3",
                "--ros-args", "-r", f"__ns:={ns}")
    deploy = liayn("deploy", "--env", "Hopper", "--policy", str(ROOT / "experts" / "Hopper"),
                   "--ros-args", "-r", f"__ns:={ns}", "-p", "state_timeout:=0.05")
    # Three episodes of 1000 steps at 8 ms: 24 s of real time, plus discovery.
    assert sim.wait(timeout=60) == 0, sim.stderr()
    deploy.interrupt()
    assert deploy.wait(timeout=15) == 0, deploy.stderr()
    s, d = summary(sim.stdout()), summary(deploy.stdout())
    # The first commands arrive after discovery: a few steps with zero torque first.
    assert int(s["rejected_commands"]) == 0 and int(s["steps_before_first_command"]) < 300, s
    assert int(s["episodes"]) == 3
    # At 125 Hz against an unsynchronised simulator the expert acts on states up to a
    # control period old, a delay that varies with the phase of the two clocks. It hops
    # through most episodes at its lock-step return, but can fall in one (CI saw 1 of 2
    # episodes end at step 441 once; 14 of 14 episodes here held, 8 of them with both cores
    # busy). So: one episode at the expert's lock-step return shows the loop holds the gait,
    # and neither judged episode may be a zero-torque collapse (Gymnasium's Hopper-v4 with zero
    # action returns 119-149, seeds 0-2), which is what a broken loop gives.
    # The first episode is left out, as in docs/robots.md's deployed protocol: it starts
    # while the two processes are still discovering each other (a clean-clone CI run once
    # saw it fall at once, 25.5, with the second at 3345.8).
    returns = [float(r) for r in s["returns"].split(",")][1:]
    report = f"sim: {line_of(sim.stdout())}\ndeploy: {line_of(deploy.stdout())}"
    assert max(returns) > 0.8 * HOPPER_EXPERT_LOCK_STEP, report
    assert min(returns) > ZERO_TORQUE_RETURN_BOUND, report
    assert abs(float(d["period_mean_ms"]) - 8.0) < 0.5, d
    assert float(d["latency_mean_ms"]) < 8.0 + 5.0, d


# Ant's expert (AntZeroContacts, 5167 in lock-step) and what the Ant returns sitting still
# under zero torque: the healthy bonus, 1 a step, over its 1000 steps.
ANT_SITTING_RETURN = 1000.0


def test_a_floating_base_comes_from_odometry_and_none_holds_the_safe_command(liayn, ros_namespace):
    """Ant's observation reads its free root (torso pose and twist), which no JointState
    carries: the deployed policy takes it from `liayn sim`'s nav_msgs/Odometry on `odom`.
    Without odometry it acts on nothing and holds the safe command, saying why."""
    ns = ros_namespace
    task = ["--env", "AntZeroContacts", "--policy", str(ROOT / "experts" / "AntZeroContacts")]
    blind = liayn("deploy", *task, "--ros-args", "-r", f"__ns:={ns}", "-r", "odom:=no_odometry")
    sim = liayn("sim", "--env", "AntZeroContacts", "--policy", "commands", "--rate", "1", "--episodes", "1",
                "--ros-args", "-r", f"__ns:={ns}")
    assert blind.wait_for_stderr("no odometry on", 30), blind.stderr()
    assert "reads the floating base (body torso)" in blind.stderr(), blind.stderr()
    blind.interrupt()
    assert blind.wait(timeout=15) == 0, blind.stderr()
    b = summary(blind.stdout())
    assert int(b["bad_ticks"]) > 0 and int(b["commands"]) > 0, b
    deploy = liayn("deploy", *task, "--ros-args", "-r", f"__ns:={ns}")
    # One episode of 1000 steps at 50 ms: 50 s of real time.
    assert sim.wait(timeout=120) == 0, sim.stderr()
    deploy.interrupt()
    assert deploy.wait(timeout=15) == 0, deploy.stderr()
    s, d = summary(sim.stdout()), summary(deploy.stdout())
    report = f"sim: {line_of(sim.stdout())}\ndeploy: {line_of(deploy.stdout())}"
    # The blind node held zero torque for its first seconds; then the expert walks.
    assert float(s["returns"].split(",")[0]) > 2 * ANT_SITTING_RETURN, report
    assert int(d["bad_ticks"]) == 0, report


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


# The shipped Hopper task: 125 Hz, an effort interface, so the safe command is zero torque.
PERIOD_NS = 8_000_000
STANDING = [0.0, 1.25, 0.0, 0.0, 0.0, 0.0]


def is_safe(data) -> bool:
    return len(data) == 3 and all(v == 0.0 for v in data)


class Robot:
    """The robot's side, in rclpy: joint states out at 100 Hz, the deploy node's commands in
    (with their DDS source timestamps, the deploy node's wall clock at the write), and
    /diagnostics."""

    def __init__(self, ros, ns: str):
        self.ros = ros
        self.commands: list[tuple[int, list[float]]] = []
        self.statuses = []
        self.name = f"{ns}/deploy: control loop"
        ros.create_subscription(
            Float64MultiArray, f"{ns}/commands",
            lambda msg, info: self.commands.append((info["source_timestamp"], list(msg.data))), 200)
        ros.create_subscription(DiagnosticArray, "/diagnostics", self.statuses.append, 50)
        self.states = ros.create_publisher(JointState, f"{ns}/joint_states", 10)

    def good(self) -> JointState:
        return JointState(header=self.stamp(), name=HOPPER_JOINTS, position=STANDING,
                          velocity=[0.0] * 6, effort=[0.0] * 6)

    def stamp(self, ahead_s: float = 0.0):
        from std_msgs.msg import Header
        header = Header()
        ns = time.time_ns() + int(ahead_s * 1e9)
        header.stamp.sec, header.stamp.nanosec = divmod(ns, 10**9)
        return header

    def publish_for(self, seconds: float, make, until=None) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.states.publish(make())
            self.ros.spin_until(lambda: False, 0.01)

    def mine(self):
        return [s for a in self.statuses for s in a.status if s.name == self.name]

    def commands_between(self, t0: int, t1: int):
        return [(ts, d) for ts, d in self.commands if t0 < ts <= t1]


def start_deploy(liayn, ns):
    return liayn("deploy", "--env", "Hopper", "--policy", str(ROOT / "experts" / "Hopper"),
                 "--ros-args", "-r", f"__ns:={ns}", "-p", "state_timeout:=0.1",
                 "-p", "diagnostics_period:=0.5")


def acting(robot: Robot, deploy) -> None:
    """Good states until the node acts on them (non-zero torques, an OK status)."""
    robot.publish_for(30, robot.good, until=lambda: robot.commands and not is_safe(robot.commands[-1][1])
                      and any(level(s) == 0 for s in robot.mine()))
    assert robot.commands and not is_safe(robot.commands[-1][1]), deploy.stderr()
    robot.publish_for(1.0, robot.good)
    assert not is_safe(robot.commands[-1][1])


def test_a_bad_state_mid_run_holds_the_safe_command_and_the_node_goes_on(liayn, ros, ros_namespace):  # noqa: F811
    ns = ros_namespace
    robot = Robot(ros, ns)
    deploy = start_deploy(liayn, ns)
    acting(robot, deploy)

    def nan_position():
        m = robot.good()
        m.position = [0.0, 1.25, 0.0, float("nan"), 0.0, 0.0]
        return m

    def unknown_names():
        m = robot.good()
        m.name = ["hip", "knee", "ankle", "a", "b", "c"]
        return m

    def from_the_future():
        m = robot.good()
        m.header = robot.stamp(ahead_s=3600.0)
        return m

    cases = [
        (nan_position, "not finite", ["thigh_joint", "position is nan"]),
        (unknown_names, "missing joints", ["thigh_joint", "unknown to the task: hip, knee, ankle, a, b, c"]),
        (from_the_future, "from the future", ["header stamp", "ahead of"]),
    ]
    for make, problem, words in cases:
        n_status = len(robot.mine())
        sent = time.time_ns()
        robot.publish_for(1.0, make)
        resumed = time.time_ns()
        assert deploy.proc.poll() is None, (problem, deploy.stderr()[-2000:])
        # Every command published more than one control period after the bad state was
        # sent is the safe command (one tick may have raced the state's delivery); the
        # first comes within two periods.
        held = robot.commands_between(sent, resumed)
        late = [(ts, d) for ts, d in held if ts > sent + PERIOD_NS]
        assert len(late) > 50, (problem, len(held))
        assert all(is_safe(d) for _, d in late), (problem, [d for _, d in late if not is_safe(d)][:3])
        first_safe = next(ts for ts, d in held if is_safe(d))
        assert first_safe - sent <= 2 * PERIOD_NS, (problem, (first_safe - sent) / 1e6)
        print(f"{problem}: first safe command {(first_safe - sent) / 1e6:.2f} ms after the bad state")
        # An ERROR on /diagnostics naming the problem; the node is still there.
        errors = [s for s in robot.mine()[n_status:] if level(s) == 2]
        assert errors, (problem, [(level(s), s.message) for s in robot.mine()[n_status:]])
        text = (errors[0].message + " " + " ".join(kv.value for kv in errors[0].values)).lower()
        assert problem in text and all(w.lower() in text for w in words), text
        assert deploy.proc.poll() is None, deploy.stderr()
        # Good states again: it acts again, and says OK.
        n_status = len(robot.mine())
        robot.publish_for(1.0, robot.good)
        assert not is_safe(robot.commands[-1][1]), problem
        assert any(not is_safe(d) for ts, d in robot.commands if ts > resumed), problem
        assert robot.ros.spin_until(lambda: any(level(s) == 0 for s in robot.mine()[n_status:]), 2), problem

    # The bad states were logged at most once a second each way, with a count.
    lines = [line for line in deploy.stderr().splitlines() if "bad joint state on" in line]
    assert 3 <= len(lines) <= 9, lines
    assert "bad states since the last report" in deploy.stderr() or len(lines) == 3, lines
    deploy.interrupt()
    assert deploy.wait(timeout=15) == 0, deploy.stderr()
    d = summary(deploy.stdout())
    assert int(d["bad_states"]) > 100 and int(d["bad_ticks"]) > 200, d


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_ends_the_node_with_the_safe_command(liayn, ros, ros_namespace, sig):  # noqa: F811
    ns = ros_namespace
    robot = Robot(ros, ns)
    deploy = start_deploy(liayn, ns)
    acting(robot, deploy)
    # The states go on while the node stops, as a robot's would.
    sent = time.time_ns()
    deploy.proc.send_signal(sig)
    robot.publish_for(10.0, robot.good, until=lambda: deploy.proc.poll() is not None)
    assert deploy.wait(timeout=5) == 0, deploy.stderr()
    robot.ros.spin_until(lambda: False, 0.5)
    before = [d for ts, d in robot.commands if ts <= sent]
    after = robot.commands_between(sent, time.time_ns())
    assert before and not is_safe(before[-1]), before[-3:]
    # The last command on the topic is the safe command, published within one control period
    # of the signal (at the node's next tick), and at most one policy command (a tick already
    # under way) came between.
    assert after, "nothing after the signal"
    last_ts, last = after[-1]
    assert is_safe(last), after
    print(f"{sig.name}: safe command {(last_ts - sent) / 1e6:.2f} ms after the signal, {len(after)} command(s) after it")
    # (plus 4 ms for the tick's own lateness on a loaded machine)
    assert last_ts - sent <= PERIOD_NS + 4_000_000, (last_ts - sent) / 1e6
    assert len(after) <= 2, after
    assert "published the safe command [0, 0, 0] on the way out" in deploy.stderr(), deploy.stderr()


def test_a_policy_of_another_task_of_the_same_sizes_is_refused_unless_forced(tmp_path):
    """Issue 38, point 7: HalfCheetah and Walker2d both have 17 observations and 6 actions,
    and `deploy --env HalfCheetah --policy experts/Walker2d` started without a word."""
    from conftest import run_liayn

    out = run_liayn("deploy", "--env", "HalfCheetah", "--policy", str(ROOT / "experts" / "Walker2d"),
                    "--commands", "1")
    assert out.returncode == 1, out.stderr
    assert "was trained on Walker2d, not on the task HalfCheetah" in out.stderr, out.stderr
    assert "--force" in out.stderr, out.stderr
    # With --force it runs (one tick without a robot: the safe command), and warns.
    out = run_liayn("deploy", "--env", "HalfCheetah", "--policy", str(ROOT / "experts" / "Walker2d"),
                    "--commands", "1", "--force", "--ros-args", "-p", "state_timeout:=0.05", timeout=60)
    assert "running it because of force" in out.stderr, out.stderr
    # An ONNX export is named as such (was `not a safetensors file: header too large`).
    onnx = tmp_path / "onnx"
    assert run_liayn("export-policy", str(ROOT / "experts" / "Hopper"), "-o", str(onnx), "--format", "onnx").returncode == 0
    out = run_liayn("deploy", "--env", "Hopper", "--policy", str(onnx / "policy.onnx"), "--commands", "1")
    assert out.returncode == 1 and "an ONNX model (for onnxruntime and the like), not liayn's policy file" in out.stderr, out.stderr
    # export-policy into an existing file names it (was `File exists (os error 17)`).
    existing = tmp_path / "a_file"
    existing.write_text("x")
    out = run_liayn("export-policy", str(ROOT / "experts" / "Hopper"), "-o", str(existing))
    assert out.returncode == 1 and f"{existing}: exists and is not a folder" in out.stderr, out.stderr
