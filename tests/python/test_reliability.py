"""Failure paths that must cost seconds, not a run: a reader killed outright, and DDS
ports that only this host can reach (docs/reliability.md lists every fault tried).

The network-namespace test makes its own second host: a namespace joined to this one by a
veth link (`ip netns`, root only, removed afterwards), with a Cyclone DDS participant in it.

Run after `cargo build --release --workspace --bins`.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import ROOT, Node

HERE = Path(__file__).resolve().parent


def step_log_times(bag: Path, topic: str) -> list[tuple[int, int, int, bool]]:
    """(log time, episode, step, episode ended) of every message on `topic`, in order."""
    (mcap_path,) = bag.glob("*.mcap")
    out = []
    with mcap_path.open("rb") as f:
        for _s, channel, message, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(topics=[topic]):
            out.append((message.log_time, msg.episode, msg.step, msg.terminated or msg.truncated))
    return out


def test_a_killed_reader_does_not_stall_the_simulator(liayn, tmp_path, ros_namespace):
    # Two recorders on the simulator's reliable /step stream; one is killed with SIGKILL
    # mid-run. The live one sees the stream go on within 2 s (before the fix, the writer
    # waited ~47 s, the dead participant's lease) and misses nothing.
    topic = f"{ros_namespace}/step"
    dead_bag, live_bag = tmp_path / "dead", tmp_path / "live"
    dead = liayn("record", "-o", str(dead_bag), topic, tag="dead")
    live = liayn("record", "-o", str(live_bag), topic, tag="live")
    for rec, bag in ((dead, dead_bag), (live, live_bag)):
        assert rec.wait_for_stderr(f"into {bag}"), rec.stderr()
    # As fast as it goes (thousands of steps a second): the dead reader's share of the send
    # window fills within milliseconds of the kill.
    sim = liayn("sim", "--env", "Hopper", "--policy", "random", "--steps", "40000",
                "--ros-args", "-r", f"__ns:={ros_namespace}", tag="sim")
    for rec in (dead, live):
        assert rec.wait_for_stderr(f"recording {topic} ("), rec.stderr() + sim.stderr()
    time.sleep(1.0)
    killed_at = time.time_ns()
    dead.kill()  # SIGKILL
    assert sim.wait(timeout=120) == 0, sim.stderr()
    live.interrupt()
    assert live.wait(timeout=30) == 0, live.stderr()

    steps = step_log_times(live_bag, topic)
    after = [lt for lt, *_ in steps if lt > killed_at]
    assert len(after) > 5000, len(after)  # the run went on well past the kill
    gaps = [(b[0] - a[0]) / 1e9 for a, b in zip(steps, steps[1:])]
    worst = max(gaps)
    assert worst < 2.0, f"the simulator stalled {worst:.2f} s after its reader was killed"
    # nothing lost for the live reader: consecutive transitions throughout
    for (_, e0, s0, end0), (_, e1, s1, _) in zip(steps, steps[1:]):
        assert (e1, s1) == ((e0 + 1, 0) if end0 else (e0, s0 + 1)), (e0, s0, e1, s1)
    # the simulator says which reader it stopped waiting for
    assert "has acknowledged nothing for 1s: it no longer holds back this writer" in sim.stderr()
    assert "panicked" not in sim.stderr()


def test_nodes_stopped_and_continued_go_on(liayn, tmp_path, ros_namespace):
    # SIGSTOP then SIGCONT (Ctrl-Z and fg, a debugger, a laptop's suspend): on Linux the
    # DDS threads' poll() returns EINTR after the stop even without signal handlers
    # (signal(7)). RustDDS took that for a failure and ended its event loops: the node
    # lived on, deaf and mute (a composed training graph stopped for 10 s never trained
    # again). Both ends of a reliable stream are stopped here, then continued.
    topic = f"{ros_namespace}/step"
    bag = tmp_path / "bag"
    rec = liayn("record", "-o", str(bag), topic, tag="rec")
    assert rec.wait_for_stderr(f"into {bag}"), rec.stderr()
    sim = liayn("sim", "--env", "Hopper", "--policy", "random", "--rate", "1", "--steps", "750",
                "--ros-args", "-r", f"__ns:={ros_namespace}", tag="sim")
    assert rec.wait_for_stderr(f"recording {topic} ("), rec.stderr() + sim.stderr()
    time.sleep(1.0)
    for node in (sim, rec):
        node.proc.send_signal(signal.SIGSTOP)
    time.sleep(1.0)
    for node in (sim, rec):
        node.proc.send_signal(signal.SIGCONT)
    continued_at = time.time_ns()
    assert sim.wait(timeout=60) == 0, sim.stderr()
    rec.interrupt()
    assert rec.wait(timeout=30) == 0, rec.stderr()
    after = [lt for lt, *_ in step_log_times(bag, topic) if lt > continued_at]
    assert len(after) > 300, f"{len(after)} steps recorded after SIGCONT"  # of ~500 left (8 ms each)
    for node in (sim, rec):
        assert "poll failed" not in node.stderr() and "Failed in waiting of poll" not in node.stderr(), node.stderr()


# --- ports that only this host reaches ---------------------------------------------------


def _ip(*args: str, netns: str | None = None) -> None:
    cmd = ["ip", *args] if netns is None else ["ip", "netns", "exec", netns, "ip", *args]
    subprocess.run(cmd, check=True, capture_output=True, text=True)


@pytest.fixture
def second_host():
    """A network namespace on a veth link to this one: (namespace, our address, its address)."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("needs root and iproute2 to make a network namespace")
    k = os.getpid() % 200 + 20
    ns, host_if, peer_if = f"liayn-t{k}", f"lyh{k}", f"lyn{k}"
    host_ip, peer_ip = f"10.231.{k}.1", f"10.231.{k}.2"
    subprocess.run(["ip", "netns", "del", ns], capture_output=True)
    subprocess.run(["ip", "link", "del", host_if], capture_output=True)
    try:
        _ip("netns", "add", ns)
        _ip("link", "add", host_if, "type", "veth", "peer", "name", peer_if)
        _ip("link", "set", peer_if, "netns", ns)
        _ip("addr", "add", f"{host_ip}/24", "dev", host_if)
        _ip("link", "set", host_if, "up")
        _ip("addr", "add", f"{peer_ip}/24", "dev", peer_if, netns=ns)
        _ip("link", "set", peer_if, "up", netns=ns)
        _ip("link", "set", "lo", "up", netns=ns)
        yield ns, host_ip, peer_ip
    finally:
        subprocess.run(["ip", "link", "del", host_if], capture_output=True)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)


# Run inside the second namespace: a Cyclone participant whose only peer is this host's
# address on the link, reading the simulator's joint_states; then plain datagrams to the
# node's two well-known unicast ports, to see whether a socket takes them.
PROBE = textwrap.dedent(
    """
    import json, os, socket, sys, time
    domain, host_ip, peer_ip, topic, seconds = sys.argv[1:6]
    os.environ["CYCLONEDDS_URI"] = f'''<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any">
      <General><Interfaces><NetworkInterface address="{peer_ip}"/></Interfaces>
      <AllowMulticast>false</AllowMulticast></General>
      <Discovery><ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers><Peer address="{host_ip}"/></Peers></Discovery></Domain></CycloneDDS>'''
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from ros_idl import JointState
    dp = DomainParticipant(int(domain))
    reader = DataReader(dp, Topic(dp, "rt" + topic, JointState))
    got, deadline = 0, time.monotonic() + float(seconds)
    while time.monotonic() < deadline and got < 20:
        got += len(reader.take(N=100))
        time.sleep(0.02)
    ports = {}
    base = 7400 + 250 * int(domain)
    for port in (base + 10, base + 11):  # participant 0: discovery and user unicast
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.connect((host_ip, port))
        s.settimeout(1.0)
        outcome = "no answer"
        try:
            for _ in range(3):
                s.send(b"RTPS\\x02\\x04\\x01\\x0f" + bytes(12))
                time.sleep(0.1)
            s.recv(100)
        except ConnectionRefusedError:
            outcome = "refused"
        except socket.timeout:
            pass
        ports[port] = outcome
    print(json.dumps({"samples": got, "ports": ports}))
    """
)


def probe_from(ns: str, host_ip: str, peer_ip: str, domain: int, topic: str, seconds: float) -> dict:
    res = subprocess.run(
        ["ip", "netns", "exec", ns, sys.executable, "-c", PROBE,
         str(domain), host_ip, peer_ip, topic, str(seconds)],
        capture_output=True, text=True, timeout=seconds + 60, cwd=HERE,
    )
    assert res.returncode == 0, res.stderr
    return json.loads(res.stdout.strip().splitlines()[-1])


def listening_addresses(pid: int) -> set[str]:
    """The local addresses of `pid`'s UDP sockets, as `ss` shows them."""
    out = subprocess.run(["ss", "-H", "-uanp"], capture_output=True, text=True, check=True).stdout
    return {line.split()[3] for line in out.splitlines() if f"pid={pid}," in line}


@pytest.mark.parametrize("subnet", [False, True], ids=["default", "subnet"])
def test_loopback_ports_refuse_other_hosts(second_host, tmp_path, ros_namespace, domain_id, subnet):
    ns, host_ip, peer_ip = second_host
    env_extra = ("env", "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET") if subnet else ()
    sim = Node(["sim", "--env", "Hopper", "--policy", "random", "--rate", "1",
                "--ros-args", "-r", f"__ns:={ros_namespace}"],
               domain_id, tmp_path, "sim", prefix=env_extra)
    try:
        time.sleep(1.5)
        assert sim.proc.poll() is None, sim.stderr()
        base = 7400 + 250 * domain_id
        addresses = listening_addresses(sim.proc.pid)
        wanted = {a for a in addresses if a.endswith((f":{base + 10}", f":{base + 11}"))}
        assert len(wanted) == 2, (addresses, sim.stderr())
        result = probe_from(ns, host_ip, peer_ip, domain_id, f"{ros_namespace}/joint_states",
                            seconds=8.0 if subnet else 4.0)
    finally:
        sim.kill()
    if subnet:
        # Every interface: a peer on the link discovers the node and gets its data.
        assert all(a.startswith("0.0.0.0:") for a in wanted), wanted
        assert "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET" in sim.stderr()
        assert result["samples"] >= 20, result
        assert set(result["ports"].values()) == {"no answer"}, result
    else:
        # Loopback: the listeners are bound to 127.0.0.1, so the kernel refuses a datagram
        # from the link at both well-known ports, and the peer there never sees the node.
        assert all(a.startswith("127.0.0.1:") for a in wanted), wanted
        assert result["ports"] == {str(base + 10): "refused", str(base + 11): "refused"}, result
        assert result["samples"] == 0, result


# --- files ------------------------------------------------------------------------------


@pytest.fixture
def unwritable(tmp_path):
    """A folder nobody may write into, root included (the immutable attribute)."""
    if os.geteuid() != 0 or shutil.which("chattr") is None:
        pytest.skip("needs root and chattr")
    folder = tmp_path / "locked"
    (folder / "existing").mkdir(parents=True)
    for f in (folder / "existing", folder):
        if subprocess.run(["chattr", "+i", str(f)], capture_output=True).returncode != 0:
            pytest.skip("this file system has no immutable attribute")
    yield folder
    for f in (folder, folder / "existing"):
        subprocess.run(["chattr", "-i", str(f)], capture_output=True)


def test_io_errors_name_the_path_once(unwritable, tmp_path):
    from conftest import run_liayn

    params = ["--ros-args", "--params-file", "params/sam_wgangp_idp.yaml", "-p", "total_env_steps:=200"]
    run = unwritable / "run"
    cases = [
        (["graph", "--in-process", "--workers", "1", "--run-dir", str(run), *params],
         f"{run}: cannot create the run directory: Operation not permitted"),
        (["train", "--run-dir", str(run), *params], f"{run}: Operation not permitted"),
        (["export-policy", "experts/InvertedDoublePendulum", "-o", str(unwritable / "existing")],
         f"{unwritable / 'existing' / 'policy.safetensors'}: Operation not permitted"),
    ]
    for args, says in cases:
        out = run_liayn(*args, timeout=120)
        assert out.returncode == 1, out.stderr
        assert says in out.stderr, out.stderr
        (last,) = [line for line in out.stderr.splitlines() if line.startswith("liayn: error:")]
        assert last.count("os error 1") == 1, last  # said once, not twice
        assert ".tmp" not in last and "checkpoint" not in last, last


# --- names ------------------------------------------------------------------------------


def test_two_nodes_of_one_name_are_warned_of_and_refuse_each_others_actions(liayn, ros_namespace):
    # Two lock-step simulators of one name and namespace, one agent answering every step it
    # sees. Each simulator names the other on the graph, and refuses the answers meant for
    # the other (steps it has not published) instead of counting them stale.
    sims = [
        # Seeds of their own: their episodes end at different steps, so an answer to one
        # simulator's step can name a step the other has not reached.
        liayn("sim", "--env", "Hopper", "--steps", "400", "--seed", str(k + 1),
              "--ros-args", "-r", f"__ns:={ros_namespace}", tag=f"sim{k}")
        for k in range(2)
    ]
    agent = liayn("random-agent", "--env", "Hopper", "--ros-args", "-r", f"__ns:={ros_namespace}", tag="agent")
    for sim in sims:
        assert sim.wait(timeout=120) == 0, sim.stderr()
    agent.kill()
    for sim in sims:
        assert f"another node named {ros_namespace}/sim is on the graph" in sim.stderr(), sim.stderr()
    foreign = [int(re.search(r"foreign_actions=(\d+)", sim.stdout()).group(1)) for sim in sims]
    assert sum(foreign) > 0, [sim.stdout() for sim in sims]
    assert any("a step this simulator has not published" in sim.stderr() for sim in sims)
