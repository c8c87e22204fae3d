"""The shipped experts (`experts/<Env>/policy.safetensors`) and their demonstrations
(`bags/<env>_expert/`), checked by tools that share no code with liayn.

- The policy file is parsed by hand (the safetensors layout: 8-byte header length, JSON
  header, raw little-endian tensors) and its forward pass written in NumPy from the
  documentation (nodes/liayn_train/src/policy.rs); that policy then acts in Gymnasium's own
  MuJoCo environment and must reach its expert bar (BAR below).
- The bag is read with `rosbags` (the folder and the bare .mcap) and with the Python `mcap`
  reader decoding every message from the schemas in the file (`mcap-ros2-support`); the
  counts must match metadata.yaml; the bag's actions are the NumPy policy's actions on the
  bag's observations; the return statistics of its first 10 episodes are the README's.
"""

from __future__ import annotations

import json
import re
import struct
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from conftest import ROOT, run_liayn

EXPERTS = ROOT / "experts"
BAGS = ROOT / "bags"
# The bag folder of each expert (`bags/<short>_expert`): the zero-contact experts' bags keep
# the paper's env names (docs/decisions/0009); the bag's metadata names the variant.
SHORT = {"InvertedDoublePendulum": "idp", "AntZeroContacts": "ant", "HumanoidZeroContacts": "humanoid"}
# The return each shipped expert must reach (mean over the first 10 demonstrations).
BAR = {"InvertedDoublePendulum": 9000.0, "Hopper": 3300.0, "Walker2d": 4000.0, "HalfCheetah": 8000.0,
       "AntZeroContacts": 4000.0, "HumanoidZeroContacts": 5000.0}
# And the mean length of those episodes where an expert could fall early (issue 15).
LENGTH_BAR = {"AntZeroContacts": 900.0, "HumanoidZeroContacts": 900.0}
# Gymnasium's env with each liayn env's semantics (Ant: with the contact forces, as ours).
GYM_ID = {"InvertedDoublePendulum": ("InvertedDoublePendulum-v4", {}), "Hopper": ("Hopper-v4", {}),
          "Walker2d": ("Walker2d-v4", {}), "HalfCheetah": ("HalfCheetah-v4", {}),
          "Ant": ("Ant-v4", {"use_contact_forces": True}), "Humanoid": ("Humanoid-v4", {})}


# The paper-era variants: the base env with the contact-force entries of the observation
# zero and no contact cost (name: base env, where the entries sit).
ZERO_CONTACTS = {"AntZeroContacts": ("Ant", slice(27, 111)), "HumanoidZeroContacts": ("Humanoid", slice(292, 376))}


class ZeroContacts(gym.Wrapper):
    """Gymnasium's Ant-v4 (with contact forces) or Humanoid-v4 as the mujoco-py 2 era saw
    them: the contact-force observation entries read zero and the reward has no contact
    cost (Humanoid-v4 has none to take out)."""

    def __init__(self, env, contacts: slice):
        super().__init__(env)
        self.contacts = contacts

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        obs[self.contacts] = 0.0
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs[self.contacts] = 0.0
        if hasattr(self.env.unwrapped, "contact_cost") and "reward_ctrl" in info:
            reward += self.env.unwrapped.contact_cost  # Ant-v4 charged it; the variant does not
        return obs, reward, terminated, truncated, info


def gym_make(env: str):
    if env in ZERO_CONTACTS:
        base, contacts = ZERO_CONTACTS[env]
        return ZeroContacts(gym_make(base), contacts)
    gym_id, kwargs = GYM_ID[env]
    return gym.make(gym_id, **kwargs)

SHIPPED = sorted(p.parent.name for p in EXPERTS.glob("*/policy.safetensors"))


def short(env: str) -> str:
    return SHORT.get(env, env.lower())


def read_safetensors(path: Path) -> tuple[dict, dict]:
    """(tensors by name as NumPy arrays, metadata) of a safetensors file."""
    raw = path.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    meta = header.pop("__metadata__", {})
    dtypes = {"F32": "<f4", "F64": "<f8"}
    tensors = {}
    for name, info in header.items():
        a, b = info["data_offsets"]
        data = np.frombuffer(raw[8 + n + a:8 + n + b], dtype=dtypes[info["dtype"]])
        tensors[name] = data.reshape(info["shape"])
    return tensors, meta


class NumpyPolicy:
    """The documented forward pass of a liayn policy file, in float64."""

    def __init__(self, path: Path):
        self.t, self.meta = read_safetensors(path)
        assert self.meta["format"] == "liayn-policy" and self.meta["format_version"] == "1"
        assert self.meta["activation"] == "relu"
        self.layers = len([k for k in self.t if k.startswith("actor.") and k.endswith(".weight")])
        self.eps = float(self.meta["layer_norm_eps"])
        self.clip = float(self.meta["obs_clip"])

    def __call__(self, s: np.ndarray) -> np.ndarray:
        t = self.t
        x = np.asarray(s, dtype=np.float64)
        if self.meta["normalize_obs"] == "true":
            x = np.clip((x - t["obs.mean"]) / np.sqrt(t["obs.var"] + 1e-8), -self.clip, self.clip)
        if self.meta["absorbing_flag"] == "true":
            x = np.append(x, 0.0)
        for i in range(self.layers):
            h = t[f"actor.l{i}.weight"].astype(np.float64) @ x + t[f"actor.l{i}.bias"]
            if i + 1 < self.layers:
                mu, var = h.mean(), h.var()
                h = t[f"actor.l{i}.ln_gain"] * (h - mu) / np.sqrt(var + self.eps) + t[f"actor.l{i}.ln_shift"]
                h = np.maximum(h, 0.0)
            x = h
        low, high = t["action.low"], t["action.high"]
        return (high + low) / 2 + (high - low) / 2 * np.tanh(x)


def test_experts_are_shipped():
    assert {"InvertedDoublePendulum", "Hopper"} <= set(SHIPPED), SHIPPED


@pytest.mark.parametrize("env", SHIPPED)
def test_policy_file_is_as_documented(env):
    t, meta = read_safetensors(EXPERTS / env / "policy.safetensors")
    assert meta["env"] == env
    n, m = int(meta["obs_dim"]), int(meta["act_dim"])
    hidden = [int(h) for h in meta["hidden"].split(",")]
    sizes = [n + (meta["absorbing_flag"] == "true")] + hidden + [m]
    for i in range(len(sizes) - 1):
        assert t[f"actor.l{i}.weight"].shape == (sizes[i + 1], sizes[i])
        assert t[f"actor.l{i}.bias"].shape == (sizes[i + 1],)
        has_ln = i + 1 < len(sizes) - 1
        assert (f"actor.l{i}.ln_gain" in t) == has_ln and (f"actor.l{i}.ln_shift" in t) == has_ln
    assert t["obs.mean"].shape == t["obs.var"].shape == (n,)
    assert (t["obs.var"] >= 0).all() and t["obs.count"][0] > 0
    space = gym_make(env).action_space
    # Gymnasium keeps its bounds in float32 (Humanoid: -0.4), the policy file in float64.
    np.testing.assert_array_equal(t["action.low"].astype(np.float32), space.low)
    np.testing.assert_array_equal(t["action.high"].astype(np.float32), space.high)


@pytest.mark.parametrize("env", SHIPPED)
def test_expert_reaches_the_bar_in_gymnasium(env):
    """Three episodes in Gymnasium's environment, which shares no code with ours."""
    policy = NumpyPolicy(EXPERTS / env / "policy.safetensors")
    gym_env = gym_make(env)
    returns = []
    for seed in range(3):
        obs, _ = gym_env.reset(seed=1000 + seed)
        total, done = 0.0, False
        while not done:
            obs, r, terminated, truncated, _ = gym_env.step(policy(obs))
            total += r
            done = terminated or truncated
        returns.append(total)
    bar = BAR.get(env)
    if bar is not None:
        assert np.mean(returns) >= bar, returns
    else:
        # No bar (an expert shipped as far as this machine went): Gymnasium's returns must
        # still be those of the policy that recorded the bag.
        recorded = [e[-1].episode_return for e in episodes_of(env)]
        assert 0.5 * min(recorded) <= np.mean(returns) <= 1.5 * max(recorded), (returns, recorded)


def bag_of(env: str) -> Path:
    return BAGS / f"{short(env)}_expert"


@pytest.mark.parametrize("env", SHIPPED)
def test_shipped_bag_is_read_by_rosbags_and_mcap(env):
    bag = bag_of(env)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["custom_data"]["liayn_env"] == env
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert set(counts) == {"/w0/step", "/w0/joint_states"}, counts
    # rosbags, on the folder (metadata.yaml) and on the bare file.
    mcap_file = bag / meta["relative_file_paths"][0]
    for path in [bag, mcap_file]:
        with AnyReader([path]) as reader:
            seen = {c.topic: 0 for c in reader.connections}
            for conn, _, raw in reader.messages():
                reader.deserialize(raw, conn.msgtype)
                seen[conn.topic] += 1
        assert seen == counts, (path, seen)
    # mcap + mcap-ros2-support: every message decoded from the file's own schemas.
    obs_dim = int(read_safetensors(EXPERTS / env / "policy.safetensors")[1]["obs_dim"])
    decoded = {}
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for _, channel, _, msg in reader.iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
            if channel.topic == "/w0/step":
                assert len(msg.observation) == obs_dim
    assert decoded == counts


def episodes_of(env: str) -> list[list]:
    """The bag's episodes as lists of EnvStep messages (rosbags' own decoder)."""
    episodes, current = [], None
    with AnyReader([bag_of(env)]) as reader:
        conns = [c for c in reader.connections if c.topic == "/w0/step"]
        for conn, _, raw in reader.messages(connections=conns):
            m = reader.deserialize(raw, conn.msgtype)
            if current is not None and m.step == current[-1].step and m.episode == current[-1].episode:
                continue  # the simulator's re-send of an unanswered step
            if m.step == 0:
                current = [m]
            else:
                current.append(m)
            if m.terminated or m.truncated:
                episodes.append(current)
                current = None
    return episodes


@pytest.mark.parametrize("env", SHIPPED)
def test_shipped_bag_holds_the_experts_episodes(env):
    episodes = episodes_of(env)
    assert len(episodes) >= 16
    policy = NumpyPolicy(EXPERTS / env / "policy.safetensors")
    first = episodes[0]
    # Message k + 1 carries the action taken in the state of message k.
    for k in range(min(200, len(first) - 1)):
        # The node acts in float32: on Humanoid (376 inputs) that is off the float64 pass by
        # up to ~3e-4; a wrong layer or normaliser is off by orders of magnitude more.
        np.testing.assert_allclose(first[k + 1].action, policy(first[k].observation), atol=1e-3)
    returns = np.array([e[-1].episode_return for e in episodes[:10]])
    np.testing.assert_allclose(returns, [sum(m.reward for m in e) for e in episodes[:10]], rtol=1e-9)
    bar = BAR.get(env)
    if bar is not None:
        assert returns.mean() >= bar, returns
    lengths = np.array([len(e) - 1 for e in episodes[:10]])  # transitions: messages after the reset
    if env in LENGTH_BAR:
        assert lengths.mean() > LENGTH_BAR[env], lengths
    # The README's table of expert returns says the same (mean and std over the first 10).
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Experts and demonstrations", 1)[-1].split("\n## ", 1)[0]
    row = re.search(rf"^\| {env} \|.*$", section, re.M)
    assert row, f"README has no expert-return row for {env}"
    assert f"{returns.mean():.1f} ({returns.std():.1f})" in row.group(0), (row.group(0), returns.mean(), returns.std())


# --- the commands that made them ---------------------------------------------------------


def test_demos_records_a_bag_the_loader_and_rosbags_agree_on(tmp_path, ros_namespace):
    """`liayn demos` end to end: three nodes over DDS in one process, the bag read back."""
    out = run_liayn("demos", "--env", "InvertedDoublePendulum", "--episodes", "2", "--seed", "7",
                    "-o", str(tmp_path / "demos"), "--ros-args", "-r", f"__ns:={ros_namespace}",
                    timeout=120)
    assert out.returncode == 0, out.stderr
    summary = dict(kv.split("=", 1) for kv in out.stdout.strip().splitlines()[-1].split()[1:])
    assert summary["episodes"] == "2" and summary["topic"] == f"{ros_namespace}/step"
    returns = [float(line.split()[3].rstrip(",")) for line in out.stdout.splitlines() if line.startswith("episode")]
    assert len(returns) == 2 and min(returns) > 9000, out.stdout
    with AnyReader([tmp_path / "demos"]) as reader:
        steps = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                 if c.topic.endswith("/step")]
    ends = [m for m in steps if m.terminated or m.truncated]
    np.testing.assert_allclose([m.episode_return for m in ends], returns, atol=1e-3)
    meta = yaml.safe_load((tmp_path / "demos" / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["custom_data"] == {"liayn_env": "InvertedDoublePendulum"}


def test_demos_records_the_last_episode_whole(tmp_path, ros_namespace):
    """The simulator's final step is in the bag. Humanoid's large messages used to be lost
    when the simulator left the graph right after publishing them: the read-back check of
    `liayn demos` then found the last episode incomplete."""
    out = run_liayn("demos", "--env", "HumanoidZeroContacts", "--episodes", "1", "-o", str(tmp_path / "h"),
                    "--ros-args", "-r", f"__ns:={ros_namespace}", timeout=120)
    assert out.returncode == 0, out.stderr
    assert "episodes=1 " in out.stdout.splitlines()[-1], out.stdout


def test_demos_refuses_a_policy_of_another_env(tmp_path):
    out = run_liayn("demos", "--env", "Hopper", "--policy", str(EXPERTS / "InvertedDoublePendulum"),
                    "-o", str(tmp_path / "x"))
    assert out.returncode == 1
    assert "trained on InvertedDoublePendulum, not Hopper" in out.stderr, out.stderr
    assert not (tmp_path / "x").exists(), "nothing is recorded"


def test_demos_refuses_an_existing_bag_folder_at_once(tmp_path):
    """The default output of every shipped env exists: the refusal comes before any node
    starts (it used to come after 60 s of lock-step waiting, from the recorder)."""
    (tmp_path / "held").mkdir()
    (tmp_path / "held" / "metadata.yaml").write_text("kept\n")
    start = time.monotonic()
    out = run_liayn("demos", "--env", "InvertedDoublePendulum", "--episodes", "1",
                    "-o", str(tmp_path / "held"), timeout=30)
    assert out.returncode == 1, out.stderr
    assert "already exists and is not empty" in out.stderr and "--output" in out.stderr, out.stderr
    assert time.monotonic() - start < 10, "refused before any node started"
    assert (tmp_path / "held" / "metadata.yaml").read_text() == "kept\n"


def test_a_policy_file_with_a_nan_or_an_absurd_weight_is_refused(tmp_path):
    """Files are checked like weight messages: `liayn demos` refuses a damaged expert with
    the file, the tensor and the value, and records nothing."""
    src = EXPERTS / "InvertedDoublePendulum" / "policy.safetensors"
    raw = bytearray(src.read_bytes())
    (n,) = struct.unpack("<Q", raw[:8])
    start = 8 + n + json.loads(raw[8:8 + n])["actor.l1.weight"]["data_offsets"][0]
    for value, says in [(float("nan"), "is NaN"), (1e30, "beyond")]:
        bad = bytearray(raw)
        bad[start:start + 4] = struct.pack("<f", value)
        folder = tmp_path / f"bad_{says.split()[-1]}"
        folder.mkdir()
        (folder / "policy.safetensors").write_bytes(bytes(bad))
        out = run_liayn("demos", "--env", "InvertedDoublePendulum", "--policy", str(folder),
                        "--episodes", "1", "-o", str(tmp_path / "never"), timeout=30)
        assert out.returncode == 1, out.stdout + out.stderr
        assert "actor.l1.weight" in out.stderr and says in out.stderr, out.stderr
        assert not (tmp_path / "never").exists(), "nothing is recorded"


def test_export_policy_round_trips_and_names_bad_sources(tmp_path):
    out = run_liayn("export-policy", str(EXPERTS / "Hopper"), "-o", str(tmp_path / "copy"))
    assert out.returncode == 0, out.stderr
    a, meta_a = read_safetensors(EXPERTS / "Hopper" / "policy.safetensors")
    b, meta_b = read_safetensors(tmp_path / "copy" / "policy.safetensors")
    assert meta_a == meta_b and a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    (tmp_path / "junk.safetensors").write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00{not json}")
    for bad in [tmp_path / "missing", tmp_path / "junk.safetensors"]:
        out = run_liayn("export-policy", str(bad), "-o", str(tmp_path / "y"))
        assert out.returncode == 1 and str(bad) in out.stderr and "panicked" not in out.stderr, out.stderr
