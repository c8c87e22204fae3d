"""Task files (docs/task_files.md) on MJCF models nobody here wrote: dm_control's suite
(cheetah, walker, quadruped, manipulator; with their relative includes) and Gymnasium's
own assets (reacher, pusher, swimmer), from the PyPI packages.

For each shipped task file under `tasks/`, an independent re-implementation of its
observation and reward with the `mujoco` Python bindings, on the same model file, is
compared with liayn's (through `liayn-env-probe`) state by state and step by step. Then
`liayn sim --task FILE` runs two of them and rclpy (the ROS 2 client library, on Fast DDS)
reads their `sensor_msgs/JointState`. The user-side task files written here in the test
(manipulator, pusher, swimmer) only need to load and step.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from conftest import ROOT, run_liayn
from test_envs_vs_gymnasium import PROBE, Probe

TASKS = ROOT / "tasks"


def package_dir(name: str) -> Path:
    spec = importlib.util.find_spec(name)
    if spec is None or not spec.submodule_search_locations:
        pytest.fail(f"{name} is not installed: run launch_scripts/setup.sh (tests/requirements-models.txt)")
    return Path(spec.submodule_search_locations[0])


DMC_SUITE = package_dir("dm_control") / "suite"
GYM_ASSETS = package_dir("gymnasium") / "envs" / "mujoco" / "assets"


@pytest.fixture(autouse=True)
def model_dirs(monkeypatch, tmp_path):
    """The variables the shipped task files name their models by; MuJoCo's log out of the repo."""
    monkeypatch.setenv("DM_CONTROL_SUITE", str(DMC_SUITE))
    monkeypatch.setenv("GYMNASIUM_MUJOCO_ASSETS", str(GYM_ASSETS))
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def probe(model_dirs):
    p = Probe(PROBE)
    yield p
    p.close()


# ----------------------------------------------------------- the reference, in mujoco-python


def jid(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)


def bid(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)


def qpos_of(m, joints):
    """qpos addresses of hinge/slide joints by name."""
    return [m.jnt_qposadr[jid(m, j)] for j in joints]


def sensor(m, d, name):
    s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)
    a = m.sensor_adr[s]
    return d.sensordata[a : a + m.sensor_dim[s]]


def body_velocity(m, d, name):
    out = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, bid(m, name), out, 0)
    return out


def obs_dmc_cheetah(m, d):
    return np.concatenate([d.qpos[1:], d.qvel])


def obs_dmc_walker(m, d):
    # walker.xml orders its root joints rootz, rootx, rooty; rootx is left out.
    keep = [i for i in range(m.njnt) if m.joint(i).name != "rootx"]
    return np.concatenate([d.qpos[[m.jnt_qposadr[i] for i in keep]], np.clip(d.qvel, -10, 10)])


def obs_dmc_quadruped(m, d):
    root = jid(m, "root")
    assert m.jnt_qposadr[root] == 0 and m.jnt_dofadr[root] == 0
    imu = np.concatenate([sensor(m, d, n) for n in ("imu_accel", "imu_gyro", "velocimeter")])
    return np.concatenate([d.qpos[7:], d.qvel[6:], np.clip(imu, -50, 50), body_velocity(m, d, "torso"),
                           d.xpos[bid(m, "torso")]])


def obs_gym_reacher(m, d):
    return np.concatenate([d.qpos, d.qvel[:2], d.xpos[bid(m, "fingertip")], d.xpos[bid(m, "target")]])


def reward_forward(body, healthy, ctrl_w):
    def reward(m, d, x_before, action, dt):
        forward = (d.xpos[bid(m, body)][0] - x_before) / dt
        return forward + healthy - ctrl_w * np.sum(np.square(action))
    return reward


def reward_reacher(m, d, x_before, action, dt):
    dist = np.linalg.norm(d.xpos[bid(m, "fingertip")] - d.xpos[bid(m, "target")])
    return -dist - 1.0 * np.sum(np.square(action))


# file, model, frame skip, observation, reward, body whose x the forward term reads
REFERENCE = {
    "dmc_cheetah": (DMC_SUITE / "cheetah.xml", 1, obs_dmc_cheetah, reward_forward("torso", 0.0, 0.1), "torso"),
    "dmc_walker": (DMC_SUITE / "walker.xml", 10, obs_dmc_walker, reward_forward("torso", 1.0, 0.001), "torso"),
    "dmc_quadruped": (DMC_SUITE / "quadruped.xml", 4, obs_dmc_quadruped, reward_forward("torso", 1.0, 0.01),
                      "torso"),
    "gym_reacher": (GYM_ASSETS / "reacher.xml", 2, obs_gym_reacher, reward_reacher, "fingertip"),
}


def test_every_shipped_task_file_is_listed_with_its_sizes():
    out = run_liayn("envs", "--json", str(TASKS))
    assert out.returncode == 0, out.stderr
    rows = {r["name"]: r for r in json.loads(out.stdout) if "task_file" in r}
    assert set(rows) == set(REFERENCE), rows
    for name, (xml, frame_skip, observe, _, _) in REFERENCE.items():
        m = mujoco.MjModel.from_xml_path(str(xml))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        r = rows[name]
        assert r["obs_dim"] == len(observe(m, d)), name
        assert r["act_dim"] == m.nu, name
        assert r["dt"] == pytest.approx(frame_skip * m.opt.timestep), name
        assert Path(r["model"]) == xml.resolve(), name
    assert rows["dmc_quadruped"]["command_interface"] == "position"
    assert rows["dmc_cheetah"]["command_interface"] == "effort"


@pytest.mark.parametrize("name", list(REFERENCE))
def test_a_task_file_observes_and_steps_as_mujoco_python_does(probe, name):
    xml, frame_skip, observe, reward, forward_body = REFERENCE[name]
    task = str(TASKS / f"{name}.yaml")
    m = mujoco.MjModel.from_xml_path(str(xml))
    d = mujoco.MjData(m)
    spec = probe.ask_ok({"op": "spec", "env": task})
    low, high = np.array(spec["action_low"]), np.array(spec["action_high"])
    assert np.array_equal(low, m.actuator_ctrlrange[:, 0]) and np.array_equal(high, m.actuator_ctrlrange[:, 1])
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    assert spec["joint_names"] == [m.joint(i).name for i in range(m.njnt) if int(m.jnt_type[i]) in one_dof]
    rng = np.random.default_rng(0)
    for trial in range(5):
        mujoco.mj_resetData(m, d)
        qpos = m.qpos0 + rng.uniform(-0.1, 0.1, m.nq)
        qvel = rng.normal(0.0, 0.5, m.nv)
        action = rng.uniform(low, high)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        mujoco.mj_rnePostConstraint(m, d)
        expected_before = observe(m, d)
        x_before = d.xpos[bid(m, forward_body)][0]
        d.ctrl[:] = action
        for _ in range(frame_skip):
            mujoco.mj_step(m, d)
        mujoco.mj_rnePostConstraint(m, d)

        got = probe.ask_ok({"env": task, "qpos": qpos.tolist(), "qvel": qvel.tolist(), "action": action.tolist()})
        np.testing.assert_allclose(got["obs_before"], expected_before, rtol=1e-9, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(got["qpos"], d.qpos, rtol=1e-9, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(got["qvel"], d.qvel, rtol=1e-9, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(got["obs"], observe(m, d), rtol=1e-9, atol=1e-9, err_msg=name)
        dt = frame_skip * m.opt.timestep
        assert got["reward"] == pytest.approx(reward(m, d, x_before, action, dt), rel=1e-9, abs=1e-9), name


def test_terminations_of_the_shipped_task_files(probe):
    walker = str(TASKS / "dmc_walker.yaml")
    m = mujoco.MjModel.from_xml_path(str(DMC_SUITE / "walker.xml"))
    zero = [0.0] * m.nu
    standing = probe.ask_ok({"env": walker, "qpos": m.qpos0.tolist(), "qvel": [0.0] * m.nv, "action": zero})
    assert not standing["terminated"]
    fallen = m.qpos0.copy()
    fallen[qpos_of(m, ["rootz"])[0]] = -0.9  # torso 0.4 m above the floor (min 0.8)
    assert probe.ask_ok({"env": walker, "qpos": fallen.tolist(), "qvel": [0.0] * m.nv, "action": zero})["terminated"]
    pitched = m.qpos0.copy()
    pitched[qpos_of(m, ["rooty"])[0]] = 1.3  # beyond max 1.0 rad
    assert probe.ask_ok({"env": walker, "qpos": pitched.tolist(), "qvel": [0.0] * m.nv, "action": zero})["terminated"]


# ------------------------------------------------- task files a user writes for other models


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_user_task_files_on_more_foreign_models(tmp_path, probe):
    manipulator = write(tmp_path / "manipulator.yaml", f"""
name: user_manipulator
model: {DMC_SUITE / 'manipulator.xml'}
control: {{frame_skip: 10, actuators: [root, shoulder, elbow, wrist], command_interface: effort}}
observation:
  - joint_positions: {{joints: [arm_root, arm_shoulder, arm_elbow, arm_wrist]}}
  - joint_velocities: {{joints: [arm_root, arm_shoulder, arm_elbow, arm_wrist]}}
  - body_positions: {{names: [hand, ball]}}
reward:
  distance: {{from: {{site: grasp}}, to: {{body: ball}}}}
horizon: 200
""")
    pusher = write(tmp_path / "pusher.yaml", """
name: user_pusher
model: ${GYMNASIUM_MUJOCO_ASSETS}/pusher.xml
control: {frame_skip: 5, command_interface: effort}
observation:
  - joint_positions: {exclude: [goal_slidey, goal_slidex]}
  - joint_velocities: {exclude: [obj_slidey, obj_slidex, goal_slidey, goal_slidex]}
  - body_positions: {names: [tips_arm, object, goal]}
reward:
  distance: {from: {body: object}, to: {body: goal}}
  control_cost: 0.1
horizon: 100
""")
    swimmer = write(tmp_path / "swimmer.yaml", """
name: user_swimmer
model: ${GYMNASIUM_MUJOCO_ASSETS}/swimmer.xml
control: {frame_skip: 4, command_interface: effort}
observation:
  - joint_positions: {exclude: [slider1, slider2]}
  - joint_velocities: {}
reward: {forward: {body: torso}, control_cost: 0.0001}
""")
    sizes = {}
    for path, act_dim in [(manipulator, 4), (pusher, 7), (swimmer, 2)]:
        spec = probe.ask_ok({"op": "spec", "env": str(path)})
        assert spec["spec"]["act_dim"] == act_dim, spec
        sizes[path.stem] = spec["spec"]["obs_dim"]
        reset = probe.ask_ok({"op": "reset", "env": str(path), "seed": 1})
        step = probe.ask_ok({"env": str(path), "qpos": reset["qpos"], "qvel": reset["qvel"], "action": [0.1] * act_dim})
        assert len(step["obs"]) == sizes[path.stem] and np.isfinite(step["reward"])
    assert sizes == {"manipulator": 4 + 4 + 6, "pusher": 9 + 7 + 9, "swimmer": 3 + 5}

    # The manipulator's actuators are motors; commands declared as positions are refused,
    # naming the first actuator and what it takes.
    refused = write(tmp_path / "refused.yaml", manipulator.read_text().replace(
        "name: user_manipulator", "name: user_manipulator_servo").replace(
        "command_interface: effort", "command_interface: position"))
    reply = probe.ask({"op": "spec", "env": str(refused)})
    assert "error" in reply, reply
    assert '"root"' in reply["error"] and "command_interface" in reply["error"] and "effort" in reply["error"], reply


def test_a_bad_task_file_is_refused_by_the_nodes_with_the_name_at_fault(tmp_path):
    bad = write(tmp_path / "bad.yaml", (TASKS / "dmc_cheetah.yaml").read_text().replace(
        "exclude: [rootx]", "exclude: [root_x]"))
    out = run_liayn("sim", "--task", str(bad), "--steps", "1", cwd=tmp_path, timeout=30)
    assert out.returncode != 0
    assert "observation[0].joint_positions.exclude[0]" in out.stderr and '"root_x"' in out.stderr, out.stderr
    assert "rootx" in out.stderr, out.stderr  # the model's joints are listed


def test_the_trainer_takes_a_task_file(tmp_path):
    """TD3 on the task file's reward (as `liayn expert` trains), evaluated on its horizon."""
    run = tmp_path / "run"
    out = run_liayn("train", "--run-dir", str(run), "--no-progress", "--ros-args",
                    "--params-file", str(ROOT / "params" / "td3_expert_hopper.yaml"),
                    "-p", f"env:={TASKS / 'gym_reacher.yaml'}", "-p", "total_env_steps:=2000",
                    "-p", "warmup_steps:=500", "-p", "eval.every:=250", "-p", "eval.episodes:=2",
                    "-p", "threads:=1", cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    rows = (run / "metrics.csv").read_text().splitlines()
    header = rows[0].split(",")
    evals = [dict(zip(header, r.split(","))) for r in rows[1:]]
    assert len(evals) >= 4 and evals[-1]["env_steps"] == "2000", evals
    # Reacher's reward is a negative distance and control cost over 50 steps.
    assert all(-100 < float(e["eval_return_mean"]) < 0 and float(e["eval_length_mean"]) == 50 for e in evals), evals


# ------------------------------------------------- the simulator node, seen by an independent peer


rclpy = pytest.importorskip("rclpy")
from sensor_msgs.msg import JointState  # noqa: E402
from test_rclpy import ros  # noqa: E402,F401  (the rclpy node fixture)


@pytest.mark.parametrize("name,xml", [("dmc_cheetah", DMC_SUITE / "cheetah.xml"),
                                      ("gym_reacher", GYM_ASSETS / "reacher.xml")])
def test_joint_states_of_a_foreign_model_reach_rclpy(liayn, ros, ros_namespace, name, xml):  # noqa: F811
    ns = ros_namespace
    joints = []
    ros.create_subscription(JointState, f"{ns}/joint_states", joints.append, 10)
    sim = liayn("sim", "--task", str(TASKS / f"{name}.yaml"), "--policy", "random", "--rate", "1",
                "--ros-args", "-r", f"__ns:={ns}")
    assert ros.spin_until(lambda: len(joints) >= 10, 30), sim.stderr()
    m = mujoco.MjModel.from_xml_path(str(xml))
    names = [m.joint(i).name for i in range(m.njnt)]
    last = joints[-1]
    assert list(last.name) == names
    assert len(last.position) == len(names) == len(last.velocity)
    assert ros.spin_until(lambda: len({tuple(j.position) for j in joints}) >= 5, 10), "the model moves"
    sim.kill()
