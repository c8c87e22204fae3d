"""Shared helpers of the Python tests: the release binaries, one DDS domain per test,
Cyclone DDS on loopback, and child processes that are always killed.

The tests drive the binaries of `cargo build --release` (in `$CARGO_TARGET_DIR` or
`target/`). Every DDS test gets a ROS_DOMAIN_ID of its own and its own ROS namespace,
so tests running side by side (or another checkout's) never hear each other, and all DDS
traffic, ours and Cyclone's, stays on 127.0.0.1.
"""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# ROS 2 advises domain ids 0..=101 on Linux: above, the RTPS ports reach the kernel's
# ephemeral range. 0 is left to people.
_DOMAIN_SPAN = 101
_counter = itertools.count()

# Cyclone DDS on loopback only: no multicast (Linux's `lo` has none), discovery by
# unicast to the well-known ports of the first participants on 127.0.0.1, which is also
# where RustDDS (the liayn nodes) announces itself.
CYCLONE_LOOPBACK_XML = """<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>
      <Peers><Peer address="127.0.0.1"/></Peers>
    </Discovery>
  </Domain>
</CycloneDDS>"""


def target_dir() -> Path:
    return Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))


def release_binary(name: str) -> Path:
    """A binary of `cargo build --release`; fails the test with the command to run."""
    path = target_dir() / "release" / name
    if not path.is_file():
        pytest.fail(f"{path} is missing: run `cargo build --release --workspace --bins` first")
    return path


def next_domain_id() -> int:
    """A domain id in 1..=101 that no other test of this run has. Under pytest-xdist each
    worker takes ids from its own share of the span, so tests running side by side in two
    workers never share a domain."""
    worker, workers = os.environ.get("PYTEST_XDIST_WORKER"), os.environ.get("PYTEST_XDIST_WORKER_COUNT")
    if worker and workers:
        share = _DOMAIN_SPAN // int(workers)
        return 1 + int(worker.removeprefix("gw")) * share + next(_counter) % share
    return 1 + (os.getpid() * 13 + next(_counter)) % _DOMAIN_SPAN


@pytest.fixture
def domain_id() -> int:
    return next_domain_id()


@pytest.fixture
def ros_namespace(request) -> str:
    """A ROS namespace of the test's own, e.g. `/py1234_test_clock`."""
    name = "".join(c if c.isalnum() else "_" for c in request.node.name)[:40].strip("_")
    return f"/py{os.getpid()}_{name}"


@pytest.fixture
def cyclone_loopback(monkeypatch):
    """Configures Cyclone DDS (read when a domain is created) for loopback only."""
    monkeypatch.setenv("CYCLONEDDS_URI", CYCLONE_LOOPBACK_XML)
    return CYCLONE_LOOPBACK_XML


class Node:
    """A liayn node started as a child process; its output goes to files."""

    def __init__(self, args: list[str], domain: int, workdir: Path, tag: str, prefix=()):
        self.stdout_path = workdir / f"{tag}.stdout"
        self.stderr_path = workdir / f"{tag}.stderr"
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        for var in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "RUST_LOG", "CYCLONEDDS_URI"):
            env.pop(var, None)
        self.args = [*prefix, str(release_binary("liayn")), *args]
        self.proc = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=self.stdout_path.open("w"),
            stderr=self.stderr_path.open("w"),
            env=env,
            cwd=ROOT,
        )

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def wait_for_stderr(self, needle: str, timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if needle in self.stderr():
                return True
            if self.proc.poll() is not None:
                return needle in self.stderr()
            time.sleep(0.02)
        return False

    def interrupt(self) -> None:
        self.proc.send_signal(signal.SIGINT)

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()


@pytest.fixture
def liayn(tmp_path, domain_id):
    """Starts `liayn ARGS...` on the test's domain; every node is killed at the end."""
    started: list[Node] = []

    def start(*args: str, tag: str | None = None, prefix=()) -> Node:
        node = Node(list(args), domain_id, tmp_path, tag or f"node{len(started)}", prefix)
        started.append(node)
        return node

    yield start
    for node in started:
        node.kill()


def run_liayn(*args: str, timeout: float = 60.0, domain: int | None = None, cwd=ROOT):
    """Runs `liayn ARGS...` to completion and returns the CompletedProcess."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain if domain is not None else next_domain_id()))
    env.pop("RUST_LOG", None)
    return subprocess.run(
        [str(release_binary("liayn")), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=cwd,
    )
