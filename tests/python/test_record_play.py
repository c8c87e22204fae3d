"""`liayn record`, `liayn play` and `liayn bag info` against independent implementations.

Recording: the simulator node (`liayn sim`) is recorded; the bag is read by liayn_bag's
reader (`liayn bag info`, `liayn-bag-tool dump`) and decoded by the Python `mcap` reader with
`mcap-ros2-support` from the schemas the recorder stored, so both the schemas and the bytes
are checked. Playing: bags written by `rosbags`' own rosbag2 writer are played to Cyclone DDS
readers (loopback only, see conftest), which decode every message with types declared here
from the ROS 2 definitions; their re-serialized bytes must equal the bag's.

Run after `cargo build --release --workspace --bins`.
"""

import json
import os
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl import types as t
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.interfaces import Qos as BagQos
from rosbags.interfaces import QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore

from conftest import ROOT, release_binary, run_liayn

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
HOPPER_JOINTS = ["rootx", "rootz", "rooty", "thigh_joint", "leg_joint", "foot_joint"]
START_NS = 1_717_000_000_000_000_000


# --- ROS 2 types as rosidl maps them to DDS ---------------------------------------------

from ros_idl import Clock, Header, JointState, Time  # noqa: E402,F401


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


def cyclone_qos(reliable: bool, transient_local: bool = False, depth: int = 100) -> Qos:
    return Qos(
        Policy.Reliability.Reliable(duration(seconds=1)) if reliable else Policy.Reliability.BestEffort,
        Policy.Durability.TransientLocal if transient_local else Policy.Durability.Volatile,
        Policy.History.KeepLast(depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


class Cyclone:
    """A Cyclone DDS participant on the test's domain."""

    def __init__(self, domain: int):
        self.dp = DomainParticipant(domain)
        self.topics: dict[str, Topic] = {}

    def reader(self, name: str, ty, qos: Qos) -> DataReader:
        if name not in self.topics:
            self.topics[name] = Topic(self.dp, "rt" + name, ty)
        return DataReader(self.dp, self.topics[name], qos=qos)


def take_timed(readers: dict, done, timeout: float, node=None) -> dict:
    """Takes from every reader until `done(samples)`; each sample with its arrival time."""
    got = {k: [] for k in readers}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for k, r in readers.items():
            # A writer leaving shows up as an InvalidSample (an instance state change).
            got[k] += [(time.monotonic(), s) for s in r.take(N=100) if isinstance(s, IdlStruct)]
        if done(got):
            return got
        time.sleep(0.001)
    log = node.stderr() if node is not None else ""
    counts = {k: len(v) for k, v in got.items()}
    pytest.fail(f"timed out after {timeout} s with {counts}; node log:\n{log}")


def qos_profile(reliability: QosReliability, durability: QosDurability, depth: int) -> BagQos:
    infinite = QosTime(sec=9223372036, nsec=854775807)
    return BagQos(
        history=QosHistory.KEEP_LAST,
        depth=depth,
        reliability=reliability,
        durability=durability,
        deadline=infinite,
        lifespan=infinite,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=infinite,
        avoid_ros_namespace_conventions=False,
    )


def rosbags_bag(path: Path, topics: dict, messages: list[tuple[str, int, object]]) -> list:
    """Writes `messages` (topic, log time, message) with rosbags' writer; `topics` maps each
    topic to (type, offered QoS profile). Returns (topic, log time, CDR bytes)."""
    writer = RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP)
    written = []
    with writer:
        conns = {
            topic: writer.add_connection(topic, ty, typestore=TYPESTORE, offered_qos_profiles=[qos])
            for topic, (ty, qos) in topics.items()
        }
        for topic, log_time, msg in messages:
            data = bytes(TYPESTORE.serialize_cdr(msg, topics[topic][0]))
            writer.write(conns[topic], log_time, data)
            written.append((topic, log_time, data))
    return written


def ros_string(text: str):
    return TYPESTORE.types["std_msgs/msg/String"](data=text)


def ros_joint_state(k: int, stamp_ns: int):
    R = TYPESTORE.types
    return R["sensor_msgs/msg/JointState"](
        header=R["std_msgs/msg/Header"](
            stamp=R["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
            frame_id="world",
        ),
        name=["a", "b"],
        position=np.array([k * 0.5, -k * 0.25]),
        velocity=np.array([1.0, float(k)]),
        effort=np.array([], dtype=np.float64),
    )


def load_metadata(bag: Path) -> dict:
    import yaml

    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def info_counts(text: str) -> tuple[int, dict[str, tuple[str, int]]]:
    total = int(re.search(r"^Messages:\s+(\d+)$", text, re.M).group(1))
    topics = {
        m.group(1): (m.group(2), int(m.group(3)))
        for m in re.finditer(r"Topic: (\S+) \| Type: (\S+) \| Count: (\d+) \|", text)
    }
    return total, topics


def bag_tool_dump(*args) -> list[dict]:
    tool = release_binary("liayn-bag-tool")
    res = subprocess.run([str(tool), "dump", *map(str, args)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return [json.loads(line) for line in res.stdout.splitlines()]


def stamp_ns(header_or_time) -> int:
    tm = getattr(header_or_time, "stamp", header_or_time)
    return tm.sec * 10**9 + tm.nanosec


# --- recording ----------------------------------------------------------------------------


def start_recording_of_sim(liayn, bag: Path, ns: str, extra_sim=()):
    topics = [f"{ns}/joint_states", f"{ns}/step", "/clock"]
    rec = liayn("record", "-o", str(bag), *topics, tag="record")
    assert rec.wait_for_stderr(f"into {bag}"), rec.stderr()
    sim = liayn("sim", "--env", "Hopper", "--policy", "random", *extra_sim,
                "--ros-args", "-r", f"__ns:={ns}", tag="sim")
    for topic in topics:
        assert rec.wait_for_stderr(f"recording {topic} ("), rec.stderr() + sim.stderr()
    return rec, sim


def test_record_the_simulator(liayn, tmp_path, ros_namespace):
    bag = tmp_path / "sim_bag"
    ns = ros_namespace
    rec, sim = start_recording_of_sim(liayn, bag, ns, ("--steps", "600", "--rate", "2"))
    assert sim.wait(timeout=60) == 0, sim.stderr()
    steps_run = int(re.search(r"steps=(\d+)", sim.stdout()).group(1))
    assert steps_run == 600
    time.sleep(0.5)
    rec.interrupt()
    assert rec.wait(timeout=30) == 0, rec.stderr()
    assert "panicked" not in rec.stderr()
    assert f"summary: bag={bag} " in rec.stdout()

    # liayn_bag's reader (strict: a finished bag) through `liayn bag info`
    info = run_liayn("bag", "info", str(bag))
    assert info.returncode == 0, info.stderr
    total, topics = info_counts(info.stdout)
    assert {k: v[0] for k, v in topics.items()} == {
        f"{ns}/joint_states": "sensor_msgs/msg/JointState",
        f"{ns}/step": "liayn_msgs/msg/EnvStep",
        "/clock": "rosgraph_msgs/msg/Clock",
    }
    n_steps = topics[f"{ns}/step"][1]
    # 600 steps at rate 2 take 2.4 s; the recorder joins within a fraction of that.
    assert 400 <= n_steps <= 600 + 100, topics
    assert total == sum(v[1] for v in topics.values())

    # The same bytes through liayn-bag-tool, and decoded by mcap + mcap-ros2-support from
    # the schemas the recorder stored.
    dumped = bag_tool_dump(bag, "--no-data")
    assert len(dumped) == total
    (mcap_path,) = bag.glob("*.mcap")
    decoded = {topic: [] for topic in topics}
    with mcap_path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == total
        for ch in summary.channels.values():
            qos = ch.metadata["offered_qos_profiles"]
            assert "reliability: reliable" in qos and "history: unknown" in qos, qos
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            decoded[channel.topic].append((message.log_time, message.publish_time, msg))
    steps = [m for _, _, m in decoded[f"{ns}/step"]]
    # Reliable and in order: consecutive transitions, nothing lost once subscribed.
    for a, b in zip(steps, steps[1:]):
        if a.terminated or a.truncated:
            assert (b.episode, b.step) == (a.episode + 1, 0), (a.episode, a.step, b.episode, b.step)
        else:
            assert (b.episode, b.step) == (a.episode, a.step + 1), (a.episode, a.step, b.episode, b.step)
        assert stamp_ns(b.header) > stamp_ns(a.header)
    assert len(steps[0].observation) == 11 and list(steps[-1].reward_term_names)[0] == "forward"
    for _, _, js in decoded[f"{ns}/joint_states"]:
        assert list(js.name) == HOPPER_JOINTS and len(js.position) == 6
    # Every frame is published on the three topics. Each topic was subscribed when its own
    # publisher was discovered, so they start at slightly different frames; from the
    # latest start on, the three carry the same frames (the monitoring streams may drop
    # a sample for a slow reader, never more than a few), up to the same last one.
    stamps = {
        "step": [stamp_ns(s.header) for s in steps],
        "joints": [stamp_ns(js.header) for _, _, js in decoded[f"{ns}/joint_states"]],
        "clock": [stamp_ns(c.clock) for _, _, c in decoded["/clock"]],
    }
    common_start = max(v[0] for v in stamps.values())
    # The tail reaches every topic, give or take the few frames a monitoring stream may drop
    # under load (Hopper's frame is 8 ms of simulated time).
    lasts = [v[-1] for v in stamps.values()]
    assert max(lasts) - min(lasts) <= 5 * 8_000_000, ("the tail reaches every topic", lasts)
    in_common = {k: {x for x in v if x >= common_start} for k, v in stamps.items()}
    assert len(in_common["step"]) >= 300
    for k in ("joints", "clock"):
        assert in_common[k] <= in_common["step"]
        assert len(in_common[k]) >= len(in_common["step"]) - 5, k
    # Log times are receive times on the wall clock, in order within a topic, and at rate 2
    # the simulated time runs twice as fast as the log time.
    logs = [lt for lt, _, _ in decoded[f"{ns}/step"]]
    assert abs(time.time_ns() - logs[-1]) < 120 * 10**9
    assert logs == sorted(logs)
    slope = (stamp_ns(steps[-1].header) - stamp_ns(steps[0].header)) / (logs[-1] - logs[0])
    assert 1.5 < slope < 2.5, slope
    assert all(pt <= lt for lt, pt, _ in decoded[f"{ns}/step"])
    sim.kill()


def test_a_split_compressed_recording_reads_everywhere(liayn, tmp_path, ros_namespace):
    """`liayn record -d 1 --compression zstd --use-sim-time` of a running simulator: several
    files, each whole, read by rosbags, by mcap (file by file) and by `liayn bag info`, with
    the REP 2011 type hashes in metadata.yaml and in the channels."""
    bag = tmp_path / "split_bag"
    ns = ros_namespace
    topics = [f"{ns}/joint_states", f"{ns}/step", "/clock"]
    rec = liayn("record", "-o", str(bag), *topics, "-d", "1", "--compression", "zstd", "--use-sim-time",
                tag="record")
    assert rec.wait_for_stderr(f"into {bag}"), rec.stderr()
    sim = liayn("sim", "--env", "Hopper", "--policy", "random", "--steps", "2000", "--rate", "2",
                "--ros-args", "-r", f"__ns:={ns}", tag="sim")
    assert sim.wait(timeout=90) == 0, sim.stderr()
    time.sleep(0.5)
    rec.interrupt()
    assert rec.wait(timeout=30) == 0, rec.stderr()

    meta = load_metadata(bag)
    files = meta["relative_file_paths"]
    # 2000 steps of 8 ms: 16 s of simulated time in files of at most 1 s.
    assert len(files) >= 8 and files == [f"split_bag_{i}.mcap" for i in range(len(files))], files
    assert [f["path"] for f in meta["files"]] == files
    assert sum(f["message_count"] for f in meta["files"]) == meta["message_count"]
    hashes = {t["topic_metadata"]["type"]: t["topic_metadata"]["type_description_hash"]
              for t in meta["topics_with_message_count"]}
    standard = ("sensor_msgs/msg/JointState", "rosgraph_msgs/msg/Clock")
    assert {ty: hashes[ty] for ty in standard} == {ty: TYPESTORE.hash_rihs01(ty) for ty in standard}
    assert hashes["liayn_msgs/msg/EnvStep"].startswith("RIHS01_")

    info = run_liayn("bag", "info", str(bag))
    assert info.returncode == 0, info.stderr
    total, _ = info_counts(info.stdout)
    assert total == meta["message_count"]

    # Every file on its own, through mcap: zstd chunks, every channel, the type hash.
    per_file = 0
    for name in files:
        with (bag / name).open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            summary = reader.get_summary()
            assert {c.compression for c in summary.chunk_indexes} <= {"zstd"}
            assert {ch.topic for ch in summary.channels.values()} == set(topics)
            assert all(ch.metadata["topic_type_hash"].startswith("RIHS01_") for ch in summary.channels.values())
            per_file += sum(1 for _ in reader.iter_decoded_messages())
    assert per_file == total

    # rosbags reads the folder as one bag, in simulated time (--use-sim-time).
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        assert reader.message_count == total
        stamps = [ts for _, ts, _ in reader.messages()]
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] < 20 * 10**9
    sim.kill()


def test_killed_recorder_leaves_a_readable_bag(liayn, tmp_path, ros_namespace):
    bag = tmp_path / "killed"
    rec, sim = start_recording_of_sim(liayn, bag, ros_namespace, ("--rate", "1"))
    time.sleep(3.5)
    rec.kill()  # SIGKILL
    sim.kill()
    strict = run_liayn("bag", "info", str(bag))
    assert strict.returncode == 1 and "truncated" in strict.stderr, strict.stderr
    assert "panicked" not in strict.stderr
    lenient = run_liayn("bag", "info", "--recover", str(bag))
    assert lenient.returncode == 0, lenient.stderr
    total, topics = info_counts(lenient.stdout)
    # ~1 s per chunk of 125 steps/s on three topics; the open chunk is lost.
    assert total >= 300, lenient.stdout
    assert "Truncated:" in lenient.stdout
    # An independent streaming reader gets the same messages out of the complete chunks,
    # and decodes them from the stored schemas.
    (mcap_path,) = bag.glob("*.mcap")
    schemas, channels, seen = {}, {}, 0
    factory = DecoderFactory()
    with pytest.raises(Exception):  # noqa: B017, PT011 - the cut tail raises
        with mcap_path.open("rb") as f:
            for record in StreamReader(f).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    ch = channels[record.channel_id]
                    msg = factory.decoder_for("cdr", schemas[ch.schema_id])(record.data)
                    if ch.topic.endswith("/joint_states"):
                        assert list(msg.name) == HOPPER_JOINTS
                    seen += 1
    assert seen == total
    assert len(bag_tool_dump("--recover", "--no-data", bag)) == total

    # `liayn bag reindex` makes it whole for every reader, keeping every complete message.
    reindexed = run_liayn("bag", "reindex", str(bag))
    assert reindexed.returncode == 0, reindexed.stderr
    assert f"with {total} messages" in reindexed.stdout, reindexed.stdout
    assert (bag / f"{mcap_path.name}.truncated").is_file()
    assert_whole_for_every_reader(bag, total)
    again = run_liayn("bag", "reindex", str(bag))
    assert again.returncode == 0 and "nothing to do" in again.stdout, again.stdout


def assert_whole_for_every_reader(bag: Path, total: int) -> None:
    """The bag opens in liayn's strict reader, in mcap's indexed reader and in rosbags, each
    with `total` messages that decode from the bag's own schemas."""
    strict = run_liayn("bag", "info", str(bag))
    assert strict.returncode == 0, strict.stderr
    assert info_counts(strict.stdout)[0] == total
    (mcap_path,) = bag.glob("*.mcap")
    with mcap_path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary().statistics.message_count == total
        assert sum(1 for _ in reader.iter_decoded_messages()) == total
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        assert reader.message_count == total
        decoded = [reader.deserialize(raw, conn.msgtype) for conn, _, raw in reader.messages()]
        assert len(decoded) == total


def test_a_quiet_topic_is_safe_in_the_file_within_the_chunk_period(liayn, tmp_path, ros_namespace):
    # The simulator publishes 300 steps and stops. No later message closes the chunk that
    # holds the last of them, so the recorder's timer must: killed 2.5 s later, the bag
    # holds every message the recorder had received (its last progress line says how many).
    bag = tmp_path / "quiet"
    ns = ros_namespace
    topics = [f"{ns}/joint_states", f"{ns}/step", "/clock"]
    rec = liayn("record", "-o", str(bag), *topics, "--ros-args", "-p", "progress_period:=0.2", tag="record")
    assert rec.wait_for_stderr(f"into {bag}"), rec.stderr()
    sim = liayn("sim", "--env", "Hopper", "--policy", "random", "--rate", "1", "--steps", "300",
                "--ros-args", "-r", f"__ns:={ns}", tag="sim")
    assert sim.wait(timeout=60) == 0, sim.stderr()
    time.sleep(2.5)
    rec.kill()  # SIGKILL
    received = [int(n) for n in re.findall(r"(\d+) messages: ", rec.stderr())]
    assert received and received[-1] >= 600, rec.stderr()
    # the count had stopped growing: the recorder had everything the simulator sent
    assert received[-1] == received[-5], received[-8:]
    lenient = run_liayn("bag", "info", "--recover", str(bag))
    assert lenient.returncode == 0, lenient.stderr
    total, _topics = info_counts(lenient.stdout)
    assert total == received[-1], (total, received[-1])
    assert run_liayn("bag", "reindex", str(bag)).returncode == 0
    assert_whole_for_every_reader(bag, total)


# --- playing ------------------------------------------------------------------------------


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_play_a_rosbags_bag_to_cyclone(liayn, tmp_path, domain_id, ros_namespace, cyclone_loopback, rate):
    ns = ros_namespace
    topics = {
        "/chatter": ("std_msgs/msg/String",
                     qos_profile(QosReliability.RELIABLE, QosDurability.VOLATILE, 10)),
        "/joint_states": ("sensor_msgs/msg/JointState",
                          qos_profile(QosReliability.BEST_EFFORT, QosDurability.VOLATILE, 5)),
    }
    messages = [("/chatter", START_NS + k * 100_000_000, ros_string(f"hello {k}")) for k in range(10)]
    messages += [
        ("/joint_states", START_NS + 5_000_000 + k * 30_000_000, ros_joint_state(k, START_NS + k * 30_000_000))
        for k in range(30)
    ]
    messages.sort(key=lambda m: m[1])
    written = rosbags_bag(tmp_path / "from_rosbags", topics, messages)

    dds = Cyclone(domain_id)
    readers = {
        "chatter": dds.reader(f"{ns}/chatter", String, cyclone_qos(reliable=True)),
        "joints": dds.reader(f"{ns}/joint_states", JointState, cyclone_qos(reliable=False)),
    }
    # Offered best effort, so a reliable reader does not match: the recorded QoS is used.
    reliable_joints = dds.reader(f"{ns}/joint_states", JointState, cyclone_qos(reliable=True))
    player = liayn("play", str(tmp_path / "from_rosbags"), "--rate", str(rate),
                   "--remap", f"/chatter:={ns}/chatter", "-m", f"/joint_states:={ns}/joint_states",
                   "--wait-for-subscribers", tag="play")
    got = take_timed(readers, lambda g: len(g["chatter"]) >= 10 and len(g["joints"]) >= 30, 60, player)
    assert player.wait(timeout=30) == 0, player.stderr()
    assert "panicked" not in player.stderr()
    assert "summary: messages=40 loops=1 " in player.stdout(), player.stdout()
    assert [s for s in reliable_joints.take(N=100) if isinstance(s, IdlStruct)] == []

    sent = {"chatter": [d for tp, _, d in written if tp == "/chatter"],
            "joints": [d for tp, _, d in written if tp == "/joint_states"]}
    assert [s.data for _, s in got["chatter"]] == [f"hello {k}" for k in range(10)]
    for k, (_, js) in enumerate(got["joints"]):
        assert list(js.name) == ["a", "b"] and list(js.velocity) == [1.0, float(k)]
        assert stamp_ns(js.header) == START_NS + k * 30_000_000
    for key in sent:
        # Cyclone's own serialization of what it decoded is the bag's bytes.
        assert [s.serialize(use_version_2=False) for _, s in got[key]] == sent[key], key
    # The spacing of the log times, divided by the rate (loosely: a shared machine).
    for key, bag_span in (("chatter", 0.9), ("joints", 0.87)):
        arrivals = [a for a, _ in got[key]]
        span = arrivals[-1] - arrivals[0]
        assert 0.75 * bag_span / rate < span < 1.35 * bag_span / rate, (key, span)
        gaps = np.diff(arrivals)
        assert np.median(gaps) == pytest.approx(bag_span / (len(arrivals) - 1) / rate, rel=0.3)


def test_play_publishes_the_clock(liayn, tmp_path, domain_id, ros_namespace, cyclone_loopback):
    ns = ros_namespace
    topics = {"/chatter": ("std_msgs/msg/String",
                           qos_profile(QosReliability.RELIABLE, QosDurability.VOLATILE, 10))}
    rosbags_bag(tmp_path / "two", topics, [("/chatter", START_NS, ros_string("first")),
                                           ("/chatter", START_NS + 2 * 10**9, ros_string("last"))])
    dds = Cyclone(domain_id)
    readers = {
        "clock": dds.reader("/clock", Clock, cyclone_qos(reliable=False, depth=1000)),
        "chatter": dds.reader(f"{ns}/chatter", String, cyclone_qos(reliable=True)),
    }
    player = liayn("play", str(tmp_path / "two"), "--clock", "40", "--rate", "2",
                   "--remap", f"/chatter:={ns}/chatter", "--wait-for-subscribers", tag="play")
    got = take_timed(readers, lambda g: len(g["chatter"]) >= 2, 60, player)
    assert player.wait(timeout=30) == 0, player.stderr()
    got["clock"] += [(time.monotonic(), s) for s in readers["clock"].take(N=1000) if isinstance(s, IdlStruct)]
    ticks = [(a, stamp_ns(c.clock)) for a, c in got["clock"]]
    # 2 s of bag time at rate 2 is 1 s of playback: about 40 ticks.
    assert 25 <= len(ticks) <= 60, len(ticks)
    values = [v for _, v in ticks]
    assert values == sorted(values)
    assert START_NS <= values[0] and values[-1] <= START_NS + 2 * 10**9
    (a0, v0), (a1, v1) = ticks[0], ticks[-1]
    assert 1.5 < (v1 - v0) / 1e9 / (a1 - a0) < 2.6, "bag time runs at the rate"
    assert int(re.search(r"clock_ticks=(\d+)", player.stdout()).group(1)) >= len(ticks)


def test_play_offers_transient_local_again(liayn, tmp_path, domain_id, ros_namespace, cyclone_loopback):
    ns = ros_namespace
    topics = {"/latched": ("std_msgs/msg/String",
                           qos_profile(QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 100))}
    rosbags_bag(tmp_path / "latched", topics,
                [("/latched", START_NS + k * 100_000_000, ros_string(f"latched {k}")) for k in range(30)])
    dds = Cyclone(domain_id)
    player = liayn("play", str(tmp_path / "latched"), "--remap", f"/latched:={ns}/latched", tag="play")
    assert player.wait_for_stderr("playing "), player.stderr()
    time.sleep(1.2)
    # Joining a third of the way through: a transient-local reader gets the history too,
    # a volatile one only what comes after it joined.
    readers = {
        "latched": dds.reader(f"{ns}/latched", String, cyclone_qos(reliable=True, transient_local=True)),
        "volatile": dds.reader(f"{ns}/latched", String, cyclone_qos(reliable=True)),
    }
    got = take_timed(readers, lambda g: len(g["latched"]) >= 30, 60, player)
    assert player.wait(timeout=30) == 0, player.stderr()
    got["volatile"] += [(0, s) for s in readers["volatile"].take(N=100) if isinstance(s, IdlStruct)]
    assert [s.data for _, s in got["latched"]] == [f"latched {k}" for k in range(30)]
    first_volatile = int(got["volatile"][0][1].data.split()[1])
    assert first_volatile >= 5, first_volatile


def test_bad_bags_fail_clearly(tmp_path):
    good = tmp_path / "good"
    topics = {"/chatter": ("std_msgs/msg/String",
                           qos_profile(QosReliability.RELIABLE, QosDurability.VOLATILE, 10))}
    rosbags_bag(good, topics, [("/chatter", START_NS + k * 10**6, ros_string("x" * 2000)) for k in range(2000)])
    (mcap_path,) = good.glob("*.mcap")
    data = mcap_path.read_bytes()
    cases = {
        "truncated.mcap": (data[: len(data) // 2], "truncated"),
        "empty.mcap": (b"", "empty"),
        "garbage.mcap": (os.urandom(4096), "not an MCAP file"),
        "text.mcap": (b"hello, this is not a bag\n", "not an MCAP file"),
    }
    paths = []
    for name, (content, needle) in cases.items():
        path = tmp_path / name
        path.write_bytes(content)
        paths.append((path, needle))
    (tmp_path / "empty_dir").mkdir()
    paths += [(tmp_path / "empty_dir", "no metadata.yaml"), (tmp_path / "missing", "no such file")]
    for path, needle in paths:
        for args in (("play", str(path)), ("bag", "info", str(path))):
            res = run_liayn(*args)
            assert res.returncode == 1, (args, res.returncode, res.stderr)
            assert res.stderr.startswith("liayn: error: ") and needle in res.stderr, (args, res.stderr)
            assert "panicked" not in res.stderr
    res = run_liayn("play", str(good), "--topics", "/nope")
    assert res.returncode == 1 and "no topic /nope" in res.stderr, res.stderr
    # A message that is not CDR: the player stops at it and says which it is.
    bad = tmp_path / "not_cdr"
    writer = RosbagsWriter(bad, version=9, storage_plugin=StoragePlugin.MCAP)
    with writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=TYPESTORE)
        writer.write(conn, START_NS, b"\x00\x03\x00\x00\x01\x00")
    res = run_liayn("play", str(bad))
    assert res.returncode == 1 and "message 0 (topic /chatter" in res.stderr, res.stderr
    assert "panicked" not in res.stderr


def test_a_shipped_bag_is_in_simulated_time_and_plays_for_it(liayn, tmp_path):
    """`liayn demos` records with use_sim_time: the Hopper bag's log times are the
    simulator's /clock (16 episodes of 1001 steps at 8 ms: 128.1 s), and `liayn play` takes
    that long divided by the rate (16 here, 8 s; README: rate 1 measured)."""
    meta = (ROOT / "bags/hopper_expert/metadata.yaml").read_text()
    duration_s = int(re.search(r"duration:\s*\n\s*nanoseconds: (\d+)", meta).group(1)) * 1e-9
    assert abs(duration_s - 16 * 1001 * 0.008) < 0.1, duration_s
    with open(next((ROOT / "bags/hopper_expert").glob("*.mcap")), "rb") as f:
        steps = [m.log_time for _s, c, m in make_reader(f).iter_messages(topics=["/w0/step"])]
    gaps = np.diff(np.array(steps, dtype=np.int64))
    assert (gaps >= 0).all() and np.median(gaps) == 8_000_000, np.unique(gaps)[:10]
    player = liayn("play", str(ROOT / "bags/hopper_expert"), "--rate", "16", tag="play")
    assert player.wait(timeout=60) == 0, player.stderr()
    played = float(re.search(r"played \d+ messages in ([0-9.]+) s", player.stderr()).group(1))
    assert abs(played - duration_s / 16) / (duration_s / 16) < 0.05, played
