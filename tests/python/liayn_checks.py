"""Checks of liayn's own messages as an independent client decoded them, shared by the
tests that read them through other stacks (rclpy with colcon's generated classes, a
Foxglove WebSocket client decoding by the schemas it was sent).

Each takes messages as plain dicts (nested messages as dicts, sequences as lists) and
checks what must hold between their fields and against the same numbers in the standard
`/diagnostics` array, so that a field decoded at the wrong offset fails.
"""

from __future__ import annotations

import math

from conftest import ROOT


def start_training_graph(liayn, run_dir):
    """`liayn graph` on InvertedDoublePendulum (1 worker) that evaluates every 25 learner
    iterations with 2 episodes, once its learner takes transitions."""
    graph = liayn(
        "graph", "--workers", "1", "--run-dir", str(run_dir), "--ros-args",
        "--params-file", str(ROOT / "params/sam_wgangp_idp.yaml"),
        "-p", "batch_size:=32", "-p", "total_env_steps:=100000",
        "-p", "eval.every:=25", "-p", "eval.episodes:=2", tag="graph")
    assert graph.wait_for_stderr("taking /transitions", 120), graph.stderr()
    return graph


def msg_fields(name: str) -> list[str]:
    """The field names of msgs/msg/<name>.msg, in order, read off the definition itself."""
    fields = []
    for line in (ROOT / "msgs/msg" / f"{name}.msg").read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line and "=" not in line.split()[1]:  # not a constant
            fields.append(line.split()[1])
    return fields


def check_lipschitz(diagnostics: list[dict], arrays: list[dict]) -> None:
    """Every field of each LipschitzDiagnostics, and the same numbers in /diagnostics."""
    by_iteration = {}
    for array in arrays:
        for status in array["status"]:
            values = {kv["key"]: kv["value"] for kv in status["values"]}
            if status["name"].endswith(": lipschitz"):
                by_iteration[int(values["iteration"])] = values
    compared = 0
    for m in diagnostics:
        assert list(m) == msg_fields("LipschitzDiagnostics"), list(m)
        assert m["header"]["stamp"]["sec"] > 0 or m["header"]["stamp"]["nanosec"] > 0, m["header"]
        assert m["env_steps"] > 0 and m["iteration"] > 0 and m["pairs"] > 0, m
        assert 0.0 <= m["c_validity_min"] <= m["c_validity_mean"] <= 1.0, m
        for stat in ("grad_d_norm", "g", "actor_jacobian", "h", "q_grad_norm"):
            assert 0.0 <= m[f"{stat}_mean"] <= m[f"{stat}_max"], (stat, m)
        assert 0.0 < m["d_agent_mean"] < 1.0 and 0.0 < m["d_expert_mean"] < 1.0, m
        assert isinstance(m["premise_holds"], bool), m
        array = by_iteration.get(m["iteration"])
        if array is None:
            continue
        compared += 1
        for key, text in array.items():
            if key == "premise_holds":
                assert text == str(m[key]).lower(), (key, text, m[key])
            elif key in ("env_steps", "iteration", "weight_staleness"):
                assert int(text) == m[key], (key, text, m[key])
            else:
                value = float(text)
                assert value == m[key] or (math.isnan(value) and math.isnan(m[key])), (key, text, m[key])
    assert compared >= 1, (sorted(by_iteration), [m["iteration"] for m in diagnostics])
