"""The simulator node against an independent DDS implementation, Cyclone DDS.

Cyclone (the `cyclonedds` wheel, which bundles the C library) runs on loopback only
(conftest.CYCLONE_LOOPBACK_XML). The message types are declared here from the ROS 2
definitions, independently of liayn's Rust mirrors, with the DDS names ROS 2 gives them
(`sensor_msgs::msg::dds_::JointState_` on topic `rt/<ns>/joint_states`), and decoded
field by field. The physics is checked against MuJoCo's Python bindings on Gymnasium's
own Hopper model.
"""


import math
import re
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


# --- ROS 2 types, as rosidl maps them to DDS -------------------------------------------

from ros_idl import Clock, Header, JointState, Time  # noqa: E402,F401


@dataclass
class EnvStep(IdlStruct, typename="liayn_msgs::msg::dds_::EnvStep_"):
    header: Header
    episode: t.uint32
    step: t.uint32
    observation: t.sequence[t.float64]
    action: t.sequence[t.float64]
    reward: t.float64
    episode_return: t.float64
    terminated: bool
    truncated: bool
    reward_term_names: t.sequence[str]
    reward_terms: t.sequence[t.float64]


@dataclass
class Action(IdlStruct, typename="liayn_msgs::msg::dds_::Action_"):
    header: Header
    episode: t.uint32
    step: t.uint32
    data: t.sequence[t.float64]


@dataclass
class Reset(IdlStruct, typename="liayn_msgs::msg::dds_::Reset_"):
    header: Header
    reseed: bool
    seed: t.uint64


# What ROS 2 tools use for topics one echoes: reliable, volatile, keep-last. XCDR1 is the
# encoding ROS 2 (and rustdds) put on the wire.
QOS = Qos(
    Policy.Reliability.Reliable(duration(seconds=1)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
    Policy.DataRepresentation(use_cdrv0_representation=True),
)

HOPPER_DT = 0.008  # frame_skip 4 x timestep 2 ms
REWARD_TERMS = ["forward", "healthy", "control_cost", "contact_cost", "balance_cost", "distance_cost"]


def stamp(header: Header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


class Cyclone:
    """A Cyclone DDS participant on the test's domain with typed readers and writers."""

    def __init__(self, domain: int):
        self.dp = DomainParticipant(domain)
        self.topics = {}

    def _topic(self, name: str, ty):
        if name not in self.topics:
            self.topics[name] = Topic(self.dp, "rt" + name, ty, qos=QOS)
        return self.topics[name]

    def reader(self, name: str, ty) -> DataReader:
        return DataReader(self.dp, self._topic(name, ty), qos=QOS)

    def writer(self, name: str, ty) -> DataWriter:
        return DataWriter(self.dp, self._topic(name, ty), qos=QOS)


def take_until(reader: DataReader, done, timeout: float, node=None) -> list:
    """Takes samples until `done(samples)` holds; fails with the node's log on timeout."""
    samples = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        samples.extend(reader.take(N=100))
        if done(samples):
            return samples
        time.sleep(0.005)
    log = node.stderr() if node is not None else ""
    pytest.fail(f"timed out after {timeout} s with {len(samples)} samples; node log:\n{log}")


def wait_step(reader: DataReader, episode: int, step: int, node, timeout: float = 30.0) -> EnvStep:
    found = take_until(
        reader, lambda ss: any((s.episode, s.step) == (episode, step) for s in ss), timeout, node
    )
    return next(s for s in found if (s.episode, s.step) == (episode, step))


def gym_model(name: str):
    import gymnasium
    import mujoco

    xml = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets" / name
    return mujoco.MjModel.from_xml_path(str(xml))


def one_dof_joint_names(model) -> list[str]:
    import mujoco

    kinds = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    return [model.joint(j).name for j in range(model.njnt) if int(model.jnt_type[j]) in kinds]


# --- tests ------------------------------------------------------------------------------


def test_joint_states_and_clock_decoded_by_cyclone(liayn, domain_id, ros_namespace, cyclone_loopback):
    sim = liayn("sim", "--env", "Hopper", "--policy", "random", "--rate", "1",
                "--ros-args", "-r", f"__ns:={ros_namespace}")
    dds = Cyclone(domain_id)
    joints = dds.reader(f"{ros_namespace}/joint_states", JointState)
    clock = dds.reader("/clock", Clock)
    # A sensor-data style subscriber (best effort, depth 5) matches the reliable writer too.
    sensor = DataReader(dds.dp, dds._topic(f"{ros_namespace}/joint_states", JointState), qos=Qos(
        Policy.Reliability.BestEffort, Policy.History.KeepLast(5),
        Policy.DataRepresentation(use_cdrv0_representation=True)))

    samples = take_until(joints, lambda ss: len(ss) >= 40, 60, sim)
    assert len(take_until(sensor, lambda ss: len(ss) >= 5, 30, sim)) >= 5

    expected = one_dof_joint_names(gym_model("hopper.xml"))
    assert expected == ["rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint"]
    stamps = []
    for s in samples:
        assert list(s.name) == expected
        for values in (s.position, s.velocity, s.effort):
            assert len(values) == len(expected)
            assert np.all(np.isfinite(values)), values
        stamps.append(stamp(s.header))
    # Stamps advance with simulated time, in whole env steps.
    assert all(b > a for a, b in zip(stamps, stamps[1:])), stamps
    for s in stamps:
        assert abs(s / HOPPER_DT - round(s / HOPPER_DT)) < 1e-6, s
    # rate 1: simulated time keeps pace with the wall clock. Over 1.5 s of arrivals the
    # slope of stamp against arrival time is 1 (loosely: the machine is shared).
    arrivals = []
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        arrivals.extend((time.monotonic(), stamp(j.header)) for j in joints.take(N=100))
        time.sleep(0.005)
    (w0, s0), (w1, s1) = arrivals[0], arrivals[-1]
    assert 0.7 < (s1 - s0) / (w1 - w0) < 1.3, (s1 - s0, w1 - w0)

    ticks = take_until(clock, lambda ss: len(ss) >= 5, 30, sim)
    times = [c.clock.sec + c.clock.nanosec * 1e-9 for c in ticks]
    assert all(b > a for a, b in zip(times, times[1:])), times
    assert times[-1] >= stamps[0]
    assert sim.proc.poll() is None, sim.stderr()


def test_action_from_cyclone_is_applied(liayn, domain_id, ros_namespace, cyclone_loopback):
    import mujoco

    sim = liayn("sim", "--env", "Hopper", "--steps", "3", "--ros-args", "-r", f"__ns:={ros_namespace}")
    dds = Cyclone(domain_id)
    steps = dds.reader(f"{ros_namespace}/step", EnvStep)
    joints = dds.reader(f"{ros_namespace}/joint_states", JointState)
    actions = dds.writer(f"{ros_namespace}/action", Action)

    s0 = wait_step(steps, 0, 0, sim)
    assert len(s0.observation) == 11 and list(s0.action) == [] and s0.reward == 0.0
    assert list(s0.reward_term_names) == REWARD_TERMS
    # The state of step 0 (re-sent with the step if our reader matched late).
    states = take_until(joints, lambda ss: any(stamp(j.header) == stamp(s0.header) for j in ss), 30, sim)

    a = [0.3, -0.2, 0.1]
    actions.write(Action(Header(Time(0, 0), ""), 0, 0, a))
    s1 = wait_step(steps, 0, 1, sim)
    assert list(s1.action) == a  # echoed bit for bit
    assert stamp(s1.header) > stamp(s0.header)
    assert not s1.terminated and not s1.truncated
    terms = dict(zip(s1.reward_term_names, s1.reward_terms))
    # Gym Hopper-v3: control cost 1e-3 * |a|^2, healthy reward 1, forward dx/dt.
    assert math.isclose(terms["control_cost"], 1e-3 * sum(x * x for x in a), rel_tol=1e-12)
    assert terms["healthy"] == 1.0
    assert math.isclose(
        s1.reward, terms["forward"] + terms["healthy"] - terms["control_cost"], rel_tol=1e-9
    )

    # The physics: the state of step 0 (from joint_states), stepped by MuJoCo's Python
    # bindings on Gymnasium's Hopper with the same action, is the state of step 1.
    states += take_until(joints, lambda ss: any(stamp(j.header) == stamp(s1.header) for j in ss), 30, sim)
    by_stamp = {round(stamp(j.header), 6): j for j in states}
    j0, j1 = by_stamp[round(stamp(s0.header), 6)], by_stamp[round(stamp(s1.header), 6)]
    model = gym_model("hopper.xml")
    data = mujoco.MjData(model)
    data.qpos[:] = j0.position
    data.qvel[:] = j0.velocity
    mujoco.mj_forward(model, data)
    data.ctrl[:] = a
    for _ in range(4):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(j1.position, data.qpos, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(j1.velocity, data.qvel, rtol=1e-7, atol=1e-9)
    # ... and the observation is Hopper-v3's: qpos without x, then qvel clipped to 10.
    expected_obs = np.concatenate([data.qpos[1:], np.clip(data.qvel, -10, 10)])
    np.testing.assert_allclose(s1.observation, expected_obs, rtol=1e-7, atol=1e-9)

    # A wrong-sized action is refused with a log naming the topic; the node keeps serving.
    actions.write(Action(Header(Time(0, 0), ""), 0, 1, [0.0, 0.0]))
    assert sim.wait_for_stderr(f"rejected action on {ros_namespace}/action (episode 0, step 1): "
                               "expected 3 values, got 2"), sim.stderr()
    actions.write(Action(Header(Time(0, 0), ""), 0, 1, [0.0, 0.0, 0.0]))
    wait_step(steps, 0, 2, sim)
    actions.write(Action(Header(Time(0, 0), ""), 0, 2, [0.0, 0.0, 0.0]))
    assert sim.wait(timeout=30) == 0, sim.stderr()
    assert "summary: steps=3 " in sim.stdout()
    assert "rejected_actions=1" in sim.stdout()


def test_reset_from_cyclone_reseeds(liayn, domain_id, ros_namespace, cyclone_loopback):
    sim = liayn("sim", "--env", "Hopper", "--seed", "1", "--ros-args", "-r", f"__ns:={ros_namespace}")
    dds = Cyclone(domain_id)
    steps = dds.reader(f"{ros_namespace}/step", EnvStep)
    resets = dds.writer(f"{ros_namespace}/reset", Reset)

    first = wait_step(steps, 0, 0, sim)
    resets.write(Reset(Header(Time(0, 0), ""), True, 5))
    after_5 = wait_step(steps, 1, 0, sim)
    resets.write(Reset(Header(Time(0, 0), ""), True, 5))
    again_5 = wait_step(steps, 2, 0, sim)
    resets.write(Reset(Header(Time(0, 0), ""), False, 0))
    not_reseeded = wait_step(steps, 3, 0, sim)
    # The same seed gives the same reset state; another seed (1 at start) another.
    assert list(after_5.observation) == list(again_5.observation)
    assert list(after_5.observation) != list(first.observation)
    assert list(not_reseeded.observation) != list(again_5.observation)
    # Each episode starts one dt after the previous one ended.
    assert math.isclose(stamp(after_5.header) - stamp(first.header), HOPPER_DT, abs_tol=1e-9)
    assert sim.proc.poll() is None, sim.stderr()


def test_dds_traffic_stays_on_loopback(liayn, domain_id, ros_namespace, cyclone_loopback, tmp_path):
    """Every datagram the node sends goes to 127.0.0.1 (traced with strace)."""
    strace = shutil.which("strace")
    if strace is None:
        pytest.skip("strace is not installed (apt-get install strace)")
    trace = tmp_path / "sends.trace"
    sim = liayn(
        "sim", "--env", "Hopper", "--policy", "random", "--rate", "1", "--steps", "400",
        "--ros-args", "-r", f"__ns:={ros_namespace}",
        prefix=(strace, "-f", "-qq", "-e", "trace=sendto,sendmsg,sendmmsg", "-o", str(trace)),
    )
    dds = Cyclone(domain_id)
    joints = dds.reader(f"{ros_namespace}/joint_states", JointState)
    take_until(joints, lambda ss: len(ss) >= 20, 60, sim)  # user data really flowed
    assert sim.wait(timeout=60) == 0, sim.stderr()

    text = trace.read_text()
    v4 = re.findall(r'inet_addr\("([0-9.]+)"\)', text)
    v6 = re.findall(r'inet_pton\(AF_INET6, "([^"]+)"', text)
    assert len(v4) > 100, f"too few sends traced ({len(v4)}):\n{text[:2000]}"
    assert set(v4) == {"127.0.0.1"}, sorted(set(v4))
    assert v6 == [], sorted(set(v6))
