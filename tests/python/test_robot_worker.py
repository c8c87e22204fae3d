"""`liayn robot`, SAM's rollout worker on a robot in real time, against rclpy (the ROS 2
client library on Fast DDS) as the robot: its joint states at 250 Hz, its
`std_srvs/srv/Trigger` reset service, and its command topic; a real `liayn learner` takes
the worker's transitions. Shown here: resets through the robot's service after a fall, the
transitions reaching the learner, the watchdog's safe command within two control periods of
the states stopping, the e-stop's within one period, a human taking over on `teleop`, and
the reset routine's move home on the Panda.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import sysconfig
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

rclpy = pytest.importorskip("rclpy")
from std_msgs.msg import Bool, Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from test_deploy import PERIOD_NS, STANDING, Robot, is_safe, level, summary  # noqa: E402
from test_rclpy import ros  # noqa: E402,F401  (the rclpy node fixture)

# A hopper whose torso is this low has fallen (Hopper terminates below z = 0.7).
FALLEN = [0.0, 0.5, 0.0, 0.0, 0.0, 0.0]
# Slack for a tick that is late on a loaded machine (two pytest workers, two cores).
SLACK_NS = 4_000_000


class RobotWithReset(Robot):
    """The robot's side: joint states (standing, or fallen on request), its reset service,
    the worker's commands and /diagnostics."""

    def __init__(self, ros, ns: str):
        super().__init__(ros, ns)
        self.name = f"{ns}/robot: control loop"
        self.pose = list(STANDING)
        self.resets: list[int] = []

        def reset(_request, response):
            self.resets.append(time.time_ns())
            self.pose = list(STANDING)
            response.success, response.message = True, "standing again"
            return response

        self.service = ros.create_service(Trigger, f"{ns}/reset", reset)
        self.estop = ros.create_publisher(Bool, f"{ns}/estop", 10)
        self.teleop = ros.create_publisher(Float64MultiArray, f"{ns}/teleop", 10)

        # The states go out from a thread of their own at 500 Hz, so that they stay fresh
        # within the worker's state_timeout of one control period while the test spins.
        self.streaming = True
        self.done = False
        self.thread = threading.Thread(target=self.stream, daemon=True)
        self.thread.start()

    def now(self):
        m = self.good()
        m.position = list(self.pose)
        return m

    def stream(self) -> None:
        while not self.done:
            if self.streaming:
                try:
                    self.states.publish(self.now())
                except Exception:  # the node went (a test that failed): stop quietly
                    return
            time.sleep(0.002)

    def publish_for(self, seconds: float, make=None, until=None) -> None:
        """Spins (the service, the commands) while the states stream, until `until`."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and not (until and until()):
            self.ros.spin_until(lambda: False, 0.004)


def test_the_robot_worker_resets_through_the_robots_service_and_fails_safe(liayn, ros, ros_namespace, tmp_path):  # noqa: F811
    ns = ros_namespace
    robot = RobotWithReset(ros, ns)
    learner = liayn("learner", "--run-dir", str(tmp_path / "run"), "--ros-args",
                    "--params-file", str(ROOT / "params" / "sam_wgangp_hopper.yaml"),
                    "-p", "workers:=1", "-p", "threads:=1", "-p", "total_env_steps:=1000000",
                    "-p", "eval.every:=1000000", "-p", "wall_clock_hours:=0.0", tag="learner")
    def start_worker(state_timeout: float, tag: str):
        return liayn("robot", "--env", "Hopper", "--ros-args", "-r", f"__ns:={ns}",
                     "-p", f"reset_service:={ns}/reset", "-p", f"state_timeout:={state_timeout}",
                     "-p", "diagnostics_period:=0.25", tag=tag)

    def acting(worker) -> None:
        robot.publish_for(60, until=lambda: robot.commands and not is_safe(robot.commands[-1][1]))
        robot.publish_for(0.5)
        assert not is_safe(robot.commands[-1][1]), worker.stderr()[-3000:]

    # The watchdog, with state_timeout one control period (8 ms): the states stop, and
    # within two control periods the worker holds the safe command. (Python's stream of
    # states is not always fresh within 8 ms on a busy machine, so the rest of the test
    # runs a worker with a timeout of 50 ms.)
    watched = start_worker(0.008, "robot_watchdog")
    stops = 0
    while stops < 5:
        acting(watched)
        robot.streaming = False
        stopped = time.time_ns()
        robot.ros.spin_until(lambda: False, 0.3)
        robot.streaming = True
        before = [d for ts, d in robot.commands if ts <= stopped]
        after = robot.commands_between(stopped, time.time_ns())
        stops += 1
        # Acting when the states stopped (not holding for a stale state of its own).
        if before and not is_safe(before[-1]):
            break
    first_safe = next((ts for ts, d in after if is_safe(d)), None)
    assert first_safe is not None, after[:5]
    print(f"watchdog: first safe command {(first_safe - stopped) / 1e6:.2f} ms after the last state")
    assert first_safe - stopped <= 2 * PERIOD_NS + SLACK_NS, (first_safe - stopped) / 1e6
    assert all(is_safe(d) for ts, d in after if ts > first_safe), "a policy command after the watchdog"
    watched.interrupt()
    assert watched.wait(timeout=15) == 0, watched.stderr()[-3000:]
    assert int(summary(watched.stdout())["stale_ticks"]) > 0

    # It waits for the learner, asks the robot for a reset, then acts (random actions
    # before the first actor weights: non-zero torques).
    n_resets = len(robot.resets)
    worker = start_worker(0.05, "robot")
    robot.publish_for(60, until=lambda: len(robot.resets) > n_resets and robot.commands
                      and not is_safe(robot.commands[-1][1]))
    assert len(robot.resets) > n_resets, worker.stderr()[-3000:]
    assert not is_safe(robot.commands[-1][1]), worker.stderr()[-3000:]

    # A fall ends the episode: the worker holds the safe command and calls the reset again.
    robot.publish_for(1.0)
    n_resets = len(robot.resets)
    robot.pose = list(FALLEN)
    robot.publish_for(5.0, until=lambda: len(robot.resets) > n_resets)
    assert len(robot.resets) > n_resets, worker.stderr()[-3000:]
    assert "terminated after" in worker.stderr(), worker.stderr()[-3000:]
    robot.publish_for(1.0, until=lambda: robot.commands and not is_safe(robot.commands[-1][1]))
    assert not is_safe(robot.commands[-1][1])

    # The e-stop, on its topic: from one control period on, only the safe command.
    robot.publish_for(2.0, until=lambda: robot.commands and not is_safe(robot.commands[-1][1]))
    robot.publish_for(0.5)
    assert not is_safe(robot.commands[-1][1]), worker.stderr()[-3000:]
    n_status = len(robot.mine())
    estopped = time.time_ns()
    robot.estop.publish(Bool(data=True))
    robot.publish_for(1.0)
    held = robot.commands_between(estopped, time.time_ns())
    late = [d for ts, d in held if ts > estopped + PERIOD_NS + SLACK_NS]
    assert len(late) > 50 and all(is_safe(d) for d in late), [d for d in late if not is_safe(d)][:3]
    first_safe = next(ts for ts, d in held if is_safe(d))
    print(f"e-stop: first safe command {(first_safe - estopped) / 1e6:.2f} ms after it")
    statuses = robot.mine()[n_status:]
    assert any(any(kv.key == "estop" and kv.value == "true" for kv in s.values) for s in statuses), \
        [(level(s), s.message) for s in statuses]
    # Released: a reset, then the worker acts again.
    n_resets = len(robot.resets)
    robot.estop.publish(Bool(data=False))
    robot.publish_for(5.0, until=lambda: len(robot.resets) > n_resets and not is_safe(robot.commands[-1][1]))
    assert len(robot.resets) > n_resets and not is_safe(robot.commands[-1][1]), worker.stderr()[-3000:]

    # A human takes over (a joystick node's commands on teleop): their commands reach the
    # robot, and their transitions go to the learner's demonstrations.
    robot.publish_for(1.0)
    human = [0.25, -0.5, 0.75]
    taken_over = time.time_ns()
    end = time.monotonic() + 2.0
    while time.monotonic() < end:
        robot.teleop.publish(Float64MultiArray(data=human))
        robot.ros.spin_until(lambda: False, 0.01)
    during = [d for ts, d in robot.commands_between(taken_over + 50_000_000, time.time_ns())]
    assert len(during) > 100, len(during)
    # All the human's, but at the ticks of a fall and its reset (the safe command).
    humans = [d for d in during if d == human]
    assert len(humans) > 0.8 * len(during), during[:5]
    assert all(d == human or is_safe(d) for d in during), [d for d in during if d != human and not is_safe(d)][:3]
    robot.publish_for(1.0)
    assert not is_safe(robot.commands[-1][1]) and robot.commands[-1][1] != human, "the policy acts again"

    robot.done = True
    worker.interrupt()
    assert worker.wait(timeout=15) == 0, worker.stderr()[-3000:]
    learner.interrupt()
    assert learner.wait(timeout=30) == 0, learner.stderr()[-3000:]
    w, w0, ln = summary(worker.stdout()), summary(watched.stdout()), summary(learner.stdout())
    # What the workers sent, the learner took: every batch, none refused.
    assert int(w["batches"]) > 100 and int(w["batches_dropped"]) == 0, w
    sent = int(w["batches"]) + int(w0["batches"])
    assert int(ln["batches"]) >= sent - 2 and int(ln["refused_batches"]) == 0, (w0, w, ln)
    assert int(w["terminations"]) >= 1 and int(w["interrupted"]) >= 1, w
    assert int(w["held_ticks"]) > 0, w
    # Every step a human acted at became a demonstration row of the learner's D (one per
    # step; two for a fall, with its absorbing pair).
    assert int(w["human_steps"]) > 150, w
    assert int(ln["demonstration_rows"]) >= int(w["human_steps"]) - 2, (w, ln)


class WorkerStatus:
    """The robot worker's status on /diagnostics, as (monotonic time, key-values)."""

    def __init__(self, ros, ns: str):
        from diagnostic_msgs.msg import DiagnosticArray
        self.ros = ros
        self.name = f"{ns}/robot: control loop"
        self.seen: list[tuple[float, dict[str, str]]] = []
        ros.create_subscription(DiagnosticArray, "/diagnostics", self.take, 50)

    def take(self, msg) -> None:
        for s in msg.status:
            if s.name == self.name:
                self.seen.append((time.monotonic(), {kv.key: kv.value for kv in s.values}))

    def latest(self, key: str) -> int:
        return int(self.seen[-1][1][key]) if self.seen else 0

    def wait(self, seconds: float, cond) -> float | None:
        """Spins until `cond(values)` holds for a new status; when it came, or None."""
        n = len(self.seen)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.ros.spin_until(lambda: len(self.seen) > n, 0.05)
            for t, values in self.seen[n:]:
                if cond(values):
                    return t
            n = len(self.seen)
        return None


def test_a_killed_robot_or_learner_costs_seconds_and_no_replay(liayn, ros, ros_namespace, tmp_path):  # noqa: F811
    """Against `liayn sim --policy commands --rate 1` as the robot: the robot SIGKILLed and
    started again, then the learner SIGKILLed and resumed from its run directory. Each
    time learning goes on within 5 s of the process's return, and at the end the learner
    holds every env step the worker took."""
    ns = ros_namespace
    status = WorkerStatus(ros, ns)
    sim_args = ("sim", "--env", "Hopper", "--policy", "commands", "--rate", "1", "--ros-args",
                "-r", f"__ns:={ns}", "-p", "reset_on_end:=false", "-p", "publish_clock:=false")
    run_dir = tmp_path / "run"
    learner_args = ("learner", "--run-dir", str(run_dir), "--ros-args",
                    "--params-file", str(ROOT / "params" / "sam_wgangp_hopper.yaml"),
                    "-p", "workers:=1", "-p", "threads:=1", "-p", "total_env_steps:=1000000",
                    "-p", "eval.every:=1000000", "-p", "wall_clock_hours:=0.0",
                    "-p", "checkpoint.every_env_steps:=1000")
    sim = liayn(*sim_args, tag="sim")
    learner = liayn(*learner_args, tag="learner")
    worker = liayn("robot", "--env", "Hopper", "--ros-args", "-r", f"__ns:={ns}",
                   "-p", f"reset_service:={ns}/sim/reset", "-p", "diagnostics_period:=0.25", tag="robot")
    assert status.wait(60, lambda v: int(v["env_steps"]) > 600 and int(v["actor_version"]) > 100), worker.stderr()[-3000:]

    # The robot dies: the worker holds the safe command and waits; the robot comes back,
    # the worker resets it and its episodes go on within 5 s.
    sim.kill()
    assert status.wait(5, lambda v: v["phase"] == "resetting"), worker.stderr()[-3000:]
    steps = status.latest("env_steps")
    time.sleep(1.0)
    back = time.monotonic()
    sim = liayn(*sim_args, tag="sim2")
    going_on = status.wait(20, lambda v: int(v["env_steps"]) > steps + 10)
    assert going_on is not None, worker.stderr()[-3000:]
    print(f"robot killed: env steps again {going_on - back:.2f} s after its restart")
    assert going_on - back < 5.0

    # The learner dies after a checkpoint; the worker goes on acting. Resumed from its run
    # directory, it learns again (newer actors) within 5 s, and takes the batches it lacks.
    assert learner.wait_for_stderr("checkpoint ", 30), learner.stderr()[-3000:]
    status.wait(3, lambda v: False)
    learner.kill()
    version = status.latest("actor_version")
    time.sleep(2.0)
    back = time.monotonic()
    learner = liayn(*learner_args[:3], "--resume", *learner_args[3:], tag="learner2")
    # Its first actor is the checkpoint's (numbered past its predecessor's); a newer one
    # after that is an iteration of the resumed learner.
    assert status.wait(30, lambda v: int(v["actor_version"]) > version), learner.stderr()[-3000:]
    resumed = status.latest("actor_version")
    learning = status.wait(30, lambda v: int(v["actor_version"]) > resumed)
    assert learning is not None, learner.stderr()[-3000:]
    print(f"learner killed: a newer actor {learning - back:.2f} s after its restart")
    assert learning - back < 5.0
    status.wait(2, lambda v: False)

    worker.interrupt()
    assert worker.wait(timeout=15) == 0, worker.stderr()[-3000:]
    status.wait(1, lambda v: False)
    learner.interrupt()
    assert learner.wait(timeout=30) == 0, learner.stderr()[-3000:]
    w, ln = summary(worker.stdout()), summary(learner.stdout())
    print(f"worker: {w}\nlearner: {ln}")
    assert int(w["batches_resent"]) > 0, w
    # Every env step the worker took is in the learner's replay, once.
    assert int(ln["env_steps"]) == int(w["env_steps"]), (w, ln)
    assert int(ln["refused_batches"]) == 0, ln


ERD = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
PANDA_ARM = [f"panda_joint{i}" for i in range(1, 8)]
# tasks/robots/panda.yaml's start pose (its "ready" pose); the target's slides are not driven.
PANDA_HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


def test_the_reset_routine_moves_the_panda_home_at_its_speed(liayn, ros, ros_namespace, tmp_path, monkeypatch):  # noqa: F811
    """`reset: routine` on the Panda compiled from its URDF, `liayn sim` in real time as the
    robot (no reset service used): after each short episode the worker moves the arm's
    seven joints home at `reset_speed`, and the next episode begins there. Read
    independently from the robot's own joint states (rclpy). The learner also reports the
    state-to-command latency that the worker's transitions carried."""
    from sensor_msgs.msg import JointState

    if not ERD.is_dir():
        pytest.fail(f"example-robot-data is not installed at {ERD}: run launch_scripts/setup.sh")
    monkeypatch.setenv("EXAMPLE_ROBOT_DATA", str(ERD))
    ns, task, speed, tolerance = ros_namespace, str(ROOT / "tasks" / "robots" / "panda.yaml"), 1.0, 0.05
    states: list[tuple[float, list[float], list[float]]] = []

    def take(msg) -> None:
        idx = [msg.name.index(j) for j in PANDA_ARM]
        states.append((time.monotonic(), [msg.position[i] for i in idx], [msg.velocity[i] for i in idx]))

    ros.create_subscription(JointState, f"{ns}/joint_states", take, 100)
    learner = liayn("learner", "--run-dir", str(tmp_path / "run"), "--ros-args",
                    "--params-file", str(ROOT / "params" / "sam_online_panda.yaml"),
                    "-p", "total_env_steps:=1000000", "-p", "eval.every:=1000000",
                    "-p", "wall_clock_hours:=0.0", tag="learner")
    liayn("sim", "--env", task, "--policy", "commands", "--rate", "1", "--ros-args", "-r", f"__ns:={ns}",
          "-p", "reset_on_end:=false", "-p", "publish_clock:=false", tag="sim")
    worker = liayn("robot", "--env", task, "--ros-args", "-r", f"__ns:={ns}", "-p", "reset:=routine",
                   "-p", f"reset_speed:={speed}", "-p", f"reset_tolerance:={tolerance}",
                   "-p", "max_episode_steps:=25", tag="robot")
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and worker.stderr().count("home after") < 4:
        ros.spin_until(lambda: False, 0.05)
    worker.interrupt()
    assert worker.wait(timeout=15) == 0, worker.stderr()[-3000:]
    learner.interrupt()
    assert learner.wait(timeout=30) == 0, learner.stderr()[-3000:]
    homes = worker.stderr().count("home after")
    assert homes >= 4, worker.stderr()[-3000:]
    assert "not home within" not in worker.stderr(), worker.stderr()[-3000:]

    # From the robot's joint states: the arm is home (every joint within the tolerance, at
    # rest) again and again, each time after an excursion away from it (an episode of
    # random actions, before the first actor, or the actor's).
    q = np.array([s[1] for s in states])
    v = np.array([s[2] for s in states])
    t = np.array([s[0] for s in states])
    off = np.abs(q - np.array(PANDA_HOME)).max(axis=1)
    at_home = (off <= tolerance) & (np.abs(v).max(axis=1) <= tolerance)
    arrivals = [i for i in range(1, len(q)) if at_home[i] and not at_home[i - 1] and off[:i].max() > 0.1]
    assert len(arrivals) >= 3, (len(arrivals), off.max())
    # On the way home no joint moves faster than reset_speed (plus a servo's overshoot):
    # the last 0.3 s before each arrival, which is all routine.
    for i in arrivals:
        window = (t > t[i] - 0.3) & (t <= t[i])
        fastest = np.abs(v[window]).max()
        print(f"arrival at {t[i] - t[0]:.2f} s: fastest joint on the way in {fastest:.3f} rad/s")
        assert fastest <= 1.3 * speed, fastest

    w, ln = summary(worker.stdout()), summary(learner.stdout())
    print(f"worker: {w}\nlearner: {ln}")
    assert int(w["reset_retries"]) == 0 and int(w["resets"]) >= homes, w
    # Every transition the learner took carried its latency: a few ms here.
    latency, worst = float(ln["transition_latency_mean_ms"]), float(ln["transition_latency_max_ms"])
    assert 0.0 < latency < 50.0 and latency <= worst, ln
