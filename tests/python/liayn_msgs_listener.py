"""An rclpy node that listens to a training graph with the liayn_msgs Python classes that
colcon generated from msgs/ (run it under that workspace: `. install/setup.sh`).

It subscribes to `/diagnostics/lipschitz` (LipschitzDiagnostics), `/eval` (Evaluation),
`/w0/step` (EnvStep) and `/diagnostics` (DiagnosticArray, a standard type, to check the
others against), waits until each has brought `--count` messages or `--seconds` have
passed, and prints one JSON document: every message decoded field by field, and the type
and type hash of every endpoint on those topics as rclpy's graph API reports them (its own
subscriptions included, whose hashes rclpy computed from the generated classes).
Exit status 0 when every topic brought its messages, 1 when one did not.

Used by tests/python/test_colcon_msgs.py; also a usage example of the generated package.
"""

from __future__ import annotations

import argparse
import json
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from liayn_msgs.msg import EnvStep, Evaluation, LipschitzDiagnostics

TOPICS = {
    "/diagnostics/lipschitz": LipschitzDiagnostics,
    "/eval": Evaluation,
    "/w0/step": EnvStep,
    "/diagnostics": DiagnosticArray,
}
KEEP_AT_MOST = 200


def plain(value):
    """A message as JSON-ready values: nested messages as dicts, sequences as lists."""
    if hasattr(value, "get_fields_and_field_types"):
        return {name: plain(getattr(value, name)) for name in value.get_fields_and_field_types()}
    if hasattr(value, "tolist"):  # array.array and numpy arrays (rosidl's numeric sequences)
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    return value


def keep(messages: list, message) -> None:
    if len(messages) < KEEP_AT_MOST:
        messages.append(plain(message))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2, help="messages wanted on each topic")
    parser.add_argument("--seconds", type=float, default=120.0, help="the most to wait for them")
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node("liayn_msgs_listener")
    heard: dict[str, list] = {topic: [] for topic in TOPICS}
    for topic, cls in TOPICS.items():
        # Default QoS (reliable, volatile, keep last 10) matches liayn's Events profile.
        node.create_subscription(cls, topic, lambda m, t=topic: keep(heard[t], m), 10)
    deadline = time.monotonic() + args.seconds
    while time.monotonic() < deadline and any(len(h) < args.count for h in heard.values()):
        rclpy.spin_once(node, timeout_sec=0.1)

    endpoints = {}
    for topic in TOPICS:
        infos = node.get_publishers_info_by_topic(topic) + node.get_subscriptions_info_by_topic(topic)
        endpoints[topic] = [
            {"node": i.node_name, "kind": i.endpoint_type.name, "type": i.topic_type,
             "hash": str(i.topic_type_hash)}
            for i in infos
        ]
    print(json.dumps({"heard": heard, "endpoints": endpoints}))
    node.destroy_node()
    rclpy.shutdown()
    return 0 if all(len(h) >= args.count for h in heard.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
