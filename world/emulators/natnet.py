"""An emulated OptiTrack Motive server: the NatNet protocol over UDP on 127.0.0.1.

Enough of NatNet (versions 3.1 and 4.1) for an unmodified client to connect and stream rigid
bodies: the `motioncapture` package (libmotioncapture's own NatNet parser, type
``"optitrack"``) is the client it is tested against. The exchange, as that client does it:

1. the client sends ``NAT_CONNECT`` (message id 0) to the command port (default 1510);
2. the server answers ``NAT_SERVERINFO`` (1): application name, versions, the high resolution
   clock's frequency, the data port and whether the data is multicast (here: unicast, always);
3. the client sends ``NAT_REQUEST_MODELDEF`` (4); the server answers ``NAT_MODELDEF`` (5), the
   rigid body descriptions (name, id, parent, offset) that give each streamed id its name;
4. the server streams ``NAT_FRAMEOFDATA`` (7) packets to the client's host, on the data port,
   at the frame rate: frame number, rigid bodies (id, position [m], quaternion x, y, z, w, mean
   marker error, a params word whose bit 0 says "tracked in this frame"), empty marker sets,
   skeletons, assets, labelled markers, force plates and devices, timecode, timestamp, the
   camera/transmit high-resolution timestamps, frame params.

Every packet starts with a little-endian ``uint16`` message id and ``uint16`` byte count.
NatNet 4.1 adds a ``uint32`` byte count after each list's element count. Positions are in the
Motive frame the server is set to stream (the bridge's ``[frame]`` table maps it to the
swarm's). Traffic goes to 127.0.0.1 only: this is a test double, not a network service.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["BodyPose", "NatNetServer", "server_info", "model_def", "frame_of_data",
           "NAT_CONNECT", "NAT_SERVERINFO", "NAT_REQUEST_MODELDEF", "NAT_MODELDEF", "NAT_FRAMEOFDATA"]

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_FRAMEOFDATA = 7

CLOCK_HZ = 10_000_000
"""Frequency of the emulated high-resolution clock [ticks/s] (Motive reports its QPC rate)."""

VERSIONS = ((3, 1), (4, 1))
LOOPBACK = "127.0.0.1"


@dataclass(frozen=True)
class BodyPose:
    """One rigid body in one frame."""

    id: int
    """Streaming id (the model definition names it)."""
    pos_m: tuple[float, float, float]
    """Position [m; Motive frame]."""
    quat_xyzw: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    """Orientation, NatNet's order x, y, z, w."""
    tracked: bool = True
    """False: the body is in the frame but was not tracked (the client leaves it out)."""


def _head(message_id: int, body: bytes) -> bytes:
    return struct.pack("<HH", message_id, len(body) & 0xFFFF) + body


def _count(n: int, version: tuple[int, int], payload: bytes = b"") -> bytes:
    """A list's element count, with NatNet 4.1's byte count after it."""
    out = struct.pack("<i", n)
    if version >= (4, 1):
        out += struct.pack("<i", len(payload))
    return out + payload


def server_info(data_port: int, version: tuple[int, int] = (4, 1), app: str = "swarmsense Motive emulator") -> bytes:
    """``NAT_SERVERINFO``: sSender (name[256], app version[4], NatNet version[4]), the clock
    frequency (uint64), the data port (uint16), multicast flag (uint8) and group (4 bytes)."""
    name = app.encode()[:255].ljust(256, b"\0")
    body = (name + bytes([3, 1, 0, 0]) + bytes([version[0], version[1], 0, 0])
            + struct.pack("<QHB", CLOCK_HZ, data_port, 0) + bytes(4))
    # The client reads a C struct of 284 bytes (280 + 2 bytes of padding after the message id
    # and byte count it shares with us): pad to that size.
    return _head(NAT_SERVERINFO, body + b"\0")


def model_def(bodies: Sequence[tuple[int, str]], version: tuple[int, int] = (4, 1)) -> bytes:
    """``NAT_MODELDEF``: one rigid body description (type 1) per ``(id, name)``, no markers."""
    out = struct.pack("<i", len(bodies))
    for body_id, name in bodies:
        desc = name.encode() + b"\0" + struct.pack("<iifff", body_id, -1, 0.0, 0.0, 0.0)
        desc += struct.pack("<i", 0)  # markers (NatNet >= 3): none, so no positions, labels, names
        out += struct.pack("<i", 1)
        if version >= (4, 1):
            out += struct.pack("<i", len(desc))
        out += desc
    return _head(NAT_MODELDEF, out)


def frame_of_data(frame: int, bodies: Sequence[BodyPose], version: tuple[int, int] = (4, 1),
                  stamp_ticks: int = 0, timestamp_s: float = 0.0) -> bytes:
    """``NAT_FRAMEOFDATA`` with the given rigid bodies and every other list empty."""
    v = version
    out = struct.pack("<i", frame)
    out += _count(0, v)                 # marker sets
    out += _count(0, v)                 # "other" (unlabelled, legacy) markers
    rbs = b"".join(struct.pack("<i7ffh", b.id, *b.pos_m, *b.quat_xyzw, 0.0, 1 if b.tracked else 0)
                   for b in bodies)
    out += _count(len(bodies), v, rbs)  # rigid bodies
    out += _count(0, v)                 # skeletons
    if v >= (4, 1):
        out += _count(0, v)             # assets
    out += _count(0, v)                 # labelled markers
    out += _count(0, v)                 # force plates
    out += _count(0, v)                 # devices
    out += struct.pack("<IId", 0, 0, timestamp_s)            # timecode, subframe, timestamp [s]
    out += struct.pack("<QQQ", stamp_ticks, stamp_ticks, stamp_ticks)  # exposure, received, transmit
    out += struct.pack("<hi", 0, 0)                          # frame params, end of data
    return _head(NAT_FRAMEOFDATA, out)


class NatNetServer:
    """A Motive stand-in on 127.0.0.1: answers the command port and streams frames.

    ``bodies`` maps a body name to its streaming id (the model definition). Poses are set with
    `set_pose` (any thread); `stream` frames go out at ``rate_hz`` from a thread to every client
    that connected. `pause()`/`resume()` stop the stream (a stalled server); `send_raw` sends any
    bytes to the clients (malformed-input tests). Use as a context manager.
    """

    def __init__(self, bodies: dict[str, int], rate_hz: float = 100.0, *, command_port: int = 0,
                 data_port: int = 0, version: tuple[int, int] = (4, 1)) -> None:
        if version not in VERSIONS:
            raise ValueError(f"NatNet version {version} not emulated; one of {VERSIONS}")
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        self.bodies = dict(bodies)
        self.rate_hz = float(rate_hz)
        self.version = version
        self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._cmd.bind((LOOPBACK, command_port))
        self._cmd.settimeout(0.2)
        self._data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.data_port = data_port or _free_udp_port()
        self._poses: dict[str, BodyPose] = {}
        self._lock = threading.Lock()
        self._clients: set[str] = set()
        self._stop = threading.Event()
        self._paused = threading.Event()
        self._threads: list[threading.Thread] = []
        self.frames_sent = 0
        self.frame_number = 0

    @property
    def command_port(self) -> int:
        return self._cmd.getsockname()[1]

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def set_pose(self, name: str, pos_m: Sequence[float], quat_xyzw: Sequence[float] = (0.0, 0.0, 0.0, 1.0),
                 tracked: bool = True) -> None:
        """The pose ``name`` has in the next frames (a name outside ``bodies`` is an error)."""
        pose = BodyPose(self.bodies[name], tuple(float(x) for x in pos_m), tuple(float(x) for x in quat_xyzw),
                        tracked)
        with self._lock:
            self._poses[name] = pose

    def hide(self, name: str) -> None:
        """Leave ``name`` out of the next frames altogether (not streamed, not tracked)."""
        with self._lock:
            self._poses.pop(name, None)

    def pause(self) -> None:
        self._paused.set()

    def resume(self) -> None:
        self._paused.clear()

    def send_raw(self, payload: bytes) -> None:
        with self._lock:
            clients = list(self._clients)
        for host in clients:
            self._data.sendto(payload, (host, self.data_port))

    def start(self) -> NatNetServer:
        for target in (self._serve_commands, self._stream):
            t = threading.Thread(target=target, name=f"natnet-{target.__name__}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2.0)
        self._cmd.close()
        self._data.close()

    def __enter__(self) -> NatNetServer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ threads
    def _serve_commands(self) -> None:
        while not self._stop.is_set():
            try:
                packet, addr = self._cmd.recvfrom(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if len(packet) < 4:
                continue
            (message_id,) = struct.unpack_from("<H", packet)
            if addr[0] != LOOPBACK:
                continue  # loopback only, whatever reaches the socket
            if message_id == NAT_CONNECT:
                with self._lock:
                    self._clients.add(addr[0])
                self._cmd.sendto(server_info(self.data_port, self.version), addr)
            elif message_id == NAT_REQUEST_MODELDEF:
                self._cmd.sendto(model_def(sorted((i, n) for n, i in self.bodies.items()), self.version), addr)

    def _stream(self) -> None:
        period = 1.0 / self.rate_hz
        next_t = time.monotonic()
        while not self._stop.is_set():
            next_t += period
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                next_t = time.monotonic()  # fell behind: do not burst to catch up
            if self._paused.is_set():
                continue
            with self._lock:
                poses = list(self._poses.values())
                clients = list(self._clients)
            self.frame_number += 1
            if not clients:
                continue
            stamp = int(time.monotonic() * CLOCK_HZ)
            packet = frame_of_data(self.frame_number, poses, self.version, stamp, stamp / CLOCK_HZ)
            for host in clients:
                try:
                    self._data.sendto(packet, (host, self.data_port))
                except OSError:
                    pass
            self.frames_sent += 1


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]
