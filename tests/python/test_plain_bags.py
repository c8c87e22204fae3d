"""Demonstrations from plain ROS 2 bags (`liayn bag convert`): a scripted controller drives
dm_control's walker (the `mujoco` Python bindings), and `rosbags`' own writer records its
`sensor_msgs/JointState` at the physics rate and its `std_msgs/Float64MultiArray` commands at
the control rate, as a ros2_control forward effort controller would take them: joint names
in another order than the model's, an extra joint, the controller's own joint order.

The converted bag is read back by `rosbags` (the EnvStep type from the bag's own schema) and
held to what the controller saw and did; then SAM trains from it with the task file.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import mujoco
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore

from conftest import ROOT, run_liayn

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
TASK = ROOT / "tasks" / "dmc_walker.yaml"
SUITE = Path(importlib.util.find_spec("dm_control").submodule_search_locations[0]) / "suite"
START_NS = 1_750_000_000_000_000_000
FRAME_SKIP = 10  # the task's: 25 ms over 2.5 ms physics steps
# The forward effort controller's `joints`, in its own order.
CONTROLLER_JOINTS = ["left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle"]


@pytest.fixture(autouse=True)
def model_dirs(monkeypatch, tmp_path):
    monkeypatch.setenv("DM_CONTROL_SUITE", str(SUITE))
    monkeypatch.chdir(tmp_path)


def task_observation(m, d):
    keep = [i for i in range(m.njnt) if m.joint(i).name != "rootx"]
    return np.concatenate([d.qpos[[m.jnt_qposadr[i] for i in keep]], np.clip(d.qvel, -10, 10)])


def record_scripted_controller(bag: Path, episodes: int = 3, steps: int = 60, drop_joint: str | None = None,
                               nan_command_in_episode: int | None = None):
    """Runs the controller; writes the plain bag; returns per episode the (observation,
    action in actuator order, torso x) triples the controller had."""
    m = mujoco.MjModel.from_xml_path(str(SUITE / "walker.xml"))
    d = mujoco.MjData(m)
    JointState = TYPESTORE.types["sensor_msgs/msg/JointState"]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    Array = TYPESTORE.types["std_msgs/msg/Float64MultiArray"]
    Layout = TYPESTORE.types["std_msgs/msg/MultiArrayLayout"]
    names = [m.joint(i).name for i in range(m.njnt)]
    published = [n for n in reversed(names) if n != drop_joint] + ["gripper_finger"]  # another order, an extra joint
    actuator_joints = [m.joint(m.actuator_trnid[a][0]).name for a in range(m.nu)]
    rng = np.random.default_rng(7)
    truth = []

    def torso_x():  # of the current qpos (after mj_step, xpos is still the step's start's)
        mujoco.mj_kinematics(m, d)
        return d.xpos[m.body("torso").id][0]

    writer = RosbagsWriter(bag, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        js_conn = writer.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=TYPESTORE)
        cmd_conn = writer.add_connection("/forward_effort_controller/commands", "std_msgs/msg/Float64MultiArray",
                                         typestore=TYPESTORE)
        t = START_NS
        for e in range(episodes):
            mujoco.mj_resetData(m, d)
            d.qpos[:] = m.qpos0 + rng.uniform(-0.05, 0.05, m.nq)
            mujoco.mj_forward(m, d)
            phase = rng.uniform(0, 2 * np.pi, m.nu)
            pairs = []
            for k in range(steps * FRAME_SKIP + 1):
                # Joint states at every physics step (400 Hz).
                stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
                pos = dict(zip(names, d.qpos[[m.jnt_qposadr[i] for i in range(m.njnt)]]))
                vel = dict(zip(names, d.qvel[[m.jnt_dofadr[i] for i in range(m.njnt)]]))
                msg = JointState(header=Header(stamp=stamp, frame_id=""), name=published,
                                 position=np.array([pos.get(n, 0.0) for n in published]),
                                 velocity=np.array([vel.get(n, 0.0) for n in published]),
                                 effort=np.zeros(len(published)))
                writer.write(js_conn, t, bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")))
                if k % FRAME_SKIP == 0 and k < steps * FRAME_SKIP:
                    # The controller reads this state and answers 1 ms later (40 Hz).
                    obs = task_observation(m, d)
                    action = np.clip(0.8 * np.sin(2 * np.pi * 1.5 * d.time + phase) - 0.05 * d.qvel[3:], -1, 1)
                    by_joint = dict(zip(actuator_joints, action))
                    if e == nan_command_in_episode and k == (steps // 2) * FRAME_SKIP:
                        by_joint = {j: float("nan") for j in by_joint}
                    cmd = Array(layout=Layout(dim=[], data_offset=0),
                                data=np.array([by_joint[j] for j in CONTROLLER_JOINTS]))
                    writer.write(cmd_conn, t + 1_000_000,
                                 bytes(TYPESTORE.serialize_cdr(cmd, "std_msgs/msg/Float64MultiArray")))
                    d.ctrl[:] = action
                    pairs.append((obs, action, torso_x()))
                elif k == steps * FRAME_SKIP:
                    pairs.append((task_observation(m, d), None, torso_x()))
                mujoco.mj_step(m, d)
                t += 2_500_000
            truth.append(pairs)
            t += 2_000_000_000  # a 2 s pause between episodes
    return truth


def convert(plain: Path, out: Path, *extra: str):
    return run_liayn("bag", "convert", str(plain), "--task", str(TASK), "-o", str(out),
                     "--commands", "/forward_effort_controller/commands",
                     "--command-joints", ",".join(CONTROLLER_JOINTS), *extra, timeout=120)


def test_a_plain_bag_becomes_demonstrations_rosbags_reads(tmp_path):
    plain, demos = tmp_path / "plain", tmp_path / "demos"
    truth = record_scripted_controller(plain)
    out = convert(plain, demos)
    assert out.returncode == 0, out.stderr
    assert "ignored (not in the model): gripper_finger" in out.stdout, out.stdout
    assert "right_hip <- right_hip" in out.stdout and "left_hip <- left_hip" in out.stdout, out.stdout
    assert "-> 3 episodes" in out.stdout, out.stdout

    with AnyReader([demos], default_typestore=TYPESTORE) as reader:
        (conn,) = [c for c in reader.connections if c.topic == "/w0/step"]
        assert conn.msgtype == "liayn_msgs/msg/EnvStep"
        steps = [reader.deserialize(raw, conn.msgtype) for conn, _, raw in reader.messages(connections=[conn])]
    episodes = {}
    for s in steps:
        episodes.setdefault(s.episode, []).append(s)
    assert len(episodes) == 3
    for e, pairs in enumerate(truth):
        got = episodes[e]
        assert [s.step for s in got] == list(range(len(pairs)))
        assert got[-1].truncated and not got[-1].terminated
        for k, (obs, action, _) in enumerate(pairs):
            np.testing.assert_allclose(got[k].observation, obs, rtol=0, atol=1e-12, err_msg=f"episode {e} step {k}")
            if k > 0:
                # Step k carries the action taken at step k - 1, in the task's actuator order,
                # and that step's task reward (the task file's: forward speed of the torso,
                # healthy 1, control cost 0.001), scored between the recorded states.
                np.testing.assert_allclose(got[k].action, pairs[k - 1][1], rtol=0, atol=0)
                forward = (pairs[k][2] - pairs[k - 1][2]) / (FRAME_SKIP * 0.0025)
                want = forward + 1.0 - 0.001 * float(np.sum(np.square(pairs[k - 1][1])))
                assert got[k].reward == pytest.approx(want, abs=1e-9), f"episode {e} step {k}"
    assert "rewards: the task's, scored between the recorded states" in out.stdout, out.stdout


def test_a_plain_bag_that_lacks_a_joint_is_refused_with_its_name(tmp_path):
    plain = tmp_path / "plain"
    record_scripted_controller(plain, episodes=1, steps=5, drop_joint="left_knee")
    out = convert(plain, tmp_path / "demos")
    assert out.returncode != 0
    assert "missing left_knee" in out.stderr, out.stderr
    assert not (tmp_path / "demos").exists()
    # A command topic that names no joints needs --command-joints.
    out = run_liayn("bag", "convert", str(plain), "--task", str(TASK), "-o", str(tmp_path / "d2"),
                    "--commands", "/forward_effort_controller/commands")
    assert out.returncode != 0 and "the controller's `joints` parameter" in out.stderr, out.stderr


def test_a_conversion_that_fails_half_way_leaves_no_bag(tmp_path):
    """Issue 38, point 6: a NaN command in the last of 3 episodes failed the conversion,
    and the output folder was still a valid bag of the 2 episodes before it: training took
    it, and a rerun was refused because the folder existed."""
    plain = tmp_path / "plain"
    record_scripted_controller(plain, episodes=3, steps=10, nan_command_in_episode=2)
    out = convert(plain, tmp_path / "demos")
    assert out.returncode != 0, out.stdout + out.stderr
    assert f"{tmp_path / 'demos'}: not written" in out.stderr, out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain"], sorted(p.name for p in tmp_path.iterdir())
    # A clean bag then converts into the same folder name.
    record_scripted_controller(tmp_path / "plain_ok", episodes=1, steps=10)
    assert convert(tmp_path / "plain_ok", tmp_path / "demos").returncode == 0
    assert (tmp_path / "demos" / "demos_0.mcap").is_file() and (tmp_path / "demos" / "metadata.yaml").is_file()


def test_sam_trains_from_a_converted_bag(tmp_path):
    plain, demos = tmp_path / "plain", tmp_path / "demos"
    record_scripted_controller(plain, episodes=3, steps=60)
    assert convert(plain, demos).returncode == 0
    run = tmp_path / "run"
    out = run_liayn("train", "--run-dir", str(run), "--no-progress", "--ros-args",
                    "--params-file", str(ROOT / "params" / "sam_wgangp_hopper.yaml"),
                    "-p", f"env:={TASK}", "-p", f"demos.path:={demos}", "-p", "demos.num:=3",
                    "-p", "demos.subsample:=1", "-p", "total_env_steps:=1200", "-p", "eval.every:=200",
                    "-p", "eval.episodes:=1", "-p", "threads:=1", "-p", "workers:=1", cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = (run / "metrics.csv").read_text().splitlines()
    assert len(rows) >= 3 and rows[-1].split(",")[1] == "1200", rows[-3:]


# ------------------------------------------------------------------------ a floating base

ANT_XML = Path(importlib.util.find_spec("gymnasium").submodule_search_locations[0]) / "envs" / "mujoco" / "assets" / "ant.xml"


def record_ant_with_odometry(bag: Path, steps: int = 40):
    """Gymnasium's Ant in the `mujoco` bindings under random torques at the control rate
    (frame skip 5 of 10 ms), recorded by rosbags' writer as a legged robot's stack publishes
    it: hinge joint states, the torso's `nav_msgs/Odometry` (pose in the world, twist in the
    torso's frame) 0.3 ms later, and the effort commands 1 ms after the state. Returns the
    (observation, action, torso x) the controller had at each step."""
    m = mujoco.MjModel.from_xml_path(str(ANT_XML))
    d = mujoco.MjData(m)
    T = TYPESTORE.types
    hinges = [i for i in range(m.njnt) if m.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    names = [m.joint(i).name for i in hinges]
    actuator_joints = [m.joint(m.actuator_trnid[a][0]).name for a in range(m.nu)]
    rng = np.random.default_rng(3)
    mujoco.mj_resetData(m, d)
    d.qpos[:] = m.qpos0 + rng.uniform(-0.1, 0.1, m.nq)
    d.qpos[3:7] /= np.linalg.norm(d.qpos[3:7])
    mujoco.mj_forward(m, d)
    truth = []
    t = START_NS

    def stamp(ns):
        return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)

    with RosbagsWriter(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        js = writer.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=TYPESTORE)
        odom = writer.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=TYPESTORE)
        cmd = writer.add_connection("/effort_controller/commands", "std_msgs/msg/Float64MultiArray", typestore=TYPESTORE)
        for k in range(steps + 1):
            header = T["std_msgs/msg/Header"](stamp=stamp(t), frame_id="")
            msg = T["sensor_msgs/msg/JointState"](
                header=header, name=names, position=np.array([d.qpos[m.jnt_qposadr[i]] for i in hinges]),
                velocity=np.array([d.qvel[m.jnt_dofadr[i]] for i in hinges]), effort=np.zeros(len(names)))
            writer.write(js, t, bytes(TYPESTORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")))
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, d.qpos[3:7])
            linear_body = rot.reshape(3, 3).T @ d.qvel[0:3]
            w, x, y, z = d.qpos[3:7]
            V3, P = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Point"]
            o = T["nav_msgs/msg/Odometry"](
                header=T["std_msgs/msg/Header"](stamp=stamp(t), frame_id="odom"), child_frame_id="torso",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](position=P(x=d.qpos[0], y=d.qpos[1], z=d.qpos[2]),
                                                     orientation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)),
                    covariance=np.zeros(36)),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=V3(x=linear_body[0], y=linear_body[1], z=linear_body[2]),
                                                       angular=V3(x=d.qvel[3], y=d.qvel[4], z=d.qvel[5])),
                    covariance=np.zeros(36)))
            writer.write(odom, t + 300_000, bytes(TYPESTORE.serialize_cdr(o, "nav_msgs/msg/Odometry")))
            obs = np.concatenate([d.qpos[2:], d.qvel, np.zeros(84)])  # no contact forces (AntZeroContacts)
            torso_x = d.xpos[m.body("torso").id][0]
            if k == steps:
                truth.append((obs, None, torso_x))
                break
            action = rng.uniform(-1, 1, m.nu)
            by_joint = dict(zip(actuator_joints, action))
            c = T["std_msgs/msg/Float64MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                                                    data=np.array([by_joint[j] for j in actuator_joints]))
            writer.write(cmd, t + 1_000_000, bytes(TYPESTORE.serialize_cdr(c, "std_msgs/msg/Float64MultiArray")))
            truth.append((obs, action, torso_x))
            d.ctrl[:] = action
            for _ in range(5):
                mujoco.mj_step(m, d)
            mujoco.mj_kinematics(m, d)
            t += 50_000_000
    return truth, actuator_joints


def test_a_floating_base_comes_from_its_odometry(tmp_path):
    plain, demos = tmp_path / "plain", tmp_path / "demos"
    truth, joints = record_ant_with_odometry(plain)
    args = ["bag", "convert", str(plain), "--task", "AntZeroContacts", "--commands", "/effort_controller/commands",
            "--command-joints", ",".join(joints)]
    # Without the odometry the torso's pose is not in the recording, and the task observes it.
    out = run_liayn(*args, "-o", str(tmp_path / "no_base"), timeout=120)
    assert out.returncode != 0 and "root" in out.stderr and "odometry" in out.stderr, out.stderr
    out = run_liayn(*args, "--odometry", "/odom", "-o", str(demos), timeout=120)
    assert out.returncode == 0, out.stderr
    assert "rewards: the task's, scored between the recorded states" in out.stdout, out.stdout
    with AnyReader([demos], default_typestore=TYPESTORE) as reader:
        (conn,) = [c for c in reader.connections if c.topic == "/w0/step"]
        steps = [reader.deserialize(raw, conn.msgtype) for conn, _, raw in reader.messages(connections=[conn])]
    assert [s.step for s in steps] == list(range(len(truth)))
    for k, (obs, _, x) in enumerate(truth):
        # The torso's height, orientation and twist (turned back into the world frame) are
        # the simulation's, as are the hinges.
        np.testing.assert_allclose(steps[k].observation, obs, rtol=0, atol=1e-9, err_msg=f"step {k}")
        if k > 0:
            forward = (x - truth[k - 1][2]) / 0.05
            want = forward + 1.0 - 0.5 * float(np.sum(np.square(truth[k - 1][1])))
            assert steps[k].reward == pytest.approx(want, abs=1e-6), f"step {k}"
    # A task without a floating base has no use for odometry.
    out = run_liayn("bag", "convert", str(plain), "--task", str(TASK), "--odometry", "/odom", "-o", str(tmp_path / "w"),
                    "--commands", "/effort_controller/commands", "--command-joints", ",".join(joints))
    assert out.returncode != 0 and "no floating base" in out.stderr, out.stderr
