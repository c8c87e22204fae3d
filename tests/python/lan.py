"""A small LAN of test hosts on this machine: network namespaces, each with one veth link to
a bridge, addresses 10.<net>.<k>.<i>/24 and multicast routed onto the link.

Root only (`ip netns`, `ip link`); everything is made by `Lan.up()` and removed by
`Lan.down()`, also after a failure. DDS traffic between the hosts stays on the bridge,
which has no uplink and no address of its own.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass


def _ip(*args: str, netns: str | None = None) -> None:
    cmd = ["ip", *args] if netns is None else ["ip", "netns", "exec", netns, "ip", *args]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: {res.stderr.strip()}")


def can_make_hosts() -> bool:
    return os.geteuid() == 0 and shutil.which("ip") is not None


@dataclass
class Host:
    name: str
    netns: str
    address: str

    def prefix(self) -> list[str]:
        """The command prefix that runs a program on this host."""
        return ["ip", "netns", "exec", self.netns]


class Lan:
    def __init__(self, names: list[str], tag: int):
        self.tag = tag
        self.bridge = f"lyb{tag}"
        self.hosts = {
            name: Host(name, f"liayn-{tag}-{name}", f"10.232.{tag}.{i + 1}")
            for i, name in enumerate(names)
        }

    def _veth(self, host: Host) -> tuple[str, str]:
        i = list(self.hosts).index(host.name)
        return f"lyv{self.tag}h{i}", f"lyv{self.tag}b{i}"

    def up(self) -> "Lan":
        self.down()
        try:
            _ip("link", "add", self.bridge, "type", "bridge")
            # No IGMP querier here: without snooping the bridge floods multicast (SPDP) to all.
            _ip("link", "set", self.bridge, "type", "bridge", "mcast_snooping", "0")
            _ip("link", "set", self.bridge, "up")
            for host in self.hosts.values():
                inside, outside = self._veth(host)
                _ip("netns", "add", host.netns)
                _ip("link", "add", inside, "type", "veth", "peer", "name", outside)
                _ip("link", "set", inside, "netns", host.netns)
                _ip("link", "set", outside, "master", self.bridge)
                _ip("link", "set", outside, "up")
                _ip("link", "set", "lo", "up", netns=host.netns)
                _ip("addr", "add", f"{host.address}/24", "dev", inside, netns=host.netns)
                _ip("link", "set", inside, "up", netns=host.netns)
                _ip("route", "add", "224.0.0.0/4", "dev", inside, netns=host.netns)
        except Exception:
            self.down()
            raise
        return self

    def down(self) -> None:
        for host in self.hosts.values():
            subprocess.run(["ip", "netns", "del", host.netns], capture_output=True)
            subprocess.run(["ip", "link", "del", self._veth(host)[1]], capture_output=True)
        subprocess.run(["ip", "link", "del", self.bridge], capture_output=True)

    def __getitem__(self, name: str) -> Host:
        return self.hosts[name]
