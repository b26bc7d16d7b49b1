"""Hosts as Linux network namespaces for the multi-host tests (test_netns.py, test_routers.py).

A hub namespace (``<tag><hub>``) joined to each host namespace by a veth pair, all created
inside the namespaces (the host's own interfaces and routes are never touched): link i joins
the hub (198.18.i.1) to host i (198.18.i.2), in 198.18.0.0/15, the benchmarking range. Needs
root and `ip netns`; `netns_ok` says why not otherwise (the tests then skip)."""

from __future__ import annotations

import os
import shutil
import subprocess

__all__ = ["Hosts", "netns_ok", "stop_all"]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


def netns_ok() -> str:
    """"" when network namespaces work here, else why not."""
    if os.geteuid() != 0:
        return "needs root (network namespaces)"
    if shutil.which("ip") is None:
        return "needs iproute2 (`ip`)"
    probe = f"ssprobe{os.getpid()}"
    try:
        _ip("netns", "add", probe)
        _ip("netns", "del", probe)
    except (subprocess.CalledProcessError, OSError) as exc:
        return f"`ip netns add` does not work here: {exc}"
    return ""


class Hosts:
    """Namespaces ``<tag><hub>`` and ``<tag><role>`` for each role, on a veth star around the hub."""

    def __init__(self, hub: str = "r") -> None:
        self.tag = f"ss{os.getpid() % 100000}"
        self.hub = hub
        self.names: list[str] = []
        self.addr: dict[str, tuple[str, str]] = {}
        """role -> (hub side, host side) of its link."""

    def ns(self, role: str) -> str:
        return f"{self.tag}{role}"

    def up(self, roles: list[str]) -> None:
        r = self.ns(self.hub)
        _ip("netns", "add", r)
        self.names.append(r)
        _ip("-n", r, "link", "set", "lo", "up")
        for i, role in enumerate(roles, start=1):
            h = self.ns(role)
            _ip("netns", "add", h)
            self.names.append(h)
            _ip("-n", h, "link", "set", "lo", "up")
            _ip("-n", r, "link", "add", f"v{role}", "type", "veth", "peer", "name", "eth0", "netns", h)
            _ip("-n", r, "addr", "add", f"198.18.{i}.1/24", "dev", f"v{role}")
            _ip("-n", h, "addr", "add", f"198.18.{i}.2/24", "dev", "eth0")
            _ip("-n", r, "link", "set", f"v{role}", "up")
            _ip("-n", h, "link", "set", "eth0", "up")
            self.addr[role] = (f"198.18.{i}.1", f"198.18.{i}.2")

    def cut(self, role: str) -> None:
        _ip("-n", self.ns(role), "link", "set", "eth0", "down")

    def run(self, role: str, argv: list[str], **kw) -> subprocess.Popen:
        return subprocess.Popen(["ip", "netns", "exec", self.ns(role), *argv], stdin=subprocess.DEVNULL, **kw)

    def down(self) -> None:
        for name in reversed(self.names):
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=30)


def stop_all(procs: list[subprocess.Popen]) -> None:
    """SIGTERM every process still running, then SIGKILL whoever is left after 10 s."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
