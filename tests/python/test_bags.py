"""liayn_bag against independent rosbag2/MCAP implementations.

Our bags are read by the Python `mcap` reader with `mcap-ros2-support` (which decodes each
message from the ros2msg schema text we wrote, so schema and CDR are both checked) and by
`rosbags` (folder through metadata.yaml, and the bare .mcap); a bag written by rosbags' own
rosbag2 writer is read by `liayn-bag-tool`. Bad inputs must fail with a clear message and a
non-zero exit, never a panic.

Run after `cargo build --release --workspace --bins` (the tool is looked up in
`$CARGO_TARGET_DIR` or `target/`, `release` profile).
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import subprocess
from io import StringIO
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader
from mcap.writer import Writer as McapWriter
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin
from rosbags.rosbag2 import Writer as RosbagsWriter
from rosbags.typesys import Stores, get_typestore
from ruamel.yaml import YAML

REPO = Path(__file__).resolve().parents[2]
TOOL = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target")) / "release" / "liayn-bag-tool"

# What `write-sample` writes (see nodes/liayn_bag/src/bin/liayn_bag_tool.rs).
START_NS = 1_717_171_717_000_000_000
SECONDS = 3.0
STEPS = 300
JOINTS = ["bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot"]
COUNTS = {"/joint_states": STEPS, "/clock": STEPS, "/chatter": STEPS // 50}
TYPES = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/chatter": "std_msgs/msg/String",
}

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def run_tool(*args: str | Path) -> subprocess.CompletedProcess[str]:
    if not TOOL.exists():
        pytest.fail(f"{TOOL} not found: run `cargo build --release --workspace --bins` first")
    return subprocess.run(
        [str(TOOL), *map(str, args)], capture_output=True, text=True, timeout=120, check=False
    )


def ok(*args: str | Path) -> str:
    res = run_tool(*args)
    assert res.returncode == 0, f"{args}: exit {res.returncode}\n{res.stderr}"
    assert "panicked" not in res.stderr
    return res.stdout


def refused(*args: str | Path) -> str:
    """Runs the tool on bad input: it must exit 1 (not crash) with an error on stderr."""
    res = run_tool(*args)
    assert res.returncode == 1, f"{args}: exit {res.returncode}\n{res.stdout}\n{res.stderr}"
    assert "panicked" not in res.stderr, res.stderr
    assert res.stderr.startswith("error: "), res.stderr
    return res.stderr


def dump(*args: str | Path) -> list[dict]:
    return [json.loads(line) for line in ok("dump", *args).splitlines()]


def load_yaml(path: Path) -> dict:
    return YAML(typ="safe").load(path.read_text())["rosbag2_bagfile_information"]


def info_counts(text: str) -> tuple[int, dict[str, int]]:
    total = int(re.search(r"^Messages:\s+(\d+)$", text, re.M).group(1))
    topics = {
        m.group(1): int(m.group(2))
        for m in re.finditer(r"Topic: (\S+) \| Type: \S+ \| Count: (\d+) \|", text)
    }
    return total, topics


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("bags") / "sample"
    out = ok("write-sample", bag, "--seconds", str(SECONDS))
    assert "wrote 606 messages" in out
    return bag


def mcap_of(bag: Path) -> Path:
    (only,) = bag.glob("*.mcap")
    return only


def check_decoded(topic: str, log_time: int, msg) -> None:
    """Checks a decoded message against the formulas write-sample uses."""
    if topic == "/clock":
        stamp = msg.clock.sec * 10**9 + msg.clock.nanosec
        assert log_time == stamp + 50_000
        assert (stamp - START_NS) % 10_000_000 == 0
    elif topic == "/joint_states":
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert log_time == stamp + 300_000
        assert msg.header.frame_id == "base_link"
        assert list(msg.name) == JOINTS
        step = (stamp - START_NS) // 10_000_000
        phase = step * 0.01 * 2 * math.pi
        for j in range(6):
            assert msg.position[j] == pytest.approx(0.4 * math.sin(phase + j), abs=1e-12)
            assert msg.velocity[j] == pytest.approx(0.8 * math.pi * math.cos(phase + j), abs=1e-12)
            assert msg.effort[j] == pytest.approx(10 * math.sin(phase + 0.5 * j), abs=1e-12)
    elif topic == "/chatter":
        step = (log_time - 400_000 - START_NS) // 10_000_000
        assert msg.data == f"episode 0 step {step}"
    else:
        raise AssertionError(f"unexpected topic {topic}")


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_python_mcap_decodes_every_message(tmp_path: Path, compression: str) -> None:
    bag = tmp_path / "b"
    ok("write-sample", bag, "--compression", compression)
    with mcap_of(bag).open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 606
        assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 1
        assert {c.compression for c in summary.chunk_indexes} == {
            "" if compression == "none" else compression
        }
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            t: "ros2msg" for t in TYPES.values()
        }
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert summary.schemas[ch.schema_id].name == TYPES[ch.topic]
            qos = YAML(typ="safe").load(ch.metadata["offered_qos_profiles"])
            assert qos[0]["history"] == "keep_last"
            assert qos[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
            assert ch.metadata["topic_type_hash"] == TYPESTORE.hash_rihs01(TYPES[ch.topic])
        counts = dict.fromkeys(COUNTS, 0)
        last = 0
        for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert message.log_time >= last, "file order is log-time order"
            last = message.log_time
            counts[channel.topic] += 1
            check_decoded(channel.topic, message.log_time, decoded)
        assert counts == COUNTS
        (meta,) = list(reader.iter_metadata())
        assert meta.name == "rosbag2"
        embedded = YAML(typ="safe").load(meta.metadata["serialized_metadata"])
        assert embedded["message_count"] == 606


def test_rosbags_reads_folder_and_bare_mcap(sample: Path) -> None:
    meta = load_yaml(sample / "metadata.yaml")
    assert meta["version"] == 9
    assert meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == [mcap_of(sample).name]
    expected = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert expected == COUNTS
    assert meta["message_count"] == sum(COUNTS.values())

    with Reader(sample) as reader:
        assert reader.message_count == meta["message_count"]
        assert reader.ros_distro == "jazzy"
        assert reader.duration == meta["duration"]["nanoseconds"] + 1
        for conn in reader.connections:
            assert conn.msgcount == expected[conn.topic]
            assert conn.msgtype == TYPES[conn.topic]
            # the type hashes we record are the ones rosbags computes
            assert conn.digest == TYPESTORE.hash_rihs01(conn.msgtype)
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in reader.connections}
        assert qos["/clock"].depth == 1 and qos["/clock"].reliability.name == "BEST_EFFORT"
        assert qos["/chatter"].reliability.name == "RELIABLE"

    with Reader(mcap_of(sample)) as reader:
        assert reader.message_count == meta["message_count"]
        assert {c.topic: c.msgcount for c in reader.connections} == expected

    # AnyReader builds its types from the schemas in the file (not from a typestore), so
    # this also checks our ros2msg text parses.
    for path in (sample, mcap_of(sample)):
        with AnyReader([path]) as reader:
            counts = dict.fromkeys(COUNTS, 0)
            for conn, timestamp, raw in reader.messages():
                check_decoded(conn.topic, timestamp, reader.deserialize(raw, conn.msgtype))
                counts[conn.topic] += 1
            assert counts == COUNTS


def test_tool_info_and_dump_of_our_bag(sample: Path) -> None:
    text = ok("info", sample)
    total, topics = info_counts(text)
    assert total == 606 and topics == COUNTS
    assert "Storage id:        mcap" in text
    assert "Duration:          2.990250000s" in text
    rows = dump(sample)
    assert len(rows) == 606
    assert [r["log_time"] for r in rows] == sorted(r["log_time"] for r in rows)
    # the bytes are what the Python mcap reader sees
    with mcap_of(sample).open("rb") as f:
        raw = [(c.topic, m.log_time, m.data.hex()) for _s, c, m in make_reader(f).iter_messages()]
    assert [(r["topic"], r["log_time"], r["data"]) for r in rows] == raw
    only = dump(sample, "--topic", "/chatter", "--no-data")
    assert len(only) == 6 and all("data" not in r and r["type"] == TYPES["/chatter"] for r in only)


def rosbags_bag(path: Path, compressed: bool) -> list[tuple[str, int, bytes]]:
    """Writes a bag with rosbags' own rosbag2 writer; returns what it wrote."""
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    JointState = TYPESTORE.types["sensor_msgs/msg/JointState"]
    Clock = TYPESTORE.types["rosgraph_msgs/msg/Clock"]
    String = TYPESTORE.types["std_msgs/msg/String"]
    writer = RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    written = []
    with writer:
        conns = {
            topic: writer.add_connection(topic, msgtype, typestore=TYPESTORE)
            for topic, msgtype in TYPES.items()
        }
        for k in range(120):
            t = START_NS + k * 20_000_000
            stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
            msgs = [("/clock", Clock(clock=stamp))]
            msgs.append(
                (
                    "/joint_states",
                    JointState(
                        header=Header(stamp=stamp, frame_id="world"),
                        name=["a", "b"],
                        position=np.array([k * 0.5, -k * 0.25]),
                        velocity=np.array([1.0, 2.0]),
                        effort=np.array([], dtype=np.float64),
                    ),
                )
            )
            if k % 40 == 0:
                msgs.append(("/chatter", String(data=f"rosbags {k}")))
            for i, (topic, msg) in enumerate(msgs):
                data = bytes(TYPESTORE.serialize_cdr(msg, TYPES[topic]))
                writer.write(conns[topic], t + i, data)
                written.append((topic, t + i, data))
    return written


@pytest.mark.parametrize("compressed", [False, True])
def test_tool_reads_bag_written_by_rosbags(tmp_path: Path, compressed: bool) -> None:
    bag = tmp_path / "from_rosbags"
    written = rosbags_bag(bag, compressed)
    expected = {t: sum(1 for w in written if w[0] == t) for t in TYPES}
    for path in (bag, mcap_of(bag)):
        total, topics = info_counts(ok("info", path))
        assert total == len(written) == 243
        assert topics == expected
        rows = dump(path)
        assert [(r["topic"], r["log_time"], bytes.fromhex(r["data"])) for r in rows] == written
        assert {r["topic"]: r["type"] for r in rows} == TYPES


def test_killed_writer_leaves_complete_chunks(tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    res = run_tool("write-sample", bag, "--abort-after", "400")
    assert res.returncode < 0, "the tool aborts itself, as a kill would"
    err = refused("info", bag)
    assert "truncated" in err and "killed_0.mcap" in err and "recover" in err
    text = ok("info", "--recover", bag)
    total, topics = info_counts(text)
    assert 0 < total < 400
    assert "Truncated:" in text
    # metadata.yaml, rewritten after every chunk, counts exactly the complete chunks
    assert load_yaml(bag / "metadata.yaml")["message_count"] == total
    assert len(dump("--recover", "--no-data", bag)) == total
    # an independent streaming reader gets the same messages out of the same chunks
    seen = 0
    with pytest.raises(Exception):  # noqa: B017, PT011 - any error at the cut tail will do
        with mcap_of(bag).open("rb") as f:
            for record in StreamReader(f).records:
                seen += isinstance(record, Message)
    assert seen == total


def test_truncated_files(sample: Path, tmp_path: Path) -> None:
    full = mcap_of(sample).read_bytes()
    reference = [(r["topic"], r["log_time"], r["data"]) for r in dump(sample)]
    # where the chunks end, from an independent reader
    with mcap_of(sample).open("rb") as f:
        chunk_count = sum(isinstance(r, Chunk) for r in StreamReader(f, emit_chunks=True).records)
    assert chunk_count > 3
    header_end = 8 + 9 + int.from_bytes(full[9:17], "little")
    last = 0
    cuts = [5, header_end - 1, header_end, len(full) // 10, len(full) // 3, len(full) // 2]
    for cut in [*cuts, len(full) - 300, len(full) - 10]:
        path = tmp_path / f"cut_{cut}.mcap"
        path.write_bytes(full[:cut])
        err = refused("info", path)
        assert "truncated" in err and path.name in err, err
        refused("dump", path)
        res = run_tool("info", "--recover", path)
        assert "panicked" not in res.stderr
        if cut < header_end:
            assert res.returncode == 1 and "no complete chunk" in res.stderr, res.stderr
            continue
        assert res.returncode == 0, res.stderr
        assert "Truncated:" in res.stdout
        total, _ = info_counts(res.stdout)
        rows = [(r["topic"], r["log_time"], r["data"]) for r in dump("--recover", path)]
        assert len(rows) == total >= last
        assert rows == reference[: len(rows)], "the complete chunks are a prefix of the bag"
        last = total
    assert last == len(reference), "a cut inside the summary loses no message"


def foreign_mcap(path: Path, schema_encoding: str, profile: str = "ros2") -> None:
    with path.open("wb") as f:
        w = McapWriter(f)
        w.start(profile=profile, library="test")
        sid = w.register_schema(name="pkg/msg/Thing", encoding=schema_encoding, data=b"syntax = 'proto3';")
        cid = w.register_channel(topic="/thing", message_encoding="cdr", schema_id=sid)
        w.add_message(channel_id=cid, log_time=START_NS, data=b"\x00\x01\x00\x00", publish_time=START_NS)
        w.finish()


def test_bad_inputs_fail_clearly(sample: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert "empty" in refused("info", empty)

    empty_dir = tmp_path / "empty_dir"
    empty_dir.mkdir()
    assert "no metadata.yaml" in refused("info", empty_dir)
    assert "no metadata.yaml" in refused("info", "--recover", empty_dir)

    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(os.urandom(4096))
    assert "not an MCAP file" in refused("info", garbage)
    text = tmp_path / "notes.txt"
    text.write_text("hello, this is text\n")
    assert '"hello, t"' in refused("dump", text)

    proto = tmp_path / "proto.mcap"
    foreign_mcap(proto, "protobuf")
    err = refused("info", proto)
    assert '"protobuf"' in err and "/thing" in err
    assert '"protobuf"' in refused("dump", "--recover", proto)
    ros1 = tmp_path / "ros1.mcap"
    foreign_mcap(ros1, "ros1msg", profile="ros1")
    assert 'profile is "ros1"' in refused("info", ros1)

    assert "no such file" in refused("info", tmp_path / "missing")

    # metadata.yaml that disagrees with the data, or lists a file that is gone
    bag = tmp_path / "edited"
    shutil.copytree(sample, bag)
    meta_path = bag / "metadata.yaml"
    original = meta_path.read_text()
    meta_path.write_text(original.replace("message_count: 606", "message_count: 600", 1))
    assert "disagrees" in refused("info", bag)
    assert "Warning:" in ok("info", "--recover", bag)
    meta_path.write_text(original.replace("sample_0.mcap", "other_0.mcap"))
    assert "other_0.mcap" in refused("info", bag)
    meta_path.write_text("rosbag2_bagfile_information: [not, a, map]\n")
    assert "invalid rosbag2 metadata" in refused("info", bag)

    assert "no topic /nope" in refused("dump", sample, "--topic", "/nope")


def test_metadata_yaml_reads_back_in_ruamel(sample: Path) -> None:
    """The version-9 layout: QoS as a sequence of maps, policies by name."""
    meta = load_yaml(sample / "metadata.yaml")
    (clock,) = [t for t in meta["topics_with_message_count"] if t["topic_metadata"]["name"] == "/clock"]
    qos = clock["topic_metadata"]["offered_qos_profiles"]
    assert isinstance(qos, list)
    assert qos[0]["history"] == "keep_last" and qos[0]["reliability"] == "best_effort"
    assert meta["files"][0]["message_count"] == 606
    assert meta["files"][0]["path"] == mcap_of(sample).name
    assert meta["starting_time"]["nanoseconds_since_epoch"] == START_NS + 50_000
    out = StringIO()
    YAML(typ="safe").dump(meta, out)  # plain data, nothing tagged
    assert "!!" not in out.getvalue()
