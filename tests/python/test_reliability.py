"""Failure paths that must cost seconds, not a run: a reader killed outright, launchers
(graph.sh, worker.sh) that end what they started when a node dies, and DDS ports that only
this host can reach (docs/reliability.md lists every fault tried).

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
    """(log time, episode, step, episode ended) of every message on `topic`, in the order the
    recorder took them. That is the stream's order; the log time is when a sample arrived,
    so a sample lost once and repaired carries a later log time than the ones after it."""
    (mcap_path,) = bag.glob("*.mcap")
    out = []
    with mcap_path.open("rb") as f:
        for _s, channel, message, msg in make_reader(
            f, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages(topics=[topic], log_time_order=False):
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
    arrivals = sorted(lt for lt, *_ in steps)
    gaps = [(b - a) / 1e9 for a, b in zip(arrivals, arrivals[1:])]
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
        # A run directory that exists and is immutable (issue 38, point 8: no path was named).
        (["graph", "--in-process", "--workers", "1", "--run-dir", str(unwritable / "existing"), *params],
         f"{unwritable / 'existing'}"),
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
    # Once a second with a count, not once per refused action (issue 38, point 9: 22887
    # lines in 20 s): at most a line per second of the run, and the count adds up.
    for sim, n in zip(sims, foreign):
        lines = [l for l in sim.stderr().splitlines() if "a step this simulator has not published" in l]
        held = sum(int(m.group(1)) for l in lines if (m := re.search(r"\((\d+) more refused", l)))
        assert n < 50 or len(lines) <= n // 5, (len(lines), n)
        assert len(lines) + held <= n and (n == 0 or lines), (len(lines), held, n)


# --- launchers that stop what they started -------------------------------------------------


class Launcher:
    """graph.sh or worker.sh as a child process, its output in a file; the pids of the nodes
    it started come from its `started LABEL (pid N)` lines."""

    def __init__(self, args: list[str], env: dict, workdir: Path, tag: str):
        self.out_path = workdir / f"{tag}.out"
        self.proc = subprocess.Popen(["bash", *args], cwd=ROOT, env=env, stdin=subprocess.DEVNULL,
                                     stdout=self.out_path.open("w"), stderr=subprocess.STDOUT)

    def output(self) -> str:
        return self.out_path.read_text(errors="replace")

    def pids(self) -> dict[str, list[int]]:
        """Every pid each node had (a respawned node has several), by label."""
        out: dict[str, list[int]] = {}
        text = self.output()
        for label, pid in re.findall(r"^(?:started|respawned) (\S+) \(pid (\d+)\)", text, re.M):
            out.setdefault(label, []).append(int(pid))
        # worker.sh's summary line (the only one before the launchers were supervised)
        for m in re.finditer(r"^worker \d+: sim \(pid (\d+)\), policy \(pid (\d+)\)", text, re.M):
            for label, pid in (("sim", m.group(1)), ("policy", m.group(2))):
                if int(pid) not in out.get(label, []):
                    out.setdefault(label, []).append(int(pid))
        return out

    def wait_for_pid(self, label: str, timeout: float = 30.0) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if label in self.pids():
                return self.pids()[label][-1]
            assert self.proc.poll() is None, self.output()
            time.sleep(0.05)
        raise AssertionError(f"no `started {label}` line:\n{self.output()}")

    def ended_within(self, seconds: float) -> float | None:
        """Seconds until the launcher exited, or None if it still runs after `seconds`."""
        start = time.monotonic()
        try:
            self.proc.wait(timeout=seconds)
        except subprocess.TimeoutExpired:
            return None
        return time.monotonic() - start

    def running_nodes(self) -> list[str]:
        return [f"{label} (pid {pid})" for label, pids in self.pids().items() for pid in pids if _is_liayn(pid)]

    def kill(self) -> None:
        """The launcher and whatever it left (its nodes are process groups of their own)."""
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        for pids in self.pids().values():
            for pid in pids:
                if _is_liayn(pid) and os.getpgid(pid) == pid:
                    os.killpg(pid, signal.SIGKILL)


def _is_liayn(pid: int) -> bool:
    """A live (not zombie) liayn process: a pid reused by something else does not count."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z" and b"release/liayn" in cmdline


def _wait_for_text(path: Path, needle: str, launcher: Launcher, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and needle in path.read_text(errors="replace"):
            return
        assert launcher.proc.poll() is None, launcher.output()
        time.sleep(0.05)
    raise AssertionError(f"no {needle!r} in {path} after {timeout} s:\n{launcher.output()}")


# A small IDP run: training starts ~10 s after the launch (the demonstrations are played
# first), then about 16 iterations (one evaluation line) every 0.3-0.5 s on 2 cores.
GRAPH_TRAINING = ["-p", "wall_clock_hours:=0.0", "-p", "eval.every:=16", "-p", "eval.episodes:=1"]
# Seconds from a required node's death to the launcher's exit (ros2 launch's promise for a
# required node), plus slack for a loaded 2-core machine.
REQUIRED_BOUND_S = 5.0 + 1.0


def _graph(tmp_path, budget: int, tag: str, **extra_env) -> Launcher:
    from conftest import next_domain_id

    env = dict(os.environ, LIAYN_RUN_DIR=str(tmp_path / tag), ROS_DOMAIN_ID=str(next_domain_id()), **extra_env)
    env.pop("RUST_LOG", None)
    return Launcher(["launch_scripts/graph.sh", "params/sam_wgangp_idp.yaml", "1", "--",
                     "-p", f"total_env_steps:={budget}", *GRAPH_TRAINING], env, tmp_path, tag)


@pytest.mark.parametrize("victim,hung", [("learner", None), ("sim0", None), ("sim0", "learner")])
def test_graph_script_ends_every_node_within_5_s_of_a_required_node_killed(tmp_path, victim, hung):
    # kill -9 of the learner (before: graph.sh waited on forever, the workers alive) or of a
    # simulator mid-training: every other node gets SIGINT and the script exits non-zero,
    # naming the node, within 5 s. A node that cannot act on the SIGINT (the learner
    # stopped with SIGSTOP, as a hung one would be) is SIGKILLed 3 s after it.
    g = _graph(tmp_path, 1_000_000, "g")
    try:
        g.wait_for_pid("policy0")
        _wait_for_text(tmp_path / "g" / "logs" / "learner.log", "eval return", g, timeout=120)
        pid = g.pids()[victim][0]
        assert _is_liayn(pid), g.output()
        if hung:
            os.kill(g.pids()[hung][0], signal.SIGSTOP)
        os.kill(pid, signal.SIGKILL)
        took = g.ended_within(REQUIRED_BOUND_S)
        out = g.output()
        assert took is not None, f"graph.sh still running {REQUIRED_BOUND_S} s after {victim} was killed:\n{out}"
        assert g.proc.returncode != 0, out
        assert f"required node {victim} ended (killed by SIGKILL (status 137))" in out, out
        assert re.search(rf"nodes that did not end well: .*{victim} \(killed by SIGKILL", out), out
        assert (f"{hung} (pid" in out and "still running 3 s after SIGINT: SIGKILL" in out) == bool(hung), out
        assert sorted(g.pids()) == ["learner", "player", "policy0", "sim0"], out
        assert g.running_nodes() == [], out
        print(f"{victim} killed, {hung or 'none'} hung: graph.sh exited {g.proc.returncode} after {took:.2f} s")
        if victim == "learner":
            # Issue 38, point 9: the killed learner's diagnostics bag holds the evaluations
            # eval.csv has (each is flushed at once; the last one may be cut between the
            # two writes), once `liayn bag reindex` has made the bag whole.
            from conftest import run_liayn

            bag = tmp_path / "g" / "diagnostics"
            rows = len((tmp_path / "g" / "eval.csv").read_text().splitlines()) - 1
            fixed = run_liayn("bag", "reindex", str(bag))
            assert fixed.returncode == 0, fixed.stderr
            (mcap_file,) = [p for p in bag.iterdir() if p.suffix == ".mcap"]
            with open(mcap_file, "rb") as f:
                evals = sum(1 for _ in make_reader(f).iter_messages(topics=["/eval"]))
            assert rows >= 1 and evals >= rows - 1, (evals, rows)
    finally:
        g.kill()


def test_graph_script_respawns_a_killed_policy_node_with_liayn_respawn(tmp_path):
    # LIAYN_RESPAWN=1: the policy node killed mid-training is started again with the same
    # arguments (its log goes on), the learner takes it back as a new incarnation, and the
    # run reaches its budget and ends well.
    budget = 400
    g = _graph(tmp_path, budget, "g", LIAYN_RESPAWN="1", LIAYN_RESPAWN_DELAY="0.5")
    try:
        g.wait_for_pid("policy0")
        _wait_for_text(tmp_path / "g" / "logs" / "learner.log", "eval return", g, timeout=120)
        first = g.pids()["policy0"][0]
        os.kill(first, signal.SIGKILL)
        took = g.ended_within(150)
        out = g.output()
        assert took is not None, f"graph.sh did not end:\n{out}"
        assert g.proc.returncode == 0 and "every node ended well" in out, out
        assert "policy0 ended (killed by SIGKILL (status 137)): respawning it in 0.5 s" in out, out
        assert len(g.pids()["policy0"]) == 2, out
        m = re.search(r"^summary: iterations=(\d+) env_steps=(\d+) ", out, re.M)
        assert m and int(m.group(2)) >= budget, out
        log = (tmp_path / "g" / "logs" / "policy0.log").read_text()
        assert "respawned by the launcher" in log, log
        assert g.running_nodes() == [], out
    finally:
        g.kill()


@pytest.mark.parametrize("policy", ["well", "hung"])
def test_worker_script_ends_within_5_s_of_its_simulator_killed(tmp_path, policy):
    # worker.sh without a learner (its nodes wait for one): kill -9 of the simulator ends
    # the policy node too, and the script exits non-zero naming the simulator (before, it
    # exited 0). A policy node that cannot act on the SIGINT (here stopped with SIGSTOP, as
    # a hung node would be) is SIGKILLed 3 s later, so the 5 s hold all the same.
    from conftest import next_domain_id

    env = dict(os.environ, LIAYN_LOGS=str(tmp_path / "logs"), ROS_DOMAIN_ID=str(next_domain_id()))
    env.pop("RUST_LOG", None)
    w = Launcher(["launch_scripts/worker.sh", "InvertedDoublePendulum", "0"], env, tmp_path, "w")
    try:
        sim = w.wait_for_pid("sim")
        pol = w.wait_for_pid("policy")
        time.sleep(2.0)  # both up on the graph
        assert len(w.running_nodes()) == 2, w.output()
        if policy == "hung":
            os.kill(pol, signal.SIGSTOP)
        os.kill(sim, signal.SIGKILL)
        took = w.ended_within(REQUIRED_BOUND_S)
        out = w.output()
        assert took is not None, f"worker.sh still running {REQUIRED_BOUND_S} s after its simulator was killed:\n{out}"
        assert w.proc.returncode != 0, out
        assert "required node sim ended (killed by SIGKILL (status 137))" in out, out
        assert ("policy (pid" in out and "still running 3 s after SIGINT: SIGKILL" in out) == (policy == "hung"), out
        assert w.running_nodes() == [], out
        print(f"sim killed, policy {policy}: worker.sh exited {w.proc.returncode} after {took:.2f} s")
    finally:
        w.kill()


WORKER_NODE = re.compile(r"^(sim|policy)_w\d+$")


def test_launch_files_make_every_node_required_or_respawned():
    # The ros2 launch files (not run here: no ROS 2 on this machine): every node ends the
    # launch when it ends (on_exit="shutdown"); each worker node has a respawning twin
    # for respawn:=true, with the same command; and every node is gone within 5 s of the
    # shutdown (sigterm_timeout + sigkill_timeout).
    import xml.etree.ElementTree as ET

    for launch in sorted((ROOT / "launch_scripts").glob("*.launch.xml")):
        root = ET.parse(launch).getroot()
        args = {a.get("name"): a.get("default") for a in root.iter("arg")}
        assert args["respawn"] == "false", launch
        assert float(args["sigterm_timeout"]) + float(args["sigkill_timeout"]) <= 5.0, launch
        required, respawned = {}, {}
        for e in root.iter("executable"):
            name, cmd = e.get("name"), e.get("cmd")
            if e.get("respawn") is not None:
                assert e.get("respawn") == "true" and e.get("if") == "$(var respawn)", (launch, name)
                assert e.get("on_exit") is None, (launch, name)  # ros2 launch would shut down at each exit
                respawned[name] = cmd
            else:
                assert e.get("on_exit") == "shutdown", (launch, name)
                assert (e.get("unless") == "$(var respawn)") == bool(WORKER_NODE.match(name)), (launch, name)
                required[name] = cmd
        workers = {n: c for n, c in required.items() if WORKER_NODE.match(n)}
        assert workers and respawned == workers, launch
        assert "learner" in required, launch


@pytest.mark.parametrize("damage", ["missing", "empty", "dangling"])
def test_a_resume_whose_latest_is_bad_keeps_the_runs_settings_and_says_so(tmp_path, damage):
    """Issue 38, point 2: with `checkpoints/latest` missing, empty or naming a deleted
    folder, `liayn train --resume` fell back to the newest checkpoint but reset `eval.every`
    (200 -> 10) and `checkpoint.every_env_steps` (400 -> 100000) to the defaults, silently
    in two of the three cases."""
    import csv

    from conftest import run_liayn

    run = tmp_path / "run"
    params = ["--ros-args", "--params-file", "params/sam_wgangp_idp.yaml", "-p", "workers:=1",
              "-p", "batch_size:=16", "-p", "total_env_steps:=800", "-p", "eval.every:=200",
              "-p", "eval.episodes:=1", "-p", "checkpoint.every_env_steps:=400"]
    first = run_liayn("train", "--run-dir", str(run), "--no-progress", *params, timeout=240)
    assert first.returncode == 0, first.stderr[-3000:]
    ckpts = run / "checkpoints"
    assert (ckpts / "step_000000000800").is_dir(), sorted(p.name for p in ckpts.iterdir())
    latest = ckpts / "latest"
    if damage == "missing":
        latest.unlink()
    elif damage == "empty":
        latest.write_text("")
    else:
        shutil.rmtree(ckpts / "step_000000000800")
        latest.write_text("step_000000000800")
    out = run_liayn("train", "--resume", str(run), "--total-env-steps", "1600", "--no-progress", timeout=240)
    assert out.returncode == 0, out.stderr[-3000:]
    taken = "step_000000000400" if damage == "dangling" else "step_000000000800"
    assert f"resuming from the newest checkpoint folder instead, {ckpts / taken}" in out.stderr, out.stderr[-3000:]
    # The run's own schedule: an evaluation every 200 iterations (400 env steps at 2 per
    # iteration), a checkpoint every 400 env steps.
    with open(run / "metrics.csv") as f:
        its = [int(float(r["iteration"])) for r in csv.DictReader(f)]
    assert its == list(range(200, 801, 200)), its
    for steps in (1200, 1600):
        assert (ckpts / f"step_{steps:012d}").is_dir(), sorted(p.name for p in ckpts.iterdir())
    assert "eval.every 200 -> 10" not in out.stderr and "100000" not in out.stderr, out.stderr[-3000:]
    if damage == "missing":
        # The node suite's resume of this single-process run names the command that takes
        # it (was serde's `invalid type: null, expected struct NodeState`).
        out = run_liayn("graph", "--in-process", "--resume", "--run-dir", str(run), timeout=120)
        assert out.returncode != 0, out.stderr[-3000:]
        assert "a checkpoint of a single-process run (`liayn train`), not of a trainer node; resume it with " \
               f"`liayn train --resume {run}`" in out.stderr, out.stderr[-3000:]
