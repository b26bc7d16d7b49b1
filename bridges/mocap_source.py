"""The mocap reader: libmotioncapture in a child process, frames to the bridge over a pipe.

Why a process: ``motioncapture.connect`` holds the GIL while it connects, and some backends
never return (optitrack waits for the server's answer with no timeout), so neither a thread
nor asyncio can put a deadline on it. The child connects and streams; the bridge (the parent,
`MocapSource`) keeps its deadlines, and kills the child when the server does not answer in
time, stops streaming, or the bridge stops.

Wire format child -> parent on the child's stdout: frames of a little-endian ``uint32`` length
then a msgpack array: ``["ready"]`` (started, about to connect), ``["connected"]``, ``["error", message]``,
``["malformed", message]`` (the backend's parser threw on a packet: skipped, the reader reads on) or ``["frame", t_s, bodies]``
with ``t_s`` the wall time [Unix s] at which ``waitForNextFrame`` returned and ``bodies`` a list
of ``[name, x, y, z, qw, qx, qy, qz]``. The backends' own console output (libmotioncapture
prints to stdout) is sent to /dev/null so it cannot corrupt that stream.

The child caps its own address space (`READER_HEADROOM_BYTES` above what it uses once the library
is imported). libmotioncapture's NatNet parser trusts a packet's element counts: it resizes its
vectors to them (value-initialising every element) before it reads the elements, past the packet's
end. A count of 20 million rigid bodies made the reader zero-fill 800 MB for 16 s before it
segfaulted, 100 million 3 GB for 21 s; on a loaded machine that outlasts any frame deadline, and
the bridge saw a live reader that "sent no frame". With the cap such a resize fails at once
(``std::bad_alloc``, MemoryError here): the packet is counted as malformed and the reader reads
on. A real frame fits in one UDP datagram (64 KiB), so its vectors never come near the cap.

Run as ``python -m bridges.mocap_source TYPE OPTIONS_JSON``.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import struct
import sys
import time

import msgspec

__all__ = ["MocapSource", "SourceError", "ReaderDied", "RESTARTS_PER_MINUTE", "READER_HEADROOM_BYTES", "main",
           "parse_frame"]

log = logging.getLogger("swarm.bridge.mocap")

_HEAD = struct.Struct("<I")
_MAX_MESSAGE = 16 * 1024 * 1024


class SourceError(RuntimeError):
    """The mocap system cannot be used (unreachable, refused, stopped streaming); one line."""


class ReaderDied(SourceError):
    """The reader child ended while streaming (e.g. the backend's parser crashed on a packet)."""


RESTARTS_PER_MINUTE = 5
"""A reader that dies while streaming is restarted, at most this often per minute; then the
bridge stops with `ReaderDied` (libmotioncapture's NatNet parser segfaults on some malformed
packets: one bad UDP datagram must not end the bridge)."""


READER_HEADROOM_BYTES = 256 * 1024 * 1024
"""Address space the reader child may grow by after importing the backend [bytes]."""


# --------------------------------------------------------------------------- child side

def _cap_address_space(headroom_bytes: int) -> None:
    """Linux: limit this process's address space to its current size plus ``headroom_bytes``
    (see the module docstring), and write no core file when the parser segfaults (an expected
    death, restarted by the bridge: a core dump of the reader would only fill the working
    directory and hold its pipe open while it is written); a no-op where /proc is missing."""
    try:
        import resource

        resource.setrlimit(resource.RLIMIT_CORE, (0, resource.getrlimit(resource.RLIMIT_CORE)[1]))
        with open("/proc/self/status") as f:
            size_kb = next(int(line.split()[1]) for line in f if line.startswith("VmSize:"))
        limit = size_kb * 1024 + headroom_bytes
        hard = resource.getrlimit(resource.RLIMIT_AS)[1]
        if hard != resource.RLIM_INFINITY:
            limit = min(limit, hard)
        resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    except (OSError, ValueError, StopIteration, ImportError):
        pass


def _die_with_parent() -> None:
    """Linux: SIGKILL this child when the bridge dies, even by kill -9 (best effort elsewhere)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = os.fdopen(os.dup(1), "wb", buffering=0)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)  # libmotioncapture's std::cout
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C reaches the bridge, which stops us
    _die_with_parent()
    enc = msgspec.msgpack.Encoder()

    def send(msg: list) -> None:
        data = enc.encode(msg)
        out.write(_HEAD.pack(len(data)) + data)

    kind, options = argv[0], json.loads(argv[1])
    try:
        import motioncapture
    except ImportError:
        send(["error", "the motioncapture package is not installed (pip install 'swarmsense[mocap]')"])
        return 2
    _cap_address_space(READER_HEADROOM_BYTES)
    send(["ready"])  # the parent's connect deadline starts now, not with Python's start-up
    try:
        mc = motioncapture.connect(kind, options)
    except Exception as exc:  # the backends raise RuntimeError (and others) with their own text
        send(["error", f"{type(exc).__name__}: {exc}"])
        return 1
    if mc is None:
        send(["error", f"motioncapture has no backend {kind!r} in this build"])
        return 2
    send(["connected"])
    try:
        while True:
            try:
                mc.waitForNextFrame()
            except (BrokenPipeError, OSError):
                raise
            except Exception as exc:  # a parser that throws on a malformed packet (NatNet: std::length_error,
                # or std::bad_alloc at the address-space cap)
                send(["malformed", f"{type(exc).__name__}: {exc}"[:200]])
                continue
            t = time.time()
            bodies = []
            for name, rb in mc.rigidBodies.items():
                p, r = rb.position, rb.rotation
                bodies.append([name, float(p[0]), float(p[1]), float(p[2]), r.w, r.x, r.y, r.z])
            send(["frame", t, bodies])
    except (BrokenPipeError, OSError):
        return 0  # the bridge went away


# --------------------------------------------------------------------------- parent side

def parse_frame(msg) -> tuple[float, list] | None:
    """``["frame", t_s, bodies]`` from the reader -> ``(t_s, bodies)``; None for anything else
    (the bodies are checked one by one by `MocapCore.frame`)."""
    if isinstance(msg, list) and len(msg) == 3 and msg[0] == "frame" and isinstance(msg[2], list) \
            and isinstance(msg[1], (int, float)) and not isinstance(msg[1], bool):
        return float(msg[1]), msg[2]
    return None


class MocapSource:
    """The bridge's end: starts the child, enforces the deadlines, yields frames."""

    def __init__(self, kind: str, options: dict[str, str], *, what: str) -> None:
        self.kind, self.options, self.what = kind, dict(options), what
        self.proc: asyncio.subprocess.Process | None = None
        self.undecodable = 0
        self.malformed = 0
        """Packets the backend's own parser threw on (the reader skips them and reads on)."""
        self.last_malformed = ""
        self.restarts: list[float] = []
        """Monotonic times of the restarts within the last minute."""
        self.restarted = 0
        """Readers that died while streaming and were restarted, in all."""
        self._connect_timeout_s = 10.0
        self._dec = msgspec.msgpack.Decoder()

    async def _message(self) -> list:
        assert self.proc is not None and self.proc.stdout is not None
        try:
            head = await self.proc.stdout.readexactly(_HEAD.size)
            (n,) = _HEAD.unpack(head)
            if n > _MAX_MESSAGE:
                raise SourceError(f"mocap reader sent a {n}-byte message; giving up")
            return self._dec.decode(await self.proc.stdout.readexactly(n))
        except asyncio.IncompleteReadError:
            code = await self.proc.wait()
            raise ReaderDied(f"mocap reader for {self.what} ended (exit code {code})") from None
        except msgspec.DecodeError:
            self.undecodable += 1
            return []

    async def start(self, timeout_s: float, startup_s: float = 60.0) -> None:
        """Start the child and wait until it has connected; SourceError naming the cause.

        ``timeout_s`` runs from the moment the child is about to connect; starting Python and
        importing the library has its own, generous ``startup_s`` (a busy machine is slow)."""
        self._connect_timeout_s = timeout_s
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "bridges.mocap_source", self.kind, json.dumps(self.options),
            stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE, env=env)
        try:
            try:
                async with asyncio.timeout(startup_s):
                    msg = await self._message()
            except TimeoutError:
                raise SourceError(f"the mocap reader did not start within {startup_s:g} s") from None
            if msg == ["ready"]:
                try:
                    async with asyncio.timeout(timeout_s):
                        msg = await self._message()
                except TimeoutError:
                    raise SourceError(f"cannot reach the {self.what}: no answer within {timeout_s:g} s") from None
            if isinstance(msg, list) and len(msg) == 2 and msg[0] == "error":
                raise SourceError(f"cannot connect to the {self.what}: {msg[1]}")
            if msg != ["connected"]:
                raise SourceError(f"mocap reader for {self.what} said {msg!r} instead of connecting")
        except SourceError:
            await self.close()
            raise

    async def next_frame(self, timeout_s: float) -> tuple[float, list]:
        """The next ``(t_s, bodies)``; SourceError when none comes within ``timeout_s``."""
        while True:
            try:
                # asyncio.timeout, not wait_for: Python 3.11's wait_for can swallow a
                # cancellation that arrives as the frame does, and the bridge would not stop.
                async with asyncio.timeout(timeout_s):
                    msg = await self._message()
            except TimeoutError:
                raise SourceError(f"the {self.what} sent no frame for {timeout_s:g} s") from None
            except ReaderDied as exc:
                now = time.monotonic()
                self.restarts = [t for t in self.restarts if now - t < 60.0]
                if len(self.restarts) >= RESTARTS_PER_MINUTE:
                    raise ReaderDied(f"{exc}, the {len(self.restarts) + 1}th time within a minute; giving up") from None
                self.restarts.append(now)
                self.restarted += 1
                log.warning("%s; restarting it (%d within a minute)", exc, len(self.restarts))
                await self.start(self._connect_timeout_s)
                continue
            if (frame := parse_frame(msg)) is not None:
                return frame
            if isinstance(msg, list) and len(msg) == 2 and msg[0] == "malformed":
                self.malformed += 1
                self.last_malformed = str(msg[1])
                continue
            self.undecodable += 1

    async def close(self) -> None:
        proc, self.proc = self.proc, None
        if proc is None or proc.returncode is not None:
            return
        proc.kill()  # it may sit in a blocking C++ call: no polite way out
        try:
            async with asyncio.timeout(5.0):
                await proc.wait()
        except TimeoutError:
            pass


if __name__ == "__main__":
    sys.exit(main())
