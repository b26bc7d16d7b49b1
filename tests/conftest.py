"""Shared test helpers: free loopback ports and an in-process Zenoh router."""

from __future__ import annotations

import signal
import socket

import pytest

# Started as a background job without job control (`cmd &` in a script, nohup), this process
# inherits SIGINT ignored, and so would every child the tests start: `swarm run` would never
# see the SIGINT the interruption tests send it (Python installs its Ctrl-C handler only when
# SIGINT is not ignored at start). A handled signal is reset to the default at exec, so give the
# test process a handler and the children start as from a terminal.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (bind to 0, read, release)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def router():
    """A Python Zenoh router on a free loopback port; yields its endpoint string."""
    from world.net.router import Router

    with Router(f"tcp/127.0.0.1:{free_port()}") as r:
        yield r.endpoint


def _spin(stop) -> None:
    while not stop.is_set():
        sum(i * i for i in range(20000))


@pytest.fixture
def busy_cores():
    """Both cores busy for the test's duration (two spinning processes at normal priority): CI is
    a shared 2-core machine, and a wall-clock test must pass there."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    hogs = [ctx.Process(target=_spin, args=(stop,), daemon=True) for _ in range(2)]
    for h in hogs:
        h.start()
    try:
        yield len(hogs)
    finally:
        stop.set()
        for h in hogs:
            h.join(timeout=5)
            if h.is_alive():
                h.kill()


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ChildProc:
    """A child process (real, as a user starts it) whose stderr is collected as it comes."""

    def __init__(self, *cmd: str) -> None:
        import subprocess
        import threading

        self.pr = subprocess.Popen(list(cmd), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   stdin=subprocess.DEVNULL)
        self.err = b""
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while chunk := self.pr.stderr.read1(4096):
            self.err += chunk

    @property
    def text(self) -> str:
        return self.err.decode(errors="replace")

    def wait_for(self, needle: str, timeout_s: float = 90.0) -> None:
        """Until ``needle`` is on stderr; fails if the process ends or the time runs out first."""
        import time

        deadline = time.monotonic() + timeout_s
        while needle not in self.text:
            assert self.pr.poll() is None or needle in self.text, f"ended without {needle!r}: {self.text[-1500:]}"
            assert time.monotonic() < deadline, f"no {needle!r} within {timeout_s} s: {self.text[-1500:]}"
            time.sleep(0.1)

    def finish(self, timeout_s: float = 60.0) -> int:
        """Wait for the exit (killing it after ``timeout_s``); the exit code."""
        try:
            self.pr.wait(timeout=timeout_s)
        finally:
            if self.pr.poll() is None:
                self.pr.kill()
                self.pr.wait()
        self._reader.join(5)
        return self.pr.returncode
