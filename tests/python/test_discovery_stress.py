"""Discovery between liayn and rclpy (Fast DDS), round after round, in both start orders.

Each round takes a fresh ROS_DOMAIN_ID and starts an rclpy node and two liayn processes
(`liayn sim` and `liayn record`), one side first and the other a moment later; odd rounds
reverse the order. The round passes when every endpoint has matched within
DEADLINE_S of the later side's start:
- rclpy lists both liayn nodes, and sees the simulator's `/joint_states`, `/rosout` and
  parameter services;
- a JointState reaches rclpy, and a `list_parameters` call on the simulator answers;
- the recorder's subscription matches rclpy's publisher (both sides see the match).

This is the probe that once found rclpy and three liayn processes in a row unmatched for
25 s (issue 36). `LIAYN_STRESS_ROUNDS` sets the number of rounds (default 20). Run it with
two trainings beside it for the loaded case (docs/reliability.md has the runs).

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import os
import statistics
import time

import pytest

from conftest import Node, next_domain_id

rclpy = pytest.importorskip("rclpy")

from rcl_interfaces.srv import ListParameters  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

ROUNDS = int(os.environ.get("LIAYN_STRESS_ROUNDS", "20"))
DEADLINE_S = 10.0
LIAYN_NODES = {"sim", "recorder"}


class Rclpy:
    """An rclpy node on `domain`, with a JointState publisher for the recorder."""

    def __init__(self, domain: int):
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("stress_probe", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.joint_states = []
        self.node.create_subscription(JointState, "/joint_states", self.joint_states.append, 10)
        self.publisher = self.node.create_publisher(JointState, "/stress", 10)
        self.parameters = self.node.create_client(ListParameters, "/sim/list_parameters")
        self.answer = None

    def missing(self) -> list[str]:
        """What has not matched yet (empty: everything has)."""
        node = self.node
        missing = []
        names = {n for n, _ in node.get_node_names_and_namespaces()}
        missing += [f"node {n}" for n in sorted(LIAYN_NODES - names)]
        for topic in ("/joint_states", "/rosout"):
            if "sim" not in {i.node_name for i in node.get_publishers_info_by_topic(topic)}:
                missing.append(f"sim's {topic} publisher")
        if not self.joint_states:
            missing.append("a JointState")
        if not self.parameters.service_is_ready():
            missing.append("sim's list_parameters service")
        elif self.answer is None:
            self.answer = self.parameters.call_async(ListParameters.Request())
        elif not (self.answer.done() and self.answer.result() is not None):
            missing.append("sim's list_parameters answer")
        if "recorder" not in {i.node_name for i in node.get_subscriptions_info_by_topic("/stress")}:
            missing.append("the recorder's /stress subscription in the graph")
        if self.publisher.get_subscription_count() < 1:
            missing.append("the recorder's match of rclpy's /stress publisher")
        return missing

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def start_liayn(domain: int, workdir, round_no: int) -> list[Node]:
    sim = Node(["sim", "--env", "InvertedDoublePendulum", "--policy", "random", "--rate", "1"],
               domain, workdir, f"sim{round_no}")
    recorder = Node(["record", "-o", str(workdir / f"bag{round_no}"), "/stress"], domain, workdir,
                    f"recorder{round_no}")
    return [sim, recorder]


def one_round(round_no: int, rclpy_first: bool, workdir) -> tuple[float | None, list[str], list[Node]]:
    """Seconds from the later side's start to every match (None: not within DEADLINE_S)."""
    domain = next_domain_id()
    if rclpy_first:
        probe = Rclpy(domain)
        probe.spin(0.5)
        nodes = start_liayn(domain, workdir, round_no)
    else:
        nodes = start_liayn(domain, workdir, round_no)
        for n in nodes:
            assert n.wait_for_stderr(" on /", 30), n.stderr()
        probe = Rclpy(domain)
    started = time.monotonic()
    missing = probe.missing()
    while missing and time.monotonic() - started < DEADLINE_S:
        probe.spin(0.05)
        missing = probe.missing()
    elapsed = time.monotonic() - started
    probe.close()
    return (None if missing else elapsed), missing, nodes


def test_rclpy_and_liayn_match_every_endpoint_in_either_order(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    times: dict[str, list[float]] = {"rclpy first": [], "liayn first": []}
    failures = []
    for round_no in range(ROUNDS):
        order = "rclpy first" if round_no % 2 == 0 else "liayn first"
        elapsed, missing, nodes = one_round(round_no, order == "rclpy first", tmp_path)
        for n in nodes:
            n.interrupt()
        for n in nodes:
            try:
                n.wait(15)
            except Exception:
                n.kill()
        if elapsed is None:
            failures.append((round_no, order, missing, [n.stderr()[-800:] for n in nodes]))
        else:
            times[order].append(elapsed)
    with capsys.disabled():
        for order, ts in times.items():
            if ts:
                print(f"\ndiscovery stress, {order}: {len(ts)} rounds matched, median {statistics.median(ts):.2f} s, "
                      f"max {max(ts):.2f} s")
        print(f"discovery stress: {len(failures)} of {ROUNDS} rounds unmatched after {DEADLINE_S} s")
    assert not failures, failures
