"""Starting and reaping OS processes: what the processes engine (launch.py) and the vehicles
engine (vehicles.py) share. Every child logs to its own file, dies with its launcher
(``SWARM_LAUNCHER_PID``, agent/cli.py), and is reaped however the run ends."""

from __future__ import annotations

import os
import random
import socket
import subprocess
import time
from pathlib import Path
from typing import Callable

__all__ = ["STAGGER_S", "free_port", "free_udp_block", "reap", "child_env", "Children"]

STAGGER_S = 0.02
"""Pause between starting two agent processes."""


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_all(procs: list[subprocess.Popen], timeout_s: float) -> list[subprocess.Popen]:
    """Wait up to ``timeout_s`` in all for ``procs``; the ones still running."""
    deadline = time.monotonic() + timeout_s
    left = [pr for pr in procs if pr.poll() is None]
    while left and time.monotonic() < deadline:
        time.sleep(0.02)
        left = [pr for pr in left if pr.poll() is None]
    return left


def free_udp_block(n: int) -> int:
    """A base port with n free consecutive UDP ports on 127.0.0.1 (checked a moment ago)."""
    for _ in range(200):
        base = random.randint(20000, 60000 - n)
        socks = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no block of free UDP ports on 127.0.0.1")


def reap(procs: list[subprocess.Popen], grace_s: float = 10.0, term_s: float = 3.0) -> None:
    """Let ``procs`` exit on their own for ``grace_s`` in all, then terminate the rest at once,
    then kill whatever still runs ``term_s`` later (one deadline for all, not one per process:
    30 agents each given their own 0.1 s made an interrupted run take 3 s more)."""
    left = _wait_all(procs, grace_s)
    for pr in left:
        pr.terminate()
    for pr in _wait_all(left, term_s):
        pr.kill()
        pr.wait()


def child_env() -> dict[str, str]:
    """The environment of a launched child: dies with this process, small Zenoh runtimes, unbuffered."""
    env = dict(os.environ)
    env["SWARM_LAUNCHER_PID"] = str(os.getpid())  # agents die with the launcher (agent/cli.py)
    # Small Zenoh runtimes: many sessions share 2 cores (~10% faster lockstep, docs/benchmarks.md).
    env.setdefault("ZENOH_RUNTIME", "(app: (worker_threads: 1), tx: (worker_threads: 1), rx: (worker_threads: 1))")
    env.setdefault("PYTHONUNBUFFERED", "1")
    if env.pop("PYTHONDONTWRITEBYTECODE", None) and "PYTHONPYCACHEPREFIX" not in env:
        # Without bytecode every agent process compiles every module again (~0.2 s of CPU each, 30 s
        # for 120 processes on 2 cores): keep the bytecode, but out of the source tree.
        env["PYTHONPYCACHEPREFIX"] = str(Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
                                         / "swarmsense" / "pycache")
    return env


class Children:
    """The child processes of one run, each logging to ``logs/<name>.log``."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.logs.mkdir(parents=True, exist_ok=True)
        self.env = child_env()
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        out = open(self.logs / f"{name}.log", "wb")
        pr = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out, env=self.env)
        out.close()  # the child holds its own copy
        self.procs.append((name, pr))
        return pr

    def tail(self, name: str, chars: int = 800) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")[-chars:]

    def check(self, error: Callable[[str, int, str], Exception]) -> None:
        """Raise ``error(name, status, log tail)`` for the first child that has exited."""
        for name, pr in self.procs:
            code = pr.poll()
            if code is not None:
                raise error(name, code, self.tail(name))

    def reap(self, grace_s: float = 10.0, term_s: float = 3.0) -> None:
        reap([pr for _, pr in self.procs], grace_s, term_s)
