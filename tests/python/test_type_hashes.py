"""REP 2011 type hashes and `/clock`, as the ROS 2 tools see liayn's endpoints.

Since Iron, every ROS 2 endpoint announces the hash of its type in discovery, rclpy's graph
API reports it (`ros2 topic info -v`), and rosbag2 records it. The hashes liayn computes from
its `.msg` texts are checked here against two independent sources: the type description
files the ROS 2 Kilted wheels ship (`share/<pkg>/msg/<Type>.json`, written by rosidl at the
wheels' build), and, for liayn's own package, rosidl's own generator
(`rosidl_adapter` .msg -> .idl, then `rosidl_generator_type_description`) run on `msgs/msg`.
Then a training graph is read through rclpy: `/clock` has one type, and every endpoint of
a liayn node carries the hash rclpy itself computes for its type.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
rosidl_generator_type_description = pytest.importorskip("rosidl_generator_type_description")

from rosidl_adapter.msg import convert_msg_to_idl  # noqa: E402

from conftest import ROOT, run_liayn  # noqa: E402
from test_rclpy import ros  # noqa: E402,F401  (the rclpy probe node fixture)

MSGS = ROOT / "msgs"


def share(pkg: str) -> Path:
    """A package's share folder: the ROS 2 wheels install into the venv's `share/`."""
    return Path(sys.prefix) / "share" / pkg


def liayn_hashes() -> dict[str, str]:
    out = run_liayn("interface", "list", "--hashes")
    assert out.returncode == 0, out.stderr
    pairs = [line.split() for line in out.stdout.splitlines()]
    return {name: digest for name, digest in pairs}


def wheel_hash(type_name: str) -> str:
    pkg, kind, name = type_name.split("/")
    description = share(pkg) / kind / f"{name}.json"
    (top,) = [h for h in json.loads(description.read_text())["type_hashes"] if h["type_name"] == type_name]
    return top["hash_string"]


def rosidl_hashes_of_liayn_msgs(out: Path) -> dict[str, str]:
    """rosidl's hashes of `msgs/msg/*.msg`, made as a ROS workspace build makes them."""
    idl_dir = out / "idl" / "msg"
    idl_dir.mkdir(parents=True)
    idl_tuples = []
    for msg in sorted((MSGS / "msg").glob("*.msg")):
        convert_msg_to_idl(MSGS, "liayn_msgs", Path("msg") / msg.name, idl_dir)
        idl_tuples.append(f"{out / 'idl'}:msg/{msg.stem}.idl")
    deps = ["std_msgs", "builtin_interfaces"]
    arguments = {
        "package_name": "liayn_msgs",
        "output_dir": str(out / "json"),
        "idl_tuples": idl_tuples,
        "include_paths": [f"{d}:{share(d)}" for d in deps],
    }
    arguments_file = out / "arguments.json"
    arguments_file.write_text(json.dumps(arguments))
    hashes = {}
    for path in rosidl_generator_type_description.generate_type_hash(str(arguments_file)):
        top = json.loads(Path(path).read_text())["type_hashes"][0]
        hashes[top["type_name"]] = top["hash_string"]
    return hashes


def test_every_hash_equals_the_one_rosidl_makes(tmp_path):
    ours = liayn_hashes()
    own = {t: h for t, h in ours.items() if t.startswith("liayn_msgs/")}
    standard = {t: h for t, h in ours.items() if not t.startswith("liayn_msgs/")}
    assert len(own) == len(list((MSGS / "msg").glob("*.msg")))
    # The standard types (and ros2-client's Log, ParameterEvent, services), as Kilted ships them.
    assert {"sensor_msgs/msg/JointState", "rcl_interfaces/msg/Log", "rcl_interfaces/srv/GetParameters"} <= set(standard)
    assert {t: wheel_hash(t) for t in standard} == standard
    # liayn's own package, hashed by rosidl from the same .msg files.
    assert rosidl_hashes_of_liayn_msgs(tmp_path) == own


def endpoint_hashes(node, topic: str) -> list[tuple[str, str, str]]:
    """(node, type, hash) of every endpoint on `topic`, publishers and subscriptions."""
    infos = node.get_publishers_info_by_topic(topic) + node.get_subscriptions_info_by_topic(topic)
    return [(i.node_name, i.topic_type, str(i.topic_type_hash)) for i in infos]


def test_a_training_graph_as_rclpy_sees_its_types(liayn, ros, tmp_path):
    # A training graph (simulator, policy node, learner), and a recorder of /clock with
    # use_sim_time: the one node here that reads /clock.
    graph = liayn(
        "graph", "--workers", "1", "--run-dir", str(tmp_path / "run"), "--ros-args",
        "--params-file", str(ROOT / "params/sam_wgangp_idp.yaml"),
        "-p", "batch_size:=32", "-p", "total_env_steps:=100000", tag="graph")
    assert graph.wait_for_stderr("taking /transitions", 120), graph.stderr()
    recorder = liayn("record", "-o", str(tmp_path / "bag"), "/clock", "--ros-args", "-p", "use_sim_time:=true",
                     tag="record")

    liayn_nodes = {"sim", "policy", "learner", "recorder"}

    def graph_seen():
        names = {n for n, _ in ros.get_node_names_and_namespaces()}
        return liayn_nodes <= names and dict(ros.get_topic_names_and_types()).get("/clock")

    assert ros.spin_until(graph_seen, 30), (ros.get_node_names_and_namespaces(), recorder.stderr())
    ros.spin_until(lambda: False, 3)  # the last endpoints' discovery

    # /clock: one type only (ros2-client's nodes once read it as builtin_interfaces/msg/Time).
    types = dict(ros.get_topic_names_and_types())
    assert types["/clock"] == ["rosgraph_msgs/msg/Clock"], types["/clock"]
    clock_readers = [i.node_name for i in ros.get_subscriptions_info_by_topic("/clock")]
    assert "recorder" in clock_readers and "_NODE_NAME_UNKNOWN_" not in clock_readers, clock_readers

    # Every endpoint of a liayn node announces the hash rclpy has for its type: for the
    # standard types, rclpy's own publisher of that type; for liayn_msgs, the wheels have
    # none, so rosidl's generator on msgs/msg (as above).
    own = rosidl_hashes_of_liayn_msgs(tmp_path / "rosidl")
    checked = {}
    for topic, topic_types in types.items():
        for node_name, type_name, digest in endpoint_hashes(ros, topic):
            if node_name not in liayn_nodes:
                continue
            if type_name.startswith("liayn_msgs/"):
                expected = own[type_name]
            else:
                expected = reference_hash(ros, type_name)
            assert digest == expected, (topic, node_name, type_name, digest, expected)
            checked[topic] = type_name
    for topic in ["/clock", "/joint_states", "/w0/step", "/transitions", "/rosout", "/parameter_events",
                  "/diagnostics"]:
        assert any(t == topic or t.endswith(topic) for t in checked), (topic, sorted(checked))
    recorder.interrupt()
    assert recorder.wait(30) == 0, recorder.stderr()
    graph.interrupt()
    assert graph.wait(60) == 0, graph.stderr()[-3000:]

    # The bag the recorder wrote stores the hash too (metadata.yaml and the MCAP channel).
    meta = (tmp_path / "bag" / "metadata.yaml").read_text()
    assert f"type_description_hash: {reference_hash(ros, 'rosgraph_msgs/msg/Clock')}" in meta, meta


_REFERENCE: dict[str, str] = {}


def reference_hash(node, type_name: str) -> str:
    """The hash rclpy announces for `type_name`: read off a publisher of it made here."""
    if type_name not in _REFERENCE:
        import importlib

        pkg, _, name = type_name.split("/")
        cls = getattr(importlib.import_module(f"{pkg}.msg"), name)
        topic = f"/type_hash_probe_{pkg}_{name}".lower()
        pub = node.create_publisher(cls, topic, 1)
        (info,) = node.get_publishers_info_by_topic(topic)
        _REFERENCE[type_name] = str(info.topic_type_hash)
        node.destroy_publisher(pub)
    return _REFERENCE[type_name]
