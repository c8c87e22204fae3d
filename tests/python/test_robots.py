"""Robots from their URDF (docs/robots.md): the Unitree Go2 and the Franka Panda of
example-robot-data (PyPI), with no hand-written MJCF, compiled by liayn into MuJoCo.

An independent URDF reader (yourdfpy) reads each URDF; MuJoCo's own Python bindings compile
the MJCF liayn made of it (`liayn envs --mjcf`). The compiled model must have the URDF's
links as bodies, its movable joints with their types, axes, limits and masses, and exactly
the actuators the robot's hardware description names, in its order: for the Go2 a
ros2_control file written as a ROS 2 user writes one (read here with ElementTree), for the
Panda the task file's own list. Then rclpy reads the Go2's JointState from `liayn sim`, and
broken descriptions are refused with the file, element or joint named.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import shutil
import sysconfig
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np
import pytest
import yaml

from conftest import ROOT, run_liayn

yourdfpy = pytest.importorskip("yourdfpy")

ROBOTS_TASKS = ROOT / "tasks" / "robots"
ERD = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix" / "share" / "example-robot-data"
URDFS = {
    "go2": ERD / "robots" / "go2_description" / "urdf" / "go2.urdf",
    "panda": ERD / "robots" / "panda_description" / "urdf" / "panda.urdf",
}
MOVABLE = {"revolute": mujoco.mjtJoint.mjJNT_HINGE, "continuous": mujoco.mjtJoint.mjJNT_HINGE,
           "prismatic": mujoco.mjtJoint.mjJNT_SLIDE}


@pytest.fixture(autouse=True)
def robot_data(monkeypatch, tmp_path):
    if not ERD.is_dir():
        pytest.fail(f"example-robot-data is not installed at {ERD}: run launch_scripts/setup.sh")
    monkeypatch.setenv("EXAMPLE_ROBOT_DATA", str(ERD))
    monkeypatch.chdir(tmp_path)


def compiled(task: Path) -> mujoco.MjModel:
    out = run_liayn("envs", "--mjcf", str(task))
    assert out.returncode == 0, out.stderr
    return mujoco.MjModel.from_xml_string(out.stdout)


def described_joints(name: str) -> list[str]:
    """The driven joints as the robot's hardware description names them, read independently."""
    task = yaml.safe_load((ROBOTS_TASKS / f"{name}.yaml").read_text())
    robot = task["robot"]
    if "ros2_control" in robot:
        tree = ET.parse(ROBOTS_TASKS / robot["ros2_control"])
        return [j.get("name") for block in tree.getroot().iter("ros2_control") for j in block.findall("joint")]
    return robot["actuated_joints"]


@pytest.mark.parametrize("name", ["go2", "panda"])
def test_a_robot_compiles_from_its_urdf_with_the_urdfs_joints_and_the_described_actuators(name):
    urdf = yourdfpy.URDF.load(str(URDFS[name]), load_meshes=False, build_scene_graph=False,
                              load_collision_meshes=False, build_collision_scene_graph=False)
    m = compiled(ROBOTS_TASKS / f"{name}.yaml")
    task = yaml.safe_load((ROBOTS_TASKS / f"{name}.yaml").read_text())
    # A reaching task's target (robot.target) is a body of the task's, not of the robot's.
    has_target = "target" in task["robot"]
    target_joints = {"target_x", "target_y", "target_z"} if has_target else set()

    bodies = {m.body(i).name for i in range(1, m.nbody)} - ({"target"} if has_target else set())
    assert bodies == {link.name for link in urdf.robot.links}, "one body per link, named as the link"
    masses = sum(link.inertial.mass for link in urdf.robot.links if link.inertial is not None)
    robot_mass = sum(m.body_mass[i] for i in range(1, m.nbody) if m.body(i).name != "target")
    assert robot_mass == pytest.approx(masses, rel=1e-12)

    movable = [j for j in urdf.robot.joints if j.type in MOVABLE]
    mj_joints = {m.joint(i).name: i for i in range(m.njnt)
                 if m.jnt_type[i] != mujoco.mjtJoint.mjJNT_FREE and m.joint(i).name not in target_joints}
    assert set(mj_joints) == {j.name for j in movable}, "the movable joints, and no fixed one"
    for joint in movable:
        i = mj_joints[joint.name]
        assert m.jnt_type[i] == MOVABLE[joint.type], joint.name
        axis = np.asarray(joint.axis, dtype=float)
        np.testing.assert_allclose(m.jnt_axis[i], axis / np.linalg.norm(axis), atol=1e-12, err_msg=joint.name)
        assert m.body(m.jnt_bodyid[i]).name == joint.child, "the joint moves its child link"
        if joint.type == "continuous":
            assert not m.jnt_limited[i], joint.name
        else:
            assert m.jnt_limited[i], joint.name
            np.testing.assert_allclose(m.jnt_range[i], [joint.limit.lower, joint.limit.upper], err_msg=joint.name)
        np.testing.assert_allclose(m.jnt_actfrcrange[i], [-joint.limit.effort, joint.limit.effort], err_msg=joint.name)
    mimics = [j for j in movable if j.mimic is not None]
    assert m.neq == len(mimics)

    described = described_joints(name)
    actuators = [m.actuator(a).name for a in range(m.nu)]
    assert actuators == described, "the actuators are the description's joints, in its order"
    for a in range(m.nu):
        assert m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
        assert m.joint(m.actuator_trnid[a, 0]).name == described[a]
    free = [i for i in range(m.njnt) if m.jnt_type[i] == mujoco.mjtJoint.mjJNT_FREE]
    assert len(free) == (1 if task["robot"]["base"] == "floating" else 0)


def test_the_go2_stands_on_its_feet_under_a_pd_hold_in_mujoco():
    """The compiled physics is sane: from the task's reset pose, a joint PD through the
    effort actuators (within the URDF's torque limits) keeps the base off the floor and level."""
    m = compiled(ROBOTS_TASKS / "go2.yaml")
    d = mujoco.MjData(m)
    task = yaml.safe_load((ROBOTS_TASKS / "go2.yaml").read_text())
    d.qpos[2] = task["robot"]["base_height"]
    for joint, value in task["reset"]["joint_positions"].items():
        d.qpos[m.joint(joint).qposadr[0]] = value
    target = d.qpos.copy()
    mujoco.mj_forward(m, d)
    for _ in range(1500):  # 3 s
        for a in range(m.nu):
            j = m.actuator_trnid[a, 0]
            q, v = m.jnt_qposadr[j], m.jnt_dofadr[j]
            d.ctrl[a] = 60.0 * (target[q] - d.qpos[q]) - 2.0 * d.qvel[v]
        mujoco.mj_step(m, d)
    assert d.qpos[2] > 0.2, f"the base sank to {d.qpos[2]:.3f} m"
    up = np.zeros(9)
    mujoco.mju_quat2Mat(up, d.qpos[3:7])
    assert up[8] > 0.95, "the base stays level"
    assert np.abs(d.qvel).max() < 0.05, "and comes to rest"


def test_the_panda_reach_target_stays_put_and_the_scripted_controller_reaches_it():
    """The target liayn adds (robot.target) is a body on three slides that neither falls nor
    collides, and launch_scripts/scripted_arm.py, the demonstrator, brings the hand to it
    through the position servos, well ahead of holding the start pose."""
    import sys
    sys.path.insert(0, str(ROOT / "launch_scripts"))
    from scripted_arm import ARM, TARGET, ReachController

    out = run_liayn("envs", "--mjcf", str(ROBOTS_TASKS / "panda.yaml"))
    assert out.returncode == 0, out.stderr
    m = mujoco.MjModel.from_xml_string(out.stdout)
    d = mujoco.MjData(m)
    task = yaml.safe_load((ROBOTS_TASKS / "panda.yaml").read_text())
    box = np.array([task["reset"]["joint_noise"][n] for n in TARGET])
    rng = np.random.default_rng(0)
    tcp, target = m.body("panda_hand_tcp").id, m.body("target").id
    ready = np.array([task["reset"]["joint_positions"].get(n, 0.0) for n in ARM])

    def episode(policy, offset):
        mujoco.mj_resetData(m, d)
        d.qpos[[m.joint(n).qposadr[0] for n in ARM]] = ready
        d.qpos[[m.joint(n).qposadr[0] for n in TARGET]] = offset
        mujoco.mj_forward(m, d)
        start = d.xpos[target].copy()
        distance = 0.0
        for _ in range(task["horizon"]):
            q = d.qpos[[m.joint(n).qposadr[0] for n in ARM]].copy()
            d.ctrl[:] = policy(q, offset)
            for _ in range(10):  # 50 Hz over 2 ms
                mujoco.mj_step(m, d)
            distance += np.linalg.norm(d.xpos[tcp] - d.xpos[target])
        np.testing.assert_allclose(d.xpos[target], start, atol=1e-6, err_msg="the target stays where the reset put it")
        return -distance, np.linalg.norm(d.xpos[tcp] - d.xpos[target])

    controller = ReachController(out.stdout)
    scripted, held, final = [], [], []
    for _ in range(5):
        offset = rng.uniform(-1, 1, 3) * box
        ret, end = episode(controller.command, offset)
        scripted.append(ret)
        final.append(end)
        held.append(episode(lambda q, o: ready, offset)[0])
    assert sum(e < 0.02 for e in final) >= 4, f"the hand ends within 2 cm of most targets: {final}"
    assert np.mean(scripted) > 0.5 * np.mean(held), f"scripted {scripted}, holding the pose {held}"


def test_the_scripted_trot_walks_the_go2_forward_through_its_position_servos():
    """tasks/robots/go2_trot.yaml drives the Go2 in position, the interface its ros2_control
    description offers beside effort, with the servo gains of the task file; the trot of
    launch_scripts/scripted_trot.py, the demonstrator, carries the base forward upright."""
    import sys
    sys.path.insert(0, str(ROOT / "launch_scripts"))
    from scripted_trot import JOINTS, Trot

    task = yaml.safe_load((ROBOTS_TASKS / "go2_trot.yaml").read_text())
    m = compiled(ROBOTS_TASKS / "go2_trot.yaml")
    d = mujoco.MjData(m)
    assert [m.actuator(a).name for a in range(m.nu)] == JOINTS == described_joints("go2")
    kp = task["robot"]["servo"]["kp"]
    assert all(m.actuator_gainprm[a, 0] == kp for a in range(m.nu)), "position servos of the task's gain"
    d.qpos[2] = task["robot"]["base_height"]
    for joint, value in task["reset"]["joint_positions"].items():
        d.qpos[m.joint(joint).qposadr[0]] = value
    mujoco.mj_forward(m, d)
    trot, base = Trot(), m.body("base").id
    for k in range(250):  # 5 s at 50 Hz
        d.ctrl[:] = trot.command(0.02 * k)
        for _ in range(10):
            mujoco.mj_step(m, d)
    up = np.zeros(9)
    mujoco.mju_quat2Mat(up, d.qpos[3:7])
    assert d.xpos[base][0] > 2.0, f"the base went {d.xpos[base][0]:.2f} m in 5 s"
    assert d.xpos[base][2] > 0.2 and up[8] > 0.9, "and stays up"


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def go2_task(tmp_path: Path, **robot_overrides) -> Path:
    task = yaml.safe_load((ROBOTS_TASKS / "go2.yaml").read_text())
    task["name"] = f"go2_{len(list(tmp_path.iterdir()))}"
    task["robot"]["ros2_control"] = str(ROBOTS_TASKS / "go2.ros2_control.xml")
    task["robot"].update(robot_overrides)
    return write(tmp_path / f"{task['name']}.yaml", yaml.safe_dump(task))


def refused(task: Path) -> str:
    out = run_liayn("envs", str(task))
    assert out.returncode != 0, f"{task} was accepted"
    return out.stderr


def test_bad_urdfs_and_descriptions_are_refused_with_what_is_at_fault(tmp_path):
    control = (ROBOTS_TASKS / "go2.ros2_control.xml").read_text()
    unknown = write(tmp_path / "unknown.xml", control.replace('name="FL_hip_joint"', 'name="FL_hip"'))
    err = refused(go2_task(tmp_path, ros2_control=str(unknown)))
    assert 'joint "FL_hip": the URDF has no such joint' in err and "unknown.xml" in err, err

    both = '<command_interface name="effort"/>\n      <command_interface name="position"/>'
    assert both in control
    odd = control.replace(both, '<command_interface name="acceleration"/>', 1)
    err = refused(go2_task(tmp_path, ros2_control=str(write(tmp_path / "odd.xml", odd))))
    assert 'joint "FL_hip_joint": it offers acceleration, none of which liayn drives' in err, err

    err = refused(_go2_copy(tmp_path, "gone"))
    assert "thigh_gone.stl resolves to" in err and "does not exist" in err, err

    err = refused(_go2_copy(tmp_path, "nowhere"))
    assert 'no package "nowhere_robot_data"' in err and "AMENT_PREFIX_PATH" in err, err

    err = refused(go2_task(tmp_path, base="flying"))
    assert "robot.base: unknown variant `flying`" in err, err


def _go2_copy(tmp_path: Path, fault: str) -> Path:
    """The Go2's URDF copied with one mesh made missing, or its package made unknown."""
    text = URDFS["go2"].read_text()
    if fault == "gone":
        text = text.replace("collisions/thigh_convex.stl", "collisions/thigh_gone.stl", 1)
    else:
        text = text.replace("package://example-robot-data/", "package://nowhere_robot_data/", 1)
    urdf = write(tmp_path / f"go2_{fault}.urdf", text)
    task = yaml.safe_load((ROBOTS_TASKS / "go2.yaml").read_text())
    task["name"] = f"go2_{fault}"
    task["model"] = str(urdf)
    task["robot"]["ros2_control"] = str(ROBOTS_TASKS / "go2.ros2_control.xml")
    return write(tmp_path / f"go2_{fault}.yaml", yaml.safe_dump(task))


# ------------------------------------------------- the simulator node, seen by an independent peer

rclpy = pytest.importorskip("rclpy")
from nav_msgs.msg import Odometry  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from test_rclpy import ros  # noqa: E402,F401  (the rclpy node fixture)


def test_rclpy_reads_the_go2s_joint_states_and_odometry_from_liayn_sim(liayn, ros, ros_namespace):  # noqa: F811
    ns = ros_namespace
    states, odometry = [], []
    ros.create_subscription(JointState, f"{ns}/joint_states", states.append, 10)
    ros.create_subscription(Odometry, f"{ns}/odom", odometry.append, 10)
    sim = liayn("sim", "--task", str(ROBOTS_TASKS / "go2.yaml"), "--policy", "random", "--rate", "1",
                "--ros-args", "-r", f"__ns:={ns}")
    assert ros.spin_until(lambda: len(states) >= 10, 30), sim.stderr()
    m = compiled(ROBOTS_TASKS / "go2.yaml")
    hinges = [m.joint(i).name for i in range(m.njnt) if m.jnt_type[i] != mujoco.mjtJoint.mjJNT_FREE]
    last = states[-1]
    assert list(last.name) == hinges
    assert set(last.name) == set(described_joints("go2")), "every joint the ros2_control file drives"
    assert len(last.position) == len(last.velocity) == 12
    assert ros.spin_until(lambda: len({tuple(s.position) for s in states}) >= 5, 10), "the robot moves"
    # The floating base, as a state estimator publishes it: each joint state's stamp, the
    # base link's pose in `odom` (a unit quaternion, the base above the floor), its twist.
    assert ros.spin_until(lambda: len(odometry) >= 10, 10), sim.stderr()
    stamps = {(s.header.stamp.sec, s.header.stamp.nanosec) for s in states}
    assert any((o.header.stamp.sec, o.header.stamp.nanosec) in stamps for o in odometry)
    o = odometry[-1]
    assert (o.header.frame_id, o.child_frame_id) == ("odom", "base")
    q = o.pose.pose.orientation
    assert abs(np.linalg.norm([q.x, q.y, q.z, q.w]) - 1) < 1e-6
    assert 0.05 < o.pose.pose.position.z < 0.6
    assert len(o.pose.covariance) == 36
    sim.kill()


def test_a_randomised_robot_draws_and_logs_its_dynamics_every_episode(tmp_path, domain_id):
    task = go2_task(tmp_path, base_height=0.33)
    text = yaml.safe_load(task.read_text())
    text["randomize"] = {"mass": [0.8, 1.2], "friction": [0.7, 1.3], "actuator_gain": [0.9, 1.1],
                         "latency_steps": [0, 2], "push": {"body": "base", "every_steps": 20, "force": 30}}
    task.write_text(yaml.safe_dump(text))
    run = run_liayn("sim", "--task", str(task), "--policy", "random", "--episodes", "3", "--rate", "0",
                    "--ros-args", "-r", "__ns:=/dr", domain=domain_id, timeout=60)
    assert run.returncode == 0, run.stderr
    lines = [line.split("dynamics: ", 1)[1] for line in run.stderr.splitlines() if "dynamics: " in line]
    assert len(lines) >= 3 and len(set(lines)) == len(lines), lines
    import re
    for line in lines:
        lo, hi = map(float, re.search(r"mass x([\d.]+)-([\d.]+)", line).groups())
        assert 0.8 <= lo < hi <= 1.2 and "push 30 N every 20 steps" in line, line


# ------------------------------------------------------------ the gap: a policy under model error

def test_evaluate_measures_the_return_kept_under_each_perturbation(tmp_path):
    import csv
    out = tmp_path / "gap"
    run = run_liayn("evaluate", str(ROOT / "experts" / "Hopper") + ":expert", "--perturb", "mass=0.8:1.2:3",
                    "--perturb", "latency=0:1", "--episodes", "2", "-o", str(out), timeout=120)
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader((out / "robustness.csv").open()))
    assert [(r["quantity"], float(r["value"])) for r in rows] == [
        ("nominal", 1.0), ("mass", 0.8), ("mass", 1.0), ("mass", 1.2), ("latency", 0.0), ("latency", 1.0)]
    by = {(r["quantity"], float(r["value"])): r for r in rows}
    nominal = float(by[("nominal", 1.0)]["return_mean"])
    assert nominal > 3000, "the expert holds on the nominal model"
    for same in [("mass", 1.0), ("latency", 0.0)]:
        assert float(by[same]["return_mean"]) == nominal, "the nominal value plays the same episodes"
        assert float(by[same]["kept"]) == 1.0
    assert float(by[("latency", 1.0)]["kept"]) < 0.9, "an action a step late costs the expert"
    for name in ["mass", "latency"]:
        assert (out / f"return_vs_{name}.png").stat().st_size > 1000
    assert "| mass 1.2 |" in run.stdout and "| nominal |" in run.stdout

    # --floor: the share kept is measured from the return of doing nothing.
    floored = run_liayn("evaluate", str(ROOT / "experts" / "Hopper"), "--perturb", "latency=0:1", "--episodes", "2",
                        "--floor", "-500", "-o", str(tmp_path / "floored"), timeout=120)
    assert floored.returncode == 0, floored.stderr
    late = {r["quantity"] + r["value"]: r for r in csv.DictReader((tmp_path / "floored" / "robustness.csv").open())}
    want = (float(late["latency1"]["return_mean"]) + 500) / (nominal + 500)
    assert float(late["latency1"]["kept"]) == pytest.approx(want, rel=1e-12)

    again = run_liayn("evaluate", str(ROOT / "experts" / "Hopper"), "--perturb", "mass=1,2", "-o", str(out))
    assert again.returncode != 0 and "robustness.csv exists" in again.stderr, again.stderr
    bad = run_liayn("evaluate", str(ROOT / "experts" / "Hopper"), "--perturb", "weight=1:2:3", "-o", str(tmp_path / "b"))
    assert bad.returncode != 0 and '"weight" is not a perturbation' in bad.stderr, bad.stderr
    other = run_liayn("evaluate", str(ROOT / "experts" / "Hopper"), "--task", "Walker2d", "--perturb", "mass=1,2",
                      "-o", str(tmp_path / "c"))
    assert other.returncode != 0 and "is for Hopper" in other.stderr, other.stderr


def test_the_pandas_rate_and_actuators_come_from_its_controller_manager_file(tmp_path):
    """tasks/robots/panda_controllers.yaml (a ros2_control controller_manager file) stands for
    the Panda task's rate and actuators: the same env as tasks/robots/panda.yaml's own keys,
    and a controller whose joints or interface the robot cannot take is refused by name."""
    def panda_with(controllers: str, name: str, **control) -> Path:
        task = yaml.safe_load((ROBOTS_TASKS / "panda.yaml").read_text())
        task["name"] = name
        task["model"] = str(URDFS["panda"])
        task["robot"]["package_paths"] = [str(ERD / "..")]
        del task["control"]["rate_hz"]
        task["control"].update(controllers=controllers, controller="arm_controller", **control)
        return write(tmp_path / f"{name}.yaml", yaml.safe_dump(task))

    shipped = str(ROBOTS_TASKS / "panda_controllers.yaml")
    out = run_liayn("envs", str(panda_with(shipped, "panda_cm")))
    assert out.returncode == 0, out.stderr
    own = run_liayn("envs", str(ROBOTS_TASKS / "panda.yaml"))

    def row(text: str, name: str) -> list[str]:
        return next(line.split()[1:5] for line in text.splitlines() if line.startswith(name + " "))

    # obs, act, horizon and dt (50 Hz: 0.0200 s) as the task's own control keys give them.
    assert row(out.stdout, "panda_cm") == row(own.stdout, "panda") == ["17", "7", "150", "0.0200"], out.stdout

    text = Path(shipped).read_text()
    fingers = write(tmp_path / "fingers.yaml", text.replace("panda_joint7]", "panda_joint7, panda_finger_joint1]"))
    err = refused(panda_with(str(fingers), "panda_fingers"))
    assert 'joints[7] "panda_finger_joint1" has no actuator' in err, err
    effort = write(tmp_path / "effort.yaml", text.replace("position_controllers/JointGroupPositionController",
                                                         "effort_controllers/JointGroupEffortController"))
    err = refused(panda_with(str(effort), "panda_effort"))
    assert "command_interface is position" in err and "commands effort" in err, err
    fast = write(tmp_path / "fast.yaml", text.replace("update_rate: 50", "update_rate: 1000"))
    err = refused(panda_with(str(fast), "panda_fast", rate_hz=50))
    assert "rate_hz is 50 Hz, but the controller_manager's update_rate is 1000 Hz" in err, err


def test_the_shipped_go2_demonstrations_carry_the_base_in_its_own_frame():
    """bags/go2_trot_base, read by mcap's own ROS 2 decoder (the schema the bag carries):
    the scripted trot's 21 recorded episodes (joint states, commands and odometry, converted
    under tasks/robots/go2_trot_base.yaml). Each observation is the 12 joints' positions and
    velocities and the base's gravity direction, angular and linear velocity in its frame;
    the rewards were scored from the recording (the simulator's own returns were 394-408)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    episodes: dict[int, list] = {}
    with open(ROOT / "bags" / "go2_trot_base" / "go2_trot_base_0.mcap", "rb") as f:
        for _, _, _, step in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            episodes.setdefault(step.episode, []).append(step)
    assert len(episodes) == 21
    returns = []
    for steps in episodes.values():
        obs = np.array([s.observation for s in steps])
        assert obs.shape[1] == 12 + 12 + 9
        gravity, linear = obs[:, 24:27], obs[:, 30:33]
        assert np.allclose(np.linalg.norm(gravity, axis=1), 1.0, atol=1e-6)
        assert (gravity[:, 2] < -0.85).all(), "upright: gravity along the base's -z, within 30 degrees"
        assert 0.3 < linear[:, 0].mean() < 1.5, "trotting forward along the base's +x (m/s)"
        returns.append(sum(s.reward for s in steps))
    assert all(r > 380 for r in returns[1:]), returns  # the first is a fragment: the controller joined late
