"""liayn_env against Gymnasium, state by state.

For each of the six environments we collect states from Gymnasium rollouts with random
actions, plus reset states drawn by each side. Each state is set both in Gymnasium
(`env.unwrapped.set_state`) and in liayn (through the `liayn-env-probe` binary); we
compare the observation there, then step both with the same action and compare the
reward and its terms, the next observation, the next (qpos, qvel) and `terminated`.
The compiled models themselves are compared field by field first.

Which Gymnasium env carries the Gym v3 (pendulum: v2) semantics:

- InvertedDoublePendulum-v4, Hopper-v4, Walker2d-v4, HalfCheetah-v4: all of it.
- Ant-v4 with `use_contact_forces=True`: all of it (111-entry observation with clipped
  contact forces, contact cost in the reward).
- Humanoid-v4: observation (376), termination, forward, healthy and control terms. It has
  no contact cost, so the contact cost, and with it the v3 total
  `v4 reward - contact cost`, are checked against Humanoid-v5, which restored v3's term
  (5e-7 * sum cfrc_ext^2, capped at 10). v5's observation (348 entries, world body
  dropped) and its healthy reward (0 on unhealthy steps) are not v3 and are not compared.

Deliberate differences, and how the test deals with them:

- Gymnasium's `set_state` leaves `cfrc_ext` as the previous step left it; liayn's
  recomputes it for the new state. After Gymnasium's `set_state` the test calls
  `mj_rnePostConstraint` itself, which only fills those outputs.
- MuJoCo warm-starts its constraint solver from the previous step, so a step depends
  slightly on history. Both sides start every comparison from `mj_resetData` (the probe
  resets its env before each request) so history is the same, empty, on both.
- The reset noise comes from different generators, so reset states are compared by
  distribution (bounds and spread against Gymnasium's own noise scale), and liayn's reset
  states are then set in Gymnasium like any other state.

Tolerances: 1e-9 relative (and 1e-9 absolute, for entries near zero). IDP, Ant and
Humanoid compile to the identical `mjModel` and in practice agree bit for bit; Hopper,
Walker2d and HalfCheetah compile to within 1e-15 (decimal spellings, density instead of
`settotalmass`) and agree to about 1e-13 after one step. Whole trajectories are compared
too, for as many steps as those 1e-15 differences take to grow past the tolerance
(chaotic amplification, measured: HalfCheetah reaches 1e-9 after about 50 steps).

Run after `cargo build --release` (the probe is looked up in `$CARGO_TARGET_DIR` or
`target/`, `release` profile).
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

try:
    import gymnasium
    import gymnasium.envs.mujoco  # noqa: F401  (fails early if an optional dependency is missing)
    import mujoco
except ModuleNotFoundError as missing:  # pragma: no cover - environment problem, not a test
    raise ImportError(
        f"{missing}: the reference needs gymnasium's MuJoCo extra, "
        "e.g. pip install 'gymnasium[mujoco]==1.4.0' (it pulls in imageio)"
    ) from missing

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

REPO = Path(__file__).resolve().parents[2]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
PROBE = TARGET / "release" / "liayn-env-probe"

RTOL = 1e-9
ATOL = 1e-9


@dataclass(frozen=True)
class Case:
    """One environment and its Gymnasium reference."""

    name: str
    gym_id: str
    gym_kwargs: dict = field(default_factory=dict)
    # Distribution of the reset noise on qvel in the Gym source ("uniform" or "normal");
    # qpos noise is uniform everywhere.
    qvel_noise: str = "uniform"


CASES = [
    Case("InvertedDoublePendulum", "InvertedDoublePendulum-v4", qvel_noise="normal"),
    Case("Hopper", "Hopper-v4"),
    Case("Walker2d", "Walker2d-v4"),
    Case("HalfCheetah", "HalfCheetah-v4", qvel_noise="normal"),
    Case("Ant", "Ant-v4", {"use_contact_forces": True}, qvel_noise="normal"),
    Case("Humanoid", "Humanoid-v4"),
]
IDS = [c.name for c in CASES]


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module", autouse=True)
def _quiet_cwd(tmp_path_factory):
    """MuJoCo writes MUJOCO_LOG.TXT into the working directory when a model warns
    (Gymnasium's half_cheetah.xml uses the deprecated `settotalmass`). Keep it out of the repo."""
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(tmp_path_factory.mktemp("mujoco_cwd"))
        yield


class Probe:
    """A running `liayn-env-probe`, spoken to one JSON line at a time."""

    def __init__(self, path: Path):
        if not path.exists():
            pytest.fail(f"{path} not found: run `cargo build --release` first")
        self.proc = subprocess.Popen(
            [str(path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )

    def ask(self, request: dict) -> dict:
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            pytest.fail(f"probe exited (status {self.proc.poll()}) on {request.get('env')}")
        return json.loads(line)

    def ask_ok(self, request: dict) -> dict:
        reply = self.ask(request)
        assert "error" not in reply, reply["error"]
        return reply

    def close(self):
        self.proc.stdin.close()
        self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def probe():
    p = Probe(PROBE)
    yield p
    p.close()


def make_gym(gym_id: str, **kwargs):
    return gymnasium.make(gym_id, disable_env_checker=True, **kwargs).unwrapped


def fresh_state(env, qpos, qvel):
    """Gymnasium's set_state on an empty history, with the contact forces recomputed
    (see the module docstring); returns the observation there."""
    mujoco.mj_resetData(env.model, env.data)
    env.set_state(np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64))
    mujoco.mj_rnePostConstraint(env.model, env.data)
    return env._get_obs()


def random_action(env, rng):
    """Uniform over the control range widened by 20%, so MuJoCo's clamping is exercised."""
    low, high = env.action_space.low.astype(np.float64), env.action_space.high.astype(np.float64)
    span = high - low
    return rng.uniform(low - 0.1 * span, high + 0.1 * span)


def gym_states(env, seed: int, episodes: int = 4, steps: int = 120, keep: int = 12):
    """(qpos, qvel) pairs along random-action rollouts. Episodes run on past termination,
    which adds fallen, contact-rich states to the healthy ones."""
    rng = np.random.default_rng(seed)
    states = []
    for episode in range(episodes):
        env.reset(seed=seed * 100 + episode)
        states.append((env.data.qpos.copy(), env.data.qvel.copy()))
        visited = []
        for _ in range(steps):
            env.step(random_action(env, rng))
            visited.append((env.data.qpos.copy(), env.data.qvel.copy()))
        picks = rng.choice(len(visited), size=keep, replace=False)
        states.extend(visited[i] for i in sorted(picks))
    return states


def close(ours, theirs, what: str):
    np.testing.assert_allclose(
        np.asarray(ours, dtype=np.float64),
        np.asarray(theirs, dtype=np.float64),
        rtol=RTOL,
        atol=ATOL,
        err_msg=what,
    )


# --------------------------------------------------------------------------- the models

# Fields of mjModel that only affect drawing; everything else numeric must agree. Custom
# user data (`*_user`, e.g. Gym's `nuser_geom`) is ignored by the physics too.
VISUAL_ONLY = (
    "geom_rgba",
    "geom_matid",
    "site_rgba",
    "site_matid",
    "tendon_rgba",
    "tendon_matid",
    "tendon_width",
    "light_",
    "cam_",
    "mat_",
    "tex_",
    "vis",
    "name_",
)
PHYSICS_PREFIXES = ("body_", "jnt_", "dof_", "geom_", "site_", "actuator_", "tendon_", "wrap_")
PHYSICS_SIZES = ("nq", "nv", "nu", "na", "nbody", "njnt", "ngeom", "nsite", "ntendon", "nwrap",
                 "neq", "npair", "nexclude", "nmocap")


def compiled_fields(model):
    fields = {}
    for name in dir(model):
        if not name.startswith(PHYSICS_PREFIXES) or name.startswith(VISUAL_ONLY):
            continue
        if name.endswith("_user"):
            continue
        value = getattr(model, name)
        if isinstance(value, np.ndarray) and np.issubdtype(value.dtype, np.number):
            fields[name] = value
    return fields


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_model_compiles_like_gymnasium(case, tmp_path):
    xml = subprocess.run(
        [str(PROBE), "--dump-xml", case.name], check=True, capture_output=True, text=True
    ).stdout
    ours = mujoco.MjModel.from_xml_string(xml)
    theirs = make_gym(case.gym_id, **case.gym_kwargs).model

    for size in PHYSICS_SIZES:
        assert getattr(ours, size) == getattr(theirs, size), size
    for attr in dir(theirs.opt):
        value = getattr(theirs.opt, attr)
        if attr.startswith("_") or callable(value):
            continue
        np.testing.assert_array_equal(getattr(ours.opt, attr), value, err_msg=f"opt.{attr}")

    our_fields, their_fields = compiled_fields(ours), compiled_fields(theirs)
    assert our_fields.keys() == their_fields.keys()
    assert len(our_fields) > 100  # the filter must not have thrown everything away
    for name, value in their_fields.items():
        np.testing.assert_allclose(
            our_fields[name], value, rtol=1e-12, atol=1e-12, err_msg=f"{case.name}: {name}"
        )


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_spec_matches_gymnasium(case, probe):
    gym_env = gymnasium.make(case.gym_id, disable_env_checker=True, **case.gym_kwargs)
    env = gym_env.unwrapped
    reply = probe.ask_ok({"op": "spec", "env": case.name})
    spec = reply["spec"]

    assert spec["obs_dim"] == env.observation_space.shape[0]
    assert spec["act_dim"] == env.action_space.shape[0]
    assert spec["horizon"] == gym_env.spec.max_episode_steps
    assert spec["frame_skip"] == env.frame_skip
    assert spec["timestep"] == env.model.opt.timestep
    # The action space is the actuators' ctrlrange (Gymnasium stores it as float32).
    np.testing.assert_array_equal(reply["action_low"], env.model.actuator_ctrlrange[:, 0])
    np.testing.assert_array_equal(reply["action_high"], env.model.actuator_ctrlrange[:, 1])
    one_dof = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    names = [env.model.joint(j).name for j in range(env.model.njnt)
             if env.model.jnt_type[j] in one_dof]
    assert reply["joint_names"] == names


# --------------------------------------------------------------------------- reset noise


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_reset_noise_has_gymnasiums_distribution(case, probe):
    """Bounds and spread of liayn's reset noise against the scale Gymnasium's env uses."""
    env = make_gym(case.gym_id, **case.gym_kwargs)
    # IDP hard-codes 0.1 for both; the others expose their scale.
    scale = getattr(env, "_reset_noise_scale", 0.1)
    qpos0 = env.init_qpos
    dq, dv = [], []
    for seed in range(60):
        reply = probe.ask_ok({"op": "reset", "env": case.name, "seed": seed})
        dq.append(np.asarray(reply["qpos"]) - qpos0)
        dv.append(np.asarray(reply["qvel"]))
        close(reply["obs"], fresh_state(env, reply["qpos"], reply["qvel"]), "reset observation")
    dq, dv = np.concatenate(dq), np.concatenate(dv)

    uniform_std = scale / np.sqrt(3.0)
    assert np.all(np.abs(dq) <= scale)
    assert abs(dq.std() / uniform_std - 1) < 0.15
    if case.qvel_noise == "uniform":
        assert np.all(np.abs(dv) <= scale)
        assert abs(dv.std() / uniform_std - 1) < 0.15
    else:
        assert abs(dv.std() / scale - 1) < 0.15
        assert np.abs(dv).max() > scale  # a normal exceeds one sigma somewhere in 100s of draws
    # Different seeds, different starts; the same seed, the same start.
    a = probe.ask_ok({"op": "reset", "env": case.name, "seed": 7})
    b = probe.ask_ok({"op": "reset", "env": case.name, "seed": 7})
    c = probe.ask_ok({"op": "reset", "env": case.name, "seed": 8})
    assert a["qpos"] == b["qpos"] and a["qvel"] == b["qvel"]
    assert a["qpos"] != c["qpos"]


# --------------------------------------------------------------------------- one step


def reference_terms(case: Case, env, action, info, reward):
    """The v3 reward terms on the Gymnasium side, from its own code after the step."""
    if case.name == "InvertedDoublePendulum":
        return {"healthy": 10.0, "balance_cost": 10.0 - reward}
    if case.name == "HalfCheetah":
        return {"forward": info["reward_run"], "control_cost": -info["reward_ctrl"]}
    if case.name in ("Hopper", "Walker2d"):
        return {
            "forward": info["x_velocity"],
            "healthy": env.healthy_reward,
            "control_cost": env.control_cost(action),
        }
    if case.name == "Ant":
        return {
            "forward": info["x_velocity"],
            "healthy": env.healthy_reward,
            "control_cost": env.control_cost(action),
            "contact_cost": env.contact_cost,
        }
    if case.name == "Humanoid":
        return {
            "forward": info["reward_linvel"],
            "healthy": info["reward_alive"],
            "control_cost": -info["reward_quadctrl"],
        }
    raise AssertionError(case.name)


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_step_matches_gymnasium(case, probe):
    env = make_gym(case.gym_id, **case.gym_kwargs)
    # Humanoid's contact cost lives only in v5; step a v5 twin alongside.
    twin = make_gym("Humanoid-v5") if case.name == "Humanoid" else None
    states = gym_states(env, seed=sum(map(ord, case.name)))
    for seed in range(5):
        reply = probe.ask_ok({"op": "reset", "env": case.name, "seed": 1000 + seed})
        states.append((np.asarray(reply["qpos"]), np.asarray(reply["qvel"])))

    rng = np.random.default_rng(1)
    terminations = 0
    contact_costs = []
    for i, (qpos, qvel) in enumerate(states):
        where = f"{case.name}, state {i}"
        action = random_action(env, rng)
        obs_before = fresh_state(env, qpos, qvel)
        obs, reward, terminated, _, info = env.step(action)
        ours = probe.ask_ok(
            {"env": case.name, "qpos": list(qpos), "qvel": list(qvel), "action": list(action)}
        )

        close(ours["obs_before"], obs_before, f"{where}: observation at the state")
        close(ours["obs"], obs, f"{where}: observation after the step")
        close(ours["qpos"], env.data.qpos, f"{where}: qpos after the step")
        close(ours["qvel"], env.data.qvel, f"{where}: qvel after the step")
        assert ours["terminated"] == terminated, where
        assert ours["truncated"] is False, where
        terminations += terminated

        expected = reference_terms(case, env, action, info, reward)
        if twin is not None:
            fresh_state(twin, qpos, qvel)
            _, _, _, _, twin_info = twin.step(action)
            expected["contact_cost"] = -twin_info["reward_contact"]
            close(-twin_info["reward_forward"], -expected["forward"], f"{where}: v4/v5 forward")
            reward = reward - expected["contact_cost"]
            contact_costs.append(expected["contact_cost"])
        close(ours["reward"], reward, f"{where}: reward")
        for term, value in ours["terms"].items():
            close(value, expected.get(term, 0.0), f"{where}: reward term {term}")

    # The sample must exercise what it claims to: failures where an env can fail,
    # and real contact forces where the reward charges them.
    if case.name != "HalfCheetah":
        assert terminations > 0, f"{case.name}: no terminal state in the sample"
    if twin is not None:
        assert max(contact_costs) > 0.0


# --------------------------------------------------------------------------- trajectories

# Steps over which the trajectories are compared. Bit-identical models can go the whole way;
# the others only until their 1e-15 model differences, amplified step by step, approach the
# tolerance (measured over these seeds with a wide margin: HalfCheetah 1e-12 at 10 steps,
# Walker2d 1e-12 at 100).
TRAJECTORY_STEPS = {
    "InvertedDoublePendulum": 200,
    "Hopper": 100,
    "Walker2d": 100,
    "HalfCheetah": 10,
    "Ant": 200,
    "Humanoid": 200,
}


@pytest.mark.parametrize("case", CASES, ids=IDS)
def test_trajectory_matches_gymnasium(case, probe):
    """Many steps in a row: the solver warm start and everything else carried from step to
    step must evolve as in Gymnasium. Episodes run on past termination on both sides."""
    env = make_gym(case.gym_id, **case.gym_kwargs)
    rng = np.random.default_rng(2)
    n = TRAJECTORY_STEPS[case.name]
    for episode in range(3):
        env.reset(seed=episode)
        qpos, qvel = env.data.qpos.copy(), env.data.qvel.copy()
        actions = [random_action(env, rng) for _ in range(n)]
        ours = probe.ask_ok({
            "op": "rollout", "env": case.name, "qpos": list(qpos), "qvel": list(qvel),
            "actions": [list(a) for a in actions],
        })
        close(ours["obs_before"], fresh_state(env, qpos, qvel), f"{case.name}: start")
        for t, (action, step) in enumerate(zip(actions, ours["steps"])):
            where = f"{case.name}, episode {episode}, step {t + 1}"
            obs, reward, terminated, _, _ = env.step(action)
            close(step["obs"], obs, f"{where}: observation")
            assert step["terminated"] == terminated, where
            # Humanoid-v4 lacks v3's contact cost; everything else in its reward is v3.
            our_reward = step["reward"]
            if case.name == "Humanoid":
                our_reward += step["terms"]["contact_cost"]
            close(our_reward, reward, f"{where}: reward")


# --------------------------------------------------------------------------- paper-era variants

# name, base case, where the contact-force entries sit in the observation
ZERO_CONTACT_VARIANTS = [
    ("AntZeroContacts", CASES[4], slice(27, 111)),
    ("HumanoidZeroContacts", CASES[5], slice(292, 376)),
]


@pytest.mark.parametrize("variant", ZERO_CONTACT_VARIANTS, ids=[v[0] for v in ZERO_CONTACT_VARIANTS])
def test_zero_contact_variant_is_gymnasium_with_the_contact_forces_zero(variant, probe):
    """The paper's environments ran on mujoco-py with MuJoCo 2.0, where `cfrc_ext` read zero
    (openai/gym#1541). The variant is Gymnasium's env with those entries zeroed and no
    contact cost: same dynamics, same other observation entries, same other reward terms."""
    name, case, contacts = variant
    env = make_gym(case.gym_id, **case.gym_kwargs)
    states = gym_states(env, seed=sum(map(ord, name)), episodes=2)
    rng = np.random.default_rng(3)
    real_contact_costs = []
    for i, (qpos, qvel) in enumerate(states):
        where = f"{name}, state {i}"
        action = random_action(env, rng)
        obs_before = fresh_state(env, qpos, qvel)
        obs_before[contacts] = 0.0
        obs, reward, terminated, _, info = env.step(action)
        obs[contacts] = 0.0
        if case.name == "Ant":
            # Ant-v4 with contact forces charges their cost; the variant does not.
            real_contact_costs.append(env.contact_cost)
            reward = reward + env.contact_cost
        ours = probe.ask_ok({"env": name, "qpos": list(qpos), "qvel": list(qvel), "action": list(action)})
        close(ours["obs_before"], obs_before, f"{where}: observation at the state")
        close(ours["obs"], obs, f"{where}: observation after the step")
        close(ours["qpos"], env.data.qpos, f"{where}: qpos after the step")
        close(ours["qvel"], env.data.qvel, f"{where}: qvel after the step")
        assert ours["terminated"] == terminated, where
        close(ours["reward"], reward, f"{where}: reward")
        assert ours["terms"]["contact_cost"] == 0.0, where
    if real_contact_costs:
        assert max(real_contact_costs) > 0.0  # the sample has contacts to zero
