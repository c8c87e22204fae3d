"""The node suite across hosts: the learner on one host, a worker (simulator + policy node)
on each of two others, and an independent DDS peer (Cyclone) on a fourth, all of them
network namespaces on one bridge (`lan.py`; root only, made and removed by the test). Every
node runs with `ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET` and finds the others by multicast on
the link, as on a robot's LAN; nothing is on loopback.

Shown: training runs to its budget; a worker host that dies (both its processes SIGKILLed)
and comes back at once is heard again as a new incarnation within 5 s; the peer on
the fourth host decodes the learner's `/diagnostics` and `/eval`.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from conftest import ROOT, Node
from lan import Lan, can_make_hosts

HERE = Path(__file__).resolve().parent
ENV = "InvertedDoublePendulum"
BUDGET = 6000  # env steps over both workers


@pytest.fixture
def lan():
    if not can_make_hosts():
        pytest.skip("needs root and iproute2 to make network namespaces")
    net = Lan(["learner", "w0", "w1", "peer"], tag=os.getpid() % 200 + 20).up()
    try:
        yield net
    finally:
        net.down()


def subnet_prefix(host) -> list[str]:
    return [*host.prefix(), "env", "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET"]


def start_worker(lan, rank: int, domain: int, workdir: Path, incarnation: int) -> list[Node]:
    host = lan[f"w{rank}"]
    ns = f"__ns:=/w{rank}"
    tag = f"w{rank}_{incarnation}"
    return [
        Node(["sim", "--env", ENV, "--seed", str(rank), "--ros-args", "-r", ns,
              "-p", f"publish_clock:={'true' if rank == 0 else 'false'}"],
             domain, workdir, f"{tag}_sim", prefix=subnet_prefix(host)),
        Node(["policy", "--env", ENV, "--rank", str(rank), "--ros-args", "-r", ns],
             domain, workdir, f"{tag}_policy", prefix=subnet_prefix(host)),
    ]


# Runs on the peer host: a Cyclone participant on that host's link (multicast discovery,
# like any DDS tool on the LAN) reading the learner's /diagnostics and /eval.
PEER = textwrap.dedent(
    """
    import json, os, sys, time
    domain, address, seconds = sys.argv[1:4]
    os.environ["CYCLONEDDS_URI"] = f'''<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any">
      <General><Interfaces><NetworkInterface address="{address}"/></Interfaces></General>
      </Domain></CycloneDDS>'''
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration
    from ros_idl import DiagnosticArray, Evaluation
    qos = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(100))
    dp = DomainParticipant(int(domain))
    diagnostics = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray), qos=qos)
    evals = DataReader(dp, Topic(dp, "rt/eval", Evaluation), qos=qos)
    names, arrays, returns = set(), 0, []
    deadline = time.monotonic() + float(seconds)
    while time.monotonic() < deadline:
        # The learner's writers dispose their instances when it ends: Cyclone hands those
        # over as InvalidSample, which carry no data.
        for array in diagnostics.take(N=100):
            if isinstance(array, DiagnosticArray):
                arrays += 1
                names.update(status.name for status in array.status)
        returns += [e.return_mean for e in evals.take(N=100) if isinstance(e, Evaluation)]
        time.sleep(0.05)
    print(json.dumps({"arrays": arrays, "names": sorted(names), "returns": returns}))
    """
)


def test_learner_and_workers_on_three_hosts_with_a_peer_on_a_fourth(lan, tmp_path, domain_id):
    run_dir = tmp_path / "run"
    learner = Node(
        ["learner", "--run-dir", str(run_dir), "--ros-args",
         "--params-file", str(ROOT / "params/sam_wgangp_idp.yaml"),
         "-p", "workers:=2", "-p", f"total_env_steps:={BUDGET}",
         "-p", "eval.every:=100", "-p", "eval.episodes:=1",
         "-p", f"demos.path:={ROOT / 'bags/idp_expert'}"],
        domain_id, tmp_path, "learner", prefix=subnet_prefix(lan["learner"]),
    )
    peer = subprocess.Popen(
        [*lan["peer"].prefix(), sys.executable, "-c", PEER, str(domain_id), lan["peer"].address, "45"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=HERE,
    )
    nodes = [learner, *start_worker(lan, 0, domain_id, tmp_path, 0)]
    first_w1 = start_worker(lan, 1, domain_id, tmp_path, 0)
    nodes += first_w1
    try:
        assert learner.wait_for_stderr("eval return", timeout=90), learner.stderr()

        # Host w1 dies: both its processes SIGKILLed, no goodbye on the wire.
        for node in first_w1:
            node.kill()
        assert learner.wait_for_stderr("training goes on without it", timeout=30), learner.stderr()

        # ... and comes back at once: the learner takes the new incarnation's batches.
        restarted = time.monotonic()
        nodes += start_worker(lan, 1, domain_id, tmp_path, 1)
        assert learner.wait_for_stderr("worker 1 restarted", timeout=15), learner.stderr()
        heard_after = time.monotonic() - restarted
        print(f"worker host 1 heard again {heard_after:.1f} s after its restart")
        # Measured 1.3-2.5 s (3 runs, two trainings running beside them). Before the RustDDS
        # patch of decision 0003, a restarted worker could go unheard for the dead one's 50 s lease.
        assert heard_after <= 5.0, f"the restarted worker host was heard only after {heard_after:.1f} s"

        # Training runs to its budget and ends well.
        assert learner.wait(timeout=240) == 0, learner.stderr()
        summary = re.search(r"learner: summary: .*env_steps=(\d+)", learner.stderr())
        assert summary and int(summary.group(1)) >= BUDGET, learner.stderr()[-2000:]
        assert (run_dir / "eval.csv").is_file() and (run_dir / "learning_curve.png").is_file()

        out, err = peer.communicate(timeout=90)
        assert peer.returncode == 0, err
        seen = json.loads(out.strip().splitlines()[-1])
    finally:
        for node in nodes:
            node.kill()
        if peer.poll() is None:
            peer.kill()
    # The peer decoded the learner's diagnostics and its evaluations.
    assert seen["arrays"] > 0, seen
    assert any("learner" in name for name in seen["names"]), seen
    assert len(seen["returns"]) > 0, seen
