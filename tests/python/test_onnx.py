"""`liayn export-policy --format onnx`: the policy as an ONNX model, checked by `onnx`'s own
checker and run by onnxruntime (neither shares code with liayn) against the documented
NumPy forward of the policy file (test_experts.NumpyPolicy), on observations from the
expert's bag states, Gymnasium's resets and far outside them (where the normaliser clips).

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

from conftest import ROOT, run_liayn  # noqa: E402
from test_experts import EXPERTS, SHIPPED, NumpyPolicy, gym_make, read_safetensors  # noqa: E402


def export(source, out, *extra):
    done = run_liayn("export-policy", str(source), "-o", str(out), "--format", "onnx", *extra)
    assert done.returncode == 0, done.stderr
    model = out / "policy.onnx"
    assert model.is_file() and str(model) in done.stdout, done.stdout
    return model


def observations(env: str, n: int = 256) -> np.ndarray:
    """States the policy meets (Gymnasium resets and a short rollout of random actions) and
    states far outside them."""
    rng = np.random.default_rng(0)
    gym_env = gym_make(env)
    rows = []
    obs, _ = gym_env.reset(seed=7)
    for _ in range(n // 2):
        rows.append(obs)
        obs, _, term, trunc, _ = gym_env.step(gym_env.action_space.sample())
        if term or trunc:
            obs, _ = gym_env.reset()
    typical = np.array(rows)
    wild = typical[: n // 2] + rng.normal(scale=50.0, size=typical[: n // 2].shape)
    return np.concatenate([typical, wild])


def session(model):
    return ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])


@pytest.mark.parametrize("env", SHIPPED)
def test_the_onnx_policy_is_the_documented_forward(env, tmp_path):
    model = export(EXPERTS / env, tmp_path)
    proto = onnx.load(str(model))
    onnx.checker.check_model(proto, full_check=True)
    meta = {p.key: p.value for p in proto.metadata_props}
    _, file_meta = read_safetensors(EXPERTS / env / "policy.safetensors")
    assert meta == file_meta
    assert [i.name for i in proto.graph.input] == ["observation"]
    assert [o.name for o in proto.graph.output] == ["action"]

    policy = NumpyPolicy(EXPERTS / env / "policy.safetensors")
    obs = observations(env)
    want = np.array([policy(s) for s in obs])
    got = session(model).run(["action"], {"observation": obs.astype(np.float64)})[0]
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # One observation at a time too (batch 1).
    one = session(model).run(["action"], {"observation": obs[:1]})[0]
    np.testing.assert_allclose(one[0], want[0], rtol=0, atol=1e-9)

    # float32: for runtimes that want it, within float32's rounding.
    model32 = export(EXPERTS / env, tmp_path / "f32", "--onnx-dtype", "float32")
    onnx.checker.check_model(onnx.load(str(model32)), full_check=True)
    got32 = session(model32).run(["action"], {"observation": obs.astype(np.float32)})[0]
    assert got32.dtype == np.float32
    err = np.abs(got32 - want).max()
    print(f"\n{env}: float32 ONNX against the float64 forward: max |error| {err:.2e}")
    assert err < 1e-3, err


def test_a_sam_policy_with_the_absorbing_flag_exports(tmp_path):
    """A SAM run's actor takes [s, 0] (the absorbing-state flag); the ONNX model takes s."""
    run = tmp_path / "run"
    done = run_liayn(
        "train", "--run-dir", str(run), "--no-progress", "--ros-args",
        "--params-file", str(ROOT / "params/sam_wgangp_idp.yaml"),
        "-p", "workers:=1", "-p", "batch_size:=32", "-p", "total_env_steps:=300",
        "-p", "eval.every:=100000", "-p", "wall_clock_hours:=0.0", timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    file = run_liayn("export-policy", str(run), "-o", str(tmp_path / "file"))
    assert file.returncode == 0, file.stderr
    policy = NumpyPolicy(tmp_path / "file" / "policy.safetensors")
    assert policy.meta["absorbing_flag"] == "true"
    model = export(run, tmp_path / "onnx")
    onnx.checker.check_model(onnx.load(str(model)), full_check=True)
    obs = observations("InvertedDoublePendulum")
    want = np.array([policy(s) for s in obs])
    got = session(model).run(["action"], {"observation": obs})[0]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)


def test_a_bad_format_is_refused(tmp_path):
    done = run_liayn("export-policy", str(EXPERTS / "Hopper"), "-o", str(tmp_path), "--format", "tflite")
    assert done.returncode != 0 and "tflite" in done.stderr, done.stderr
    done = run_liayn("export-policy", str(EXPERTS / "Hopper"), "-o", str(tmp_path), "--format", "onnx",
                     "--onnx-dtype", "int8")
    assert done.returncode != 0 and "float64 or float32" in done.stderr, done.stderr
