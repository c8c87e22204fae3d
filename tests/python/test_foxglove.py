"""`liayn foxglove` against an independent client of the Foxglove WebSocket protocol.

The client is written here from the published protocol (foxglove/ws-protocol,
docs/spec.md) over the `websockets` library: it negotiates the subprotocol, reads the
server info and the channel advertisements, subscribes, and decodes the binary message
data frames. The bytes are decoded by the `ros2msg` schema each channel was advertised
with, with mcap-ros2-support's dynamic decoder. Nothing of liayn's decodes anything here.
The training graph (`liayn graph`) opens no port; the bridge opens one, on loopback.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import json
import math
import os
import re
import struct
import time
from pathlib import Path

import pytest

from conftest import ROOT
from liayn_checks import check_lipschitz, msg_fields, start_training_graph

websockets_sync = pytest.importorskip("websockets.sync.client")
mcap_dynamic = pytest.importorskip("mcap_ros2._dynamic")
mujoco = pytest.importorskip("mujoco")

# foxglove_bridge 3 and the Foxglove SDK name the published protocol foxglove.websocket.v1
# so; the messages are the same.
SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01
TCP_LISTEN = "0A"


def listening_ports(pid: int) -> list[tuple[str, int]]:
    """(local address, port) of every TCP socket that process `pid` listens on."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            local, state, inode = fields[1], fields[3], fields[9]
            if state == TCP_LISTEN and inode in inodes:
                address, port = local.split(":")
                found.append((address, int(port, 16)))
    return found


def family_of(pid: int) -> list[int]:
    """`pid` and every process below it."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    family, todo = [], [pid]
    while todo:
        p = todo.pop()
        family.append(p)
        todo.extend(children.get(p, []))
    return family


def plain(value):
    """A message mcap-ros2-support decoded, as dicts and lists."""
    if hasattr(value, "__slots__"):
        return {name: plain(getattr(value, name)) for name in value.__slots__}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    return value


class FoxgloveClient:
    """A client of the Foxglove WebSocket protocol, as its spec describes it."""

    def __init__(self, ws):
        self.ws = ws
        assert ws.subprotocol == SUBPROTOCOL, ws.subprotocol
        self.server_info = None
        self.channels: dict[str, dict] = {}  # topic -> advertised channel
        self.subscriptions: dict[int, dict] = {}  # subscription id -> channel
        self.decoders: dict[int, object] = {}
        self.messages: dict[str, list[tuple[int, dict]]] = {}  # topic -> (timestamp, message)

    def receive_until(self, done, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                frame = self.ws.recv(timeout=min(left, 1.0))
            except TimeoutError:
                continue
            self.handle(frame)
        return True

    def handle(self, frame) -> None:
        if isinstance(frame, str):
            message = json.loads(frame)
            if message["op"] == "serverInfo":
                self.server_info = message
            elif message["op"] == "advertise":
                for channel in message["channels"]:
                    self.channels[channel["topic"]] = channel
            return
        opcode = frame[0]
        if opcode != OP_MESSAGE_DATA:
            return
        subscription, timestamp = struct.unpack_from("<IQ", frame, 1)
        channel = self.subscriptions[subscription]
        decoded = plain(self.decoders[subscription](bytes(frame[13:])))
        self.messages.setdefault(channel["topic"], []).append((timestamp, decoded))

    def subscribe(self, topics: list[str]) -> None:
        subscriptions = []
        for topic in topics:
            channel = self.channels[topic]
            sid = len(self.subscriptions) + 1
            self.subscriptions[sid] = channel
            schema = channel["schema"]
            self.decoders[sid] = mcap_dynamic.generate_dynamic(channel["schemaName"], schema)[channel["schemaName"]]
            subscriptions.append({"id": sid, "channelId": channel["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))


LAYOUT = ROOT / "docs/foxglove/training.json"


def schema_fields(schema: str) -> set[str]:
    """The field names of the top-level type of a ros2msg schema (before its first `===`)."""
    fields = set()
    for line in schema.split("\n====")[0].splitlines():
        line = line.split("#", 1)[0].strip()
        if line and not line.startswith("MSG:") and "=" not in line.split()[1]:
            fields.add(line.split()[1])
    return fields


def check_layout_against(channels: dict[str, dict]) -> None:
    """Every topic and field the shipped Foxglove layout shows is one the bridge advertised."""
    layout = json.loads(LAYOUT.read_text())
    paths = []
    for panel_id, config in layout["configById"].items():
        paths += [p["value"] for p in config.get("paths", [])]
        paths += [config[k]["value"] for k in ("xAxisPath",) if k in config]
        paths += [config[k] for k in ("topicPath", "topicToRender") if k in config]
    assert len(paths) >= 10, paths
    for path in paths:
        topic, _, rest = path.partition(".")
        assert topic in channels, (path, sorted(channels))
        if rest:
            field = re.match(r"(\w+)(\[\d+\])?$", rest)
            assert field and field.group(1) in schema_fields(channels[topic]["schema"]), (path, channels[topic])


def idp_joint_names() -> list[str]:
    """The joints of Gymnasium's InvertedDoublePendulum model, read by MuJoCo itself."""
    import gymnasium

    xml = Path(gymnasium.__file__).parent / "envs/mujoco/assets/inverted_double_pendulum.xml"
    model = mujoco.MjModel.from_xml_path(str(xml))
    return [model.joint(i).name for i in range(model.njnt)]


def test_a_foxglove_client_decodes_a_training_graph(liayn, tmp_path):
    graph = start_training_graph(liayn, tmp_path / "run")
    # With no bridge, no process of the graph listens on any TCP port (DDS is UDP).
    graph_ports = {pid: listening_ports(pid) for pid in family_of(graph.proc.pid)}
    assert not any(graph_ports.values()), graph_ports

    bridge = liayn("foxglove", "--port", "0", tag="foxglove")
    assert bridge.wait_for_stderr("listening on ws://", 30), bridge.stderr()
    port = int(re.search(r"listening on ws://127\.0\.0\.1:(\d+)", bridge.stderr()).group(1))
    # On loopback only, by default.
    assert listening_ports(bridge.proc.pid) == [("0100007F", port)], listening_ports(bridge.proc.pid)

    with websockets_sync.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None,
                                 open_timeout=10) as ws:
        watch_through_foxglove(FoxgloveClient(ws), bridge, graph)
    # The bridge reads a topic over DDS only while a client watches it, as foxglove_bridge.
    assert bridge.wait_for_stderr("/w0/joint_states: no client watches it; unsubscribed", 15), bridge.stderr()[-2000:]
    for unwatched in ("/transitions", "/weights/actor", "/w0/step"):
        assert f"bridging {unwatched} " not in bridge.stderr(), unwatched
    bridge.interrupt()
    assert bridge.wait(30) == 0, bridge.stderr()
    graph.interrupt()
    assert graph.wait(60) == 0, graph.stderr()[-3000:]
    assert re.search(r"topic: /w0/joint_states type=sensor_msgs/msg/JointState messages=[1-9]", bridge.stdout()), \
        bridge.stdout()


def watch_through_foxglove(client: FoxgloveClient, bridge, graph) -> None:
    """Subscribes to the training view's topics and checks what arrives."""
    wanted = {"/w0/joint_states": "sensor_msgs/msg/JointState",
              "/diagnostics/lipschitz": "liayn_msgs/msg/LipschitzDiagnostics",
              "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
              "/eval": "liayn_msgs/msg/Evaluation"}
    assert client.receive_until(lambda: client.server_info and set(wanted) <= set(client.channels), 60), (
        client.server_info, sorted(client.channels), bridge.stderr()[-3000:])
    assert client.server_info["name"] == "liayn", client.server_info
    for topic, type_name in wanted.items():
        channel = client.channels[topic]
        assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == \
            ("cdr", type_name, "ros2msg"), channel
    check_layout_against(client.channels)
    client.subscribe(list(wanted))

    def enough():
        return all(len(client.messages.get(t, [])) >= n for t, n in
                   [("/w0/joint_states", 20), ("/diagnostics/lipschitz", 2), ("/diagnostics", 2)])

    assert client.receive_until(enough, 150), ({t: len(m) for t, m in client.messages.items()},
                                               graph.stderr()[-2000:], bridge.stderr()[-2000:])
    now_ns = time.time_ns()
    joints = idp_joint_names()
    for stamp, m in client.messages["/w0/joint_states"]:
        assert abs(now_ns - stamp) < 600e9, (stamp, now_ns)  # the message data's log time
        assert m["name"] == joints, (m["name"], joints)
        assert len(m["position"]) == len(m["velocity"]) == len(joints), m
        assert all(math.isfinite(x) for x in m["position"] + m["velocity"]), m
    lipschitz = [m for _, m in client.messages["/diagnostics/lipschitz"]]
    assert all(list(m) == msg_fields("LipschitzDiagnostics") for m in lipschitz), lipschitz[0]
    check_lipschitz(lipschitz, [m for _, m in client.messages["/diagnostics"]])


def test_the_bridge_listens_elsewhere_only_when_asked_and_says_why_it_cannot(liayn):
    taken = liayn("foxglove", "--port", "0", tag="first")
    assert taken.wait_for_stderr("listening on ws://", 30), taken.stderr()
    port = int(re.search(r"listening on ws://127\.0\.0\.1:(\d+)", taken.stderr()).group(1))
    # A second bridge on the same port fails at once, naming the port, before joining DDS.
    second = liayn("foxglove", "--port", str(port), tag="second")
    assert second.wait(30) != 0
    assert f"127.0.0.1:{port}" in second.stderr() and "WebSocket server" in second.stderr(), second.stderr()
    wide = liayn("foxglove", "--address", "0.0.0.0", "--port", "0", tag="wide")
    assert wide.wait_for_stderr("listening on ws://", 30), wide.stderr()
    assert [a for a, _ in listening_ports(wide.proc.pid)] == ["00000000"], listening_ports(wide.proc.pid)
    for node in (taken, wide):
        node.interrupt()
        assert node.wait(30) == 0, node.stderr()
