"""msgs/ as a ROS 2 interface package: colcon builds it as a ROS user would, from PyPI alone
(colcon, CMake, ament_cmake and the rosidl generators of ROS 2 Kilted, tests/requirements.txt),
and rclpy then reads a running training graph with the Python classes it generated.

The listener (liayn_msgs_listener.py) runs in a shell that sourced the workspace's
`install/setup.sh`, as a user's node would. Every field it decodes is checked against what
must hold between them (an evaluation's mean is the mean of its returns, an episode's
return is the running sum of its rewards) and against the same numbers in the standard
`/diagnostics` array, so a field read at the wrong offset cannot pass. docs/ros_workspace.md
is the user's side of this.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT
from liayn_checks import check_lipschitz, msg_fields, start_training_graph

pytest.importorskip("rclpy")

LISTENER = Path(__file__).with_name("liayn_msgs_listener.py")
IDP_OBS_DIM, IDP_ACT_DIM = 11, 1


def venv_env() -> dict[str, str]:
    """The environment of a shell in the venv: its colcon, cmake and python3 first on PATH,
    and the ROS wheels' prefix (the venv) as the underlay CMake and ament search."""
    prefix = sys.prefix
    return dict(
        os.environ,
        PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        AMENT_PREFIX_PATH=prefix,
        CMAKE_PREFIX_PATH=prefix,
        MAKEFLAGS="-j2",
    )


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    """A colcon workspace with msgs/ built and installed into it."""
    ws = tmp_path_factory.mktemp("colcon_ws")
    build = subprocess.run(
        ["colcon", "build", "--base-paths", str(ROOT / "msgs"),
         "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
         "--event-handlers", "console_direct+", "--cmake-args", "-DBUILD_TESTING=OFF"],
        cwd=ws, env=venv_env(), capture_output=True, text=True, timeout=1200,
    )
    assert build.returncode == 0, build.stdout[-6000:] + build.stderr[-3000:]
    return ws / "install"


def test_colcon_installs_every_message_of_msgs(workspace):
    share = workspace / "liayn_msgs/share/liayn_msgs"
    names = sorted(p.stem for p in (ROOT / "msgs/msg").glob("*.msg"))
    for name in names:
        assert (share / "msg" / f"{name}.msg").is_file(), name
        assert (share / "msg" / f"{name}.idl").is_file(), name
    python = list((workspace / "liayn_msgs/lib").glob("python3*/site-packages/liayn_msgs/msg/__init__.py"))
    assert len(python) == 1, list((workspace / "liayn_msgs/lib").rglob("*"))[:20]
    exported = set(re.findall(r"from liayn_msgs\.msg\._\w+ import (\w+)", python[0].read_text()))
    assert exported == set(names), exported
    # A ROS tool finds the package through the ament index of the workspace.
    assert (workspace / "liayn_msgs/share/ament_index/resource_index/packages/liayn_msgs").is_file()


def test_rclpy_reads_a_training_graph_with_the_generated_classes(workspace, liayn, domain_id, tmp_path):
    graph = start_training_graph(liayn, tmp_path / "run")
    env = dict(venv_env(), ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    listener = subprocess.run(
        ["sh", "-c", '. "$0/setup.sh" && exec python3 "$1" --count 3 --seconds 150',
         str(workspace), str(LISTENER)],
        env=env, capture_output=True, text=True, timeout=240,
    )
    graph.interrupt()
    assert graph.wait(60) == 0, graph.stderr()[-3000:]
    assert listener.stdout, listener.stderr
    seen = json.loads(listener.stdout)
    counts = {topic: len(messages) for topic, messages in seen["heard"].items()}
    assert listener.returncode == 0, (counts, listener.stderr[-3000:], graph.stderr()[-2000:])

    check_lipschitz(seen["heard"]["/diagnostics/lipschitz"], seen["heard"]["/diagnostics"])
    check_evaluations(seen["heard"]["/eval"], seen["heard"]["/diagnostics/lipschitz"])
    check_env_steps(seen["heard"]["/w0/step"])
    check_endpoint_hashes(seen["endpoints"])


def check_evaluations(evaluations: list[dict], diagnostics: list[dict]) -> None:
    """Each Evaluation agrees with itself and goes with a LipschitzDiagnostics."""
    lipschitz = {m["iteration"]: m for m in diagnostics}
    paired = 0
    for e in evaluations:
        assert list(e) == msg_fields("Evaluation"), list(e)
        assert e["env"] == "InvertedDoublePendulum", e["env"]
        n = e["episodes"]
        assert n == 2 and len(e["returns"]) == n and len(e["lengths"]) == n, e
        mean = sum(e["returns"]) / n
        std = math.sqrt(sum((r - mean) ** 2 for r in e["returns"]) / n)
        assert math.isclose(e["return_mean"], mean, rel_tol=1e-9, abs_tol=1e-9), e
        assert math.isclose(e["return_std"], std, rel_tol=1e-9, abs_tol=1e-9), e
        assert math.isclose(e["length_mean"], sum(e["lengths"]) / n, rel_tol=1e-9), e
        assert all(1 <= length <= 1000 for length in e["lengths"]), e
        if e["iteration"] in lipschitz:
            paired += 1
            assert e["env_steps"] == lipschitz[e["iteration"]]["env_steps"], (e, lipschitz[e["iteration"]])
    assert paired >= 1, ([e["iteration"] for e in evaluations], sorted(lipschitz))


def check_env_steps(steps: list[dict]) -> None:
    """The simulator's steps: dimensions, and an episode's return as its running sum."""
    followed = 0
    for m in steps:
        assert list(m) == msg_fields("EnvStep"), list(m)
        assert len(m["observation"]) == IDP_OBS_DIM, m
        assert len(m["action"]) == (0 if m["step"] == 0 else IDP_ACT_DIM), m
        assert len(m["reward_terms"]) == len(m["reward_term_names"]) > 0, m
        assert all(isinstance(name, str) and name for name in m["reward_term_names"]), m
    for before, after in zip(steps, steps[1:]):
        if after["episode"] == before["episode"] and after["step"] == before["step"] + 1:
            followed += 1
            expected = before["episode_return"] + after["reward"]
            assert math.isclose(after["episode_return"], expected, rel_tol=1e-9, abs_tol=1e-9), (before, after)
            assert not before["terminated"] and not before["truncated"], before
    assert followed >= 1, [(m["episode"], m["step"]) for m in steps]


def check_endpoint_hashes(endpoints: dict[str, list[dict]]) -> None:
    """liayn's publishers announce the hash rclpy computed for the generated class."""
    for topic, type_name in [("/diagnostics/lipschitz", "liayn_msgs/msg/LipschitzDiagnostics"),
                             ("/eval", "liayn_msgs/msg/Evaluation"), ("/w0/step", "liayn_msgs/msg/EnvStep")]:
        own = [e for e in endpoints[topic] if e["node"] == "liayn_msgs_listener"]
        assert len(own) == 1 and own[0]["type"] == type_name, (topic, endpoints[topic])
        assert own[0]["hash"].startswith("RIHS01_"), own
        theirs = [e for e in endpoints[topic] if e["node"] != "liayn_msgs_listener" and e["kind"] == "PUBLISHER"]
        assert theirs, (topic, endpoints[topic])
        for e in theirs:
            assert (e["type"], e["hash"]) == (type_name, own[0]["hash"]), (topic, e, own[0])
