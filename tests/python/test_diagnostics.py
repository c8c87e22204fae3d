"""`liayn train` streams its Lipschitz diagnostics live: an independent DDS peer (Cyclone
DDS, loopback) decodes `/diagnostics/lipschitz` (liayn_msgs/LipschitzDiagnostics),
`/diagnostics` (diagnostic_msgs/DiagnosticArray) and `/eval` (liayn_msgs/Evaluation) with
types declared from the .msg files, as `ros2 topic echo` would; the values are the ones the
run wrote into metrics.csv; the run's diagnostics bag opens in rosbags with the same
messages.

Run after `cargo build --release --workspace --bins`.
"""

import csv
import math
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from rosbags.highlevel import AnyReader

from conftest import ROOT
from ros_idl import DiagnosticArray, Evaluation, LipschitzDiagnostics


def reliable_qos() -> Qos:
    return Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.Durability.Volatile,
        Policy.History.KeepLast(100),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


def test_training_streams_diagnostics_that_ros_tools_decode(liayn, tmp_path, domain_id, cyclone_loopback):
    dp = DomainParticipant(domain_id)
    readers = {
        "lipschitz": DataReader(dp, Topic(dp, "rt/diagnostics/lipschitz", LipschitzDiagnostics), qos=reliable_qos()),
        "array": DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=reliable_qos()),
        "eval": DataReader(dp, Topic(dp, "rt/eval", Evaluation), qos=reliable_qos()),
    }
    run = tmp_path / "run"
    trainer = liayn(
        "train", "--run-dir", str(run), "--no-progress", "--ros-args",
        "--params-file", str(ROOT / "params/sam_wgangp_idp.yaml"),
        "-p", f"demos.path:={ROOT / 'bags/idp_expert'}",
        "-p", "workers:=2", "-p", "batch_size:=32", "-p", "total_env_steps:=2000",
        "-p", "eval.every:=25", "-p", "eval.episodes:=1", tag="train",
    )
    got = {k: [] for k in readers}
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and trainer.proc.poll() is None:
        for k, r in readers.items():
            got[k] += [s for s in r.take(N=100) if isinstance(s, IdlStruct)]
        time.sleep(0.01)
    assert trainer.wait(timeout=60) == 0, trainer.stderr()
    for k, r in readers.items():
        got[k] += [s for s in r.take(N=100) if isinstance(s, IdlStruct)]

    with open(run / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    # 2000 env steps of 2 workers x 2 = 500 iterations, an evaluation every 25.
    assert len(rows) == 20, len(rows)
    lip = got["lipschitz"]
    # The first publications may go out before Cyclone has matched the writer.
    assert len(lip) >= 15, (len(lip), trainer.stderr())
    by_iteration = {int(float(r["iteration"])): r for r in rows}
    for m in lip:
        row = by_iteration[m.iteration]
        assert m.env_steps == int(float(row["env_steps"]))
        assert math.isclose(m.c_validity_mean, float(row["eval_c_validity"]), rel_tol=1e-12)
        assert 0.0 <= m.c_validity_min <= m.c_validity_mean <= 1.0
        assert m.g_mean > 0 and m.h_max >= m.h_mean > 0 and m.pairs > 0
    statuses = [a.status[0] for a in got["array"]]
    assert statuses and all(s.name == "liayn_train: lipschitz" for s in statuses)
    for s in statuses:
        values = {kv.key: kv.value for kv in s.values}
        c = float(values["c_validity_mean"])
        assert s.level == (1 if c < 0.5 else 0), (s.level, c, s.message)
    evals = got["eval"]
    assert evals and all(e.env == "InvertedDoublePendulum" and e.episodes == 1 for e in evals)
    for e in evals:
        assert math.isclose(e.return_mean, float(by_iteration[e.iteration]["eval_return_mean"]), rel_tol=1e-12)

    # The same messages, recorded by the run itself.
    with AnyReader([run / "diagnostics"]) as reader:
        counts = {}
        for conn, _, raw in reader.messages():
            reader.deserialize(raw, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
    assert counts == {"/diagnostics/lipschitz": 20, "/diagnostics": 20, "/eval": 20}, counts
