"""Simulated Crazyflies that cflib talks to unchanged, over its UDP driver (``udp://HOST:PORT``).

Wire: one UDP datagram is one CRTP packet, header byte then up to 30 bytes of payload
(cflib ``crtp/udpdriver.py``); header = port << 4 | link bits (0b1100) | channel. Every
Crazyflie of a `CrazyflieFleet` listens on its own port and answers the last address it heard.

What the firmware does and this emulator answers (ports as in cflib ``crtpstack.CRTPPort``):

* link control (15): ch 0 echo (cflib's latency ping), ch 1 "Bitcraze Crazyflie" (the
  connection probe), ch 3 null packets answered with a null packet (cflib's UDP scan);
* platform (13): ch 1 protocol version (``PROTOCOL_VERSION`` = 12: TOCs v2, the supervisor
  port, the generic commander's current types), ch 0 the legacy arming request;
* supervisor (9): ch 0 the state bitfield (can be armed, armed, can fly, flying, tumbled,
  crashed, HL active ...), ch 1 arm/disarm, recover, emergency stop;
* log (5): TOC v2 (info: count, CRC32, max blocks/ops; items: type, group, name), blocks v2
  (create, append, delete, start with a period in 10 ms units, stop, reset) and data packets
  ``[block, 24-bit ms timestamp, values...]`` at each block's period;
* param (2): TOC v2, read (``[id, 0, value]``), write (echo), misc set-by-name;
* memory (4): no memories (count 0);
* localization (6): ch 0 extpos ``<fff``, ch 1 extpose (type 8), emergency stop (type 3);
* generic commander (7): ch 0 setpoints stop (0), full state (6: mm, mm/s, mm/s^2 int16),
  position (7), velocity world (8), hover (10); ch 1 notify-setpoint-stop;
* the legacy commander (3): roll/pitch/yaw rate/thrust; thrust 0 (what cflib sends when it
  closes the link) stops the motors, as on the real firmware;
* high-level commander (8): group mask, stop, takeoff 2, land 2, go to (1 and 2).

Malformed packets (too short, unknown ports, commands or ids) are counted by reason in
``SimCrazyflie.bad`` and never answered; nothing a client sends can raise out of `handle`.

Flight: the reference (high-level trajectory, a low-level setpoint, or a watchdog fallback)
goes through a PD position/velocity controller with acceleration feed-forward; the
acceleration actually reached follows the demand with a first-order lag of ``tau_s`` (the
attitude and motor response), clipped to ``max_accel_mps2`` (a tilt limit). Low-level
setpoints take over from the high-level commander; notify-setpoint-stop hands control back
(it then holds where the vehicle is until a new high-level command). The commander's
watchdog as in the firmware: no low-level setpoint for 0.5 s -> level (no horizontal
acceleration, vertical speed held at 0), 2 s -> motors off. Battery: ``pm.vbat`` falls by
``drain_v_per_s`` while the motors run (plus a sag under load). The state estimate is the
true state (what a Kalman filter fed with good external positions gives); extpos packets are
counted and their error against the truth kept, so a test can check the frame a bridge sends.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import signal
import struct
import sys
import threading
import time
import zlib
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SimCrazyflie", "CrazyflieFleet", "CfPhysics", "PROTOCOL_VERSION", "LOG_VARS", "PARAMS", "main"]

PROTOCOL_VERSION = 12
G = 9.81

# log TOC: (group, name, log type id); cflib log.LogTocElement.types
_F, _U8, _U16, _I8 = 0x07, 0x01, 0x02, 0x04
LOG_VARS: list[tuple[str, str, int]] = [
    ("stateEstimate", "x", _F), ("stateEstimate", "y", _F), ("stateEstimate", "z", _F),
    ("stateEstimate", "vx", _F), ("stateEstimate", "vy", _F), ("stateEstimate", "vz", _F),
    ("stabilizer", "roll", _F), ("stabilizer", "pitch", _F), ("stabilizer", "yaw", _F),
    ("pm", "vbat", _F), ("pm", "state", _I8), ("pm", "batteryLevel", _U8),
    ("supervisor", "info", _U16),
]
_LOG_FMT = {0x01: "<B", 0x02: "<H", 0x03: "<L", 0x04: "<b", 0x05: "<h", 0x06: "<i", 0x07: "<f", 0x08: "<e"}

# param TOC: (group, name, param type byte incl. the read-only bit 0x40, default); cflib param.ParamTocElement.types
PARAMS: list[tuple[str, str, int, float]] = [
    ("stabilizer", "estimator", 0x08, 1), ("stabilizer", "controller", 0x08, 1),
    ("commander", "enHighLevel", 0x08, 1), ("kalman", "resetEstimation", 0x08, 0),
    ("locSrv", "extPosStdDev", 0x06, 0.01), ("locSrv", "extQuatStdDev", 0x06, 4.5e-3),
    ("pm", "lowVoltage", 0x06, 3.2), ("deck", "bcLighthouse4", 0x08 | 0x40, 0),
]
_PARAM_FMT = {0x08: "<B", 0x09: "<H", 0x0A: "<L", 0x00: "<b", 0x01: "<h", 0x02: "<i", 0x06: "<f", 0x07: "<d"}

LOG_MAX_BLOCKS, LOG_MAX_OPS = 16, 128
MAX_SUBSTEP_S, MAX_CATCH_UP_S = 0.005, 0.25
"""Physics substep, and the longest gap of the fleet's loop that is caught up [s]."""
STABILIZE_TIMEOUT_S, SHUTDOWN_TIMEOUT_S = 0.5, 2.0
"""The firmware commander's watchdog (COMMANDER_WDT_TIMEOUT_STABILIZE / _SHUTDOWN)."""


def _toc_item(ident: int, typ: int, group: str, name: str) -> bytes:
    return struct.pack("<BHB", 2, ident, typ) + group.encode() + b"\0" + name.encode() + b"\0"


def _crc(items: list[bytes]) -> int:
    return zlib.crc32(b"".join(items)) & 0xFFFFFFFF


LOG_TOC = [_toc_item(i, t, g, n) for i, (g, n, t) in enumerate(LOG_VARS)]
PARAM_TOC = [_toc_item(i, t, g, n) for i, (g, n, t, _d) in enumerate(PARAMS)]
LOG_CRC, PARAM_CRC = _crc(LOG_TOC), _crc(PARAM_TOC)


def header(port: int, channel: int) -> int:
    return ((port & 0x0F) << 4) | 0x0C | (channel & 0x03)


def _smooth(s: float) -> tuple[float, float]:
    """Minimum-jerk blend 10s^3 - 15s^4 + 6s^5 on [0, 1] and its derivative."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) * (1 - s)


@dataclass
class CfPhysics:
    """Quadrotor-like point mass: PD + feed-forward on the reference, first-order lag on the
    acceleration reached, a tilt limit, the ground at z = 0."""

    kp: float = 8.0
    """Position gain [1/s^2]."""
    kd: float = 5.0
    """Velocity gain [1/s]."""
    tau_s: float = 0.08
    """Attitude/motor lag of the acceleration reached [s]."""
    max_accel_mps2: float = 6.0
    max_speed_mps: float = 3.0
    """The firmware's velocity clamp on the position controller's output [m/s]."""
    crash_speed_mps: float = 1.5
    """Hitting the ground faster than this tumbles the vehicle (crashed)."""


@dataclass
class _Block:
    ops: list[tuple[int, int]] = field(default_factory=list)
    """(log variable id, fetch-as type id)."""
    period_s: float = 0.0
    next_s: float = math.inf
    started: bool = False


class SimCrazyflie:
    """One Crazyflie: `handle` answers a CRTP packet, `step` advances the flight and returns the
    log packets due. Pure: times come in as arguments, no socket."""

    def __init__(self, pos_m=(0.0, 0.0, 0.0), *, require_arming: bool = True, battery_v: float = 4.15,
                 drain_v_per_s: float = 1.0 / 600.0, physics: CfPhysics | None = None) -> None:
        self.p = np.array(pos_m, dtype=float)
        """True position [m; the Crazyflie's frame, z up]."""
        self.v = np.zeros(3)
        self.a = np.zeros(3)
        """Acceleration reached [m/s^2] (lags the demand)."""
        self.phys = physics or CfPhysics()
        self.require_arming = require_arming
        self.armed = not require_arming
        self.motors = False
        self.crashed = False
        self.locked = False
        self.vbat0 = battery_v
        self.drain_v_per_s = drain_v_per_s
        self.used_v = 0.0
        self.params = {f"{g}.{n}": d for g, n, _t, d in PARAMS}
        self.blocks: dict[int, _Block] = {}
        self.bad: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self.mode = "idle"
        """idle (motors off) | hl (high-level commander) | ll (low-level setpoints)."""
        self.ll_kind = "position"
        self.ll_ref = (np.zeros(3), np.zeros(3), np.zeros(3))
        self.ll_at = -math.inf
        self.hl: tuple[float, float, np.ndarray, np.ndarray, str] | None = None
        """(t0, duration, from, to, what) of the high-level segment being flown."""
        self.hl_hold = np.zeros(3)
        self.extpos_count = 0
        self.extpos_err_m = math.nan
        self.extpos_at = -math.inf
        self.t0 = None
        self.now = 0.0
        self.landed_count = 0

    # ------------------------------------------------------------------ state
    @property
    def vbat(self) -> float:
        return self.vbat0 - self.used_v - (0.25 if self.motors else 0.0)

    @property
    def flying(self) -> bool:
        return self.motors and self.p[2] > 0.02

    def bitfield(self) -> int:
        bits = 0
        can_arm = not self.crashed and not self.locked
        for bit, on in ((0, can_arm), (1, self.armed), (2, not self.require_arming), (3, self.armed and can_arm),
                        (4, self.flying), (5, self.crashed), (6, self.locked), (7, self.crashed),
                        (8, self.mode == "hl"), (9, self.mode == "hl" and self.hl is None),
                        (10, self.mode != "hl")):
            bits |= int(on) << bit
        return bits

    def _log_value(self, ident: int) -> float:
        g, n, _t = LOG_VARS[ident]
        if g == "stateEstimate":
            return float({"x": self.p[0], "y": self.p[1], "z": self.p[2],
                          "vx": self.v[0], "vy": self.v[1], "vz": self.v[2]}[n])
        if g == "stabilizer":
            if n == "yaw":
                return 0.0
            ax, ay, az = self.a
            return math.degrees(math.atan2(ax, G + az)) if n == "pitch" else math.degrees(math.atan2(-ay, G + az))
        if n == "vbat":
            return self.vbat
        if n == "state":
            return 3 if self.vbat < self.params["pm.lowVoltage"] else 0
        if n == "batteryLevel":
            return int(min(100, max(0, (self.vbat - 3.0) / 1.2 * 100)))
        return self.bitfield()

    # ------------------------------------------------------------------ packets
    def handle(self, data: bytes, now: float) -> list[bytes]:
        """Answer one datagram; malformed ones are counted, never raised."""
        self.now = now
        if not data:
            self.bad["empty"] += 1
            return []
        h, pl = data[0], bytes(data[1:])
        port, ch = h >> 4, h & 0x03
        try:
            out = self._dispatch(port, ch, pl, now)
        except (struct.error, IndexError, ValueError, KeyError, OverflowError):
            self.bad[f"port{port}"] += 1
            return []
        return [bytes([o[0]]) + o[1] for o in out]

    def _dispatch(self, port: int, ch: int, pl: bytes, now: float) -> list[tuple[int, bytes]]:
        self.counts[f"rx_port{port}"] += 1
        if port == 15:
            if ch == 0:
                return [(header(15, 0), pl)]
            if ch == 1:
                return [(header(15, 1), b"Bitcraze Crazyflie")]
            if ch == 3:
                return [(0xFF, b"")]
            raise ValueError
        if port == 13:
            if ch == 1 and pl[0] == 0:
                return [(header(13, 1), bytes([0, PROTOCOL_VERSION]))]
            if ch == 1 and pl[0] == 1:
                return [(header(13, 1), bytes([1]) + struct.pack("<HH", 2025, 0))]
            if ch == 0 and pl[0] == 1:
                self._arm(bool(pl[1]))
                return []
            if ch == 0 and pl[0] in (0, 3):
                return []
            raise ValueError
        if port == 9:
            return self._supervisor(ch, pl)
        if port == 5:
            return self._log(ch, pl, now)
        if port == 2:
            return self._param(ch, pl)
        if port == 4:
            if ch == 0 and pl[0] == 1:
                return [(header(4, 0), bytes([1, 0]))]
            if ch == 0 and pl[0] == 0:
                return [(header(4, 0), bytes([0, 1]))]
            raise ValueError
        if port == 6:
            return self._localization(ch, pl, now)
        if port == 7:
            return self._generic_commander(ch, pl, now)
        if port == 3:
            roll, pitch, yawrate, thrust = struct.unpack("<fffH", pl[:14])
            if thrust == 0:
                self._motors_off("thrust 0 setpoint")
            return []
        if port == 8:
            return self._high_level(ch, pl, now)
        if port == 0:
            return []
        raise ValueError

    def _arm(self, on: bool) -> bool:
        if on and (self.crashed or self.locked):
            return False
        self.armed = on or not self.require_arming
        if not self.armed:
            self._motors_off("disarmed")
        return True

    def _supervisor(self, ch: int, pl: bytes) -> list[tuple[int, bytes]]:
        cmd = pl[0]
        if ch == 0 and cmd == 0x0C:
            return [(header(9, 0), bytes([0x8C]) + struct.pack("<H", self.bitfield()))]
        if ch == 1 and cmd == 0x01:
            ok = self._arm(bool(pl[1]))
            return [(header(9, 1), bytes([0x81, int(ok), int(self.armed)]))]
        if ch == 1 and cmd == 0x02:
            ok = self.crashed and not self.flying
            if ok:
                self.crashed = False
            return [(header(9, 1), bytes([0x82, int(ok), int(not self.crashed)]))]
        if ch == 1 and cmd in (0x03, 0x04):
            self.locked = True
            self._motors_off("emergency stop")
            return []
        raise ValueError

    def _toc(self, port: int, pl: bytes, items: list[bytes], crc: int) -> list[tuple[int, bytes]]:
        cmd = pl[0]
        if cmd == 3:
            tail = bytes([LOG_MAX_BLOCKS, LOG_MAX_OPS]) if port == 5 else b""
            return [(header(port, 0), struct.pack("<BHI", 3, len(items), crc) + tail)]
        if cmd == 2:
            ident = struct.unpack("<H", pl[1:3])[0]
            self.counts[f"toc_item_port{port}"] += 1
            return [(header(port, 0), items[ident])]
        if cmd == 1:  # v1 info (<= 255 items)
            return [(header(port, 0), struct.pack("<BBI", 1, len(items), crc))]
        if cmd == 0:
            it = items[pl[1]]
            return [(header(port, 0), bytes([0, pl[1]]) + it[3:])]
        raise ValueError

    def _log(self, ch: int, pl: bytes, now: float) -> list[tuple[int, bytes]]:
        if ch == 0:
            return self._toc(5, pl, LOG_TOC, LOG_CRC)
        if ch != 1:
            raise ValueError
        cmd = pl[0]
        rep = lambda bid, err: [(header(5, 1), bytes([cmd, bid, err]))]  # noqa: E731
        if cmd == 5:  # reset
            self.blocks.clear()
            return [(header(5, 1), bytes([5, 0, 0]))]
        bid = pl[1]
        if cmd in (6, 7):  # create / append, v2: (type, id lo, id hi)*
            if cmd == 6 and bid in self.blocks:
                return rep(bid, 17)  # EEXIST
            if cmd == 7 and bid not in self.blocks:
                return rep(bid, 2)  # ENOENT
            body = pl[2:]
            if len(body) % 3:
                return rep(bid, 22)  # EINVAL
            ops = []
            for k in range(0, len(body), 3):
                typ, ident = body[k], struct.unpack("<H", body[k + 1:k + 3])[0]
                if ident >= len(LOG_VARS) or (typ & 0x0F) not in _LOG_FMT:
                    return rep(bid, 2)
                ops.append((ident, typ & 0x0F))
            blk = self.blocks.get(bid) if cmd == 7 else _Block()
            size = sum(struct.calcsize(_LOG_FMT[t]) for _i, t in blk.ops + ops)
            if size > 26 or (cmd == 6 and len(self.blocks) >= LOG_MAX_BLOCKS):
                return rep(bid, 12)  # ENOMEM
            blk.ops += ops
            self.blocks[bid] = blk
            return rep(bid, 0)
        if cmd == 3:  # start: period in 10 ms
            blk = self.blocks.get(bid)
            if blk is None:
                return rep(bid, 2)
            blk.period_s = max(pl[2], 1) * 0.01
            blk.started, blk.next_s = True, now
            return rep(bid, 0)
        if cmd == 4:
            if bid in self.blocks:
                self.blocks[bid].started = False
                return rep(bid, 0)
            return rep(bid, 2)
        if cmd == 2:
            return rep(bid, 0 if self.blocks.pop(bid, None) is not None else 2)
        raise ValueError

    def _param(self, ch: int, pl: bytes) -> list[tuple[int, bytes]]:
        if ch == 0:
            return self._toc(2, pl, PARAM_TOC, PARAM_CRC)
        if ch in (1, 2):
            ident = struct.unpack("<H", pl[:2])[0]
            g, n, typ, _d = PARAMS[ident]
            fmt = _PARAM_FMT[typ & 0x0F]
            name = f"{g}.{n}"
            if ch == 2:
                if typ & 0x40:
                    raise ValueError  # read-only: the firmware ignores the write
                (val,) = struct.unpack(fmt, pl[2:2 + struct.calcsize(fmt)])
                if isinstance(val, float) and not math.isfinite(val):
                    raise ValueError
                self.params[name] = val
                self._param_changed(name)
                return [(header(2, 2), pl[:2] + struct.pack(fmt, val))]
            val = self.params[name]
            return [(header(2, 1), pl[:2] + b"\0" + struct.pack(fmt, val if fmt in ("<f", "<d") else int(val)))]
        if ch == 3 and pl[0] == 0:  # set by name: group\0name\0 type value
            parts = pl[1:].split(b"\0", 2)
            name = f"{parts[0].decode()}.{parts[1].decode()}"
            rest = parts[2]
            typ = rest[0]
            (val,) = struct.unpack(_PARAM_FMT[typ & 0x0F], rest[1:1 + struct.calcsize(_PARAM_FMT[typ & 0x0F])])
            ok = name in self.params
            if ok:
                self.params[name] = val
                self._param_changed(name)
            return [(header(2, 3), pl[:len(pl) - len(rest)] + bytes([0 if ok else 2]))]
        raise ValueError

    def _param_changed(self, name: str) -> None:
        self.counts[f"param {name}"] += 1

    def _localization(self, ch: int, pl: bytes, now: float) -> list[tuple[int, bytes]]:
        if ch == 0:
            pos = np.array(struct.unpack("<fff", pl[:12]), dtype=float)
        elif ch == 1 and pl[0] == 8:
            pos = np.array(struct.unpack("<fff", pl[1:13]), dtype=float)
        elif ch == 1 and pl[0] in (3, 4):
            self.locked = True
            self._motors_off("emergency stop")
            return []
        else:
            raise ValueError
        if not np.isfinite(pos).all():
            raise ValueError
        self.extpos_count += 1
        self.extpos_at = now
        self.extpos_err_m = float(np.linalg.norm(pos - self.p))
        return []

    def _can_fly(self) -> bool:
        return self.armed and not self.crashed and not self.locked

    def _generic_commander(self, ch: int, pl: bytes, now: float) -> list[tuple[int, bytes]]:
        if ch == 1:
            if pl[0] != 0:
                raise ValueError
            struct.unpack("<I", pl[1:5])
            if self.mode == "ll":
                self.mode = "hl"
                self.hl, self.hl_hold = None, self.p.copy()
            self.counts["notify_setpoint_stop"] += 1
            return []
        if ch != 0:
            raise ValueError
        typ = pl[0]
        z3 = np.zeros(3)
        if typ == 0:
            self._motors_off("stop setpoint")
            return []
        if typ == 6:
            v = struct.unpack("<hhhhhhhhhIhhh", pl[1:33])
            ref = (np.array(v[0:3]) / 1000.0, np.array(v[3:6]) / 1000.0, np.array(v[6:9]) / 1000.0)
            kind = "position"
        elif typ == 7:
            x, y, z, _yaw = struct.unpack("<ffff", pl[1:17])
            ref, kind = (np.array([x, y, z]), z3, z3), "position"
        elif typ == 8:
            vx, vy, vz, _yr = struct.unpack("<ffff", pl[1:17])
            ref, kind = (z3, np.array([vx, vy, vz]), z3), "velocity"
        elif typ == 10:
            vx, vy, _yr, zd = struct.unpack("<ffff", pl[1:17])
            ref, kind = (np.array([0.0, 0.0, zd]), np.array([vx, vy, 0.0]), z3), "hover"
        else:
            raise ValueError
        if not all(np.isfinite(r).all() for r in ref):
            raise ValueError
        if not self._can_fly():
            self.counts["setpoint_not_armed"] += 1
            return []
        self.ll_kind, self.ll_ref, self.ll_at = kind, ref, now
        self.mode = "ll"
        self.motors = True
        self.counts[f"setpoint_{kind}"] += 1
        return []

    def _high_level(self, ch: int, pl: bytes, now: float) -> list[tuple[int, bytes]]:
        cmd = pl[0]
        if cmd == 0:
            return []
        if cmd == 3:
            self.hl = None
            if self.mode == "hl":
                self._motors_off("high-level stop")
            return []
        if cmd in (7, 8):
            _c, _g, height, _yaw, _cur, dur = struct.unpack("<BBff?f", pl[:16])
            goal = np.array([self.p[0], self.p[1], height])
            what = "takeoff" if cmd == 7 else "land"
        elif cmd in (4, 12):
            if cmd == 4:
                _c, _g, rel, x, y, z, _yaw, dur = struct.unpack("<BBBfffff", pl[:23])
            else:
                _c, _g, rel, _lin, x, y, z, _yaw, dur = struct.unpack("<BBBBfffff", pl[:24])
            goal = np.array([x, y, z]) + (self.p if rel else 0.0)
            what = "go_to"
        else:
            raise ValueError
        if not (np.isfinite(goal).all() and math.isfinite(dur) and 0 <= dur < 1e4):
            raise ValueError
        if self.mode == "ll":
            self.counts["hl_ignored_ll_active"] += 1  # low-level setpoints have priority until notified
            return []
        if not self._can_fly() or (what != "takeoff" and not self.motors):
            self.counts[f"{what}_refused"] += 1
            return []
        start = self._hl_ref(now)[0] if self.hl is not None else self.p.copy()
        self.hl = (now, max(dur, 0.05), start, goal, what)
        self.mode, self.motors = "hl", True
        self.counts[what] += 1
        return []

    def _motors_off(self, why: str) -> None:
        if self.motors:
            self.counts[f"motors_off: {why}"] += 1
        self.motors = False
        self.mode = "idle"
        self.hl = None

    # ------------------------------------------------------------------ flight
    def _hl_ref(self, now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.hl is None:
            return self.hl_hold, np.zeros(3), np.zeros(3)
        t0, dur, a, b, _w = self.hl
        s, ds = _smooth((now - t0) / dur)
        return a + (b - a) * s, (b - a) * ds / dur, np.zeros(3)

    def step(self, now: float, h: float) -> list[bytes]:
        """Advance the flight by ``h`` s to time ``now``; the log packets due."""
        self.now = now
        if self.t0 is None:
            self.t0 = now
        ph = self.phys
        want = np.zeros(3)
        if self.motors:
            self.used_v += self.drain_v_per_s * h
            if self.mode == "hl":
                pos, vel, acc = self._hl_ref(now)
                if self.hl is not None and now - self.hl[0] >= self.hl[1]:
                    _t0, _d, _a, goal, what = self.hl
                    self.hl, self.hl_hold = None, goal.copy()
                    if what == "land" and goal[2] <= 0.1:
                        self.landed_count += 1
                        self._motors_off("landed")
                want = self._pd(pos, vel, acc)
            elif self.mode == "ll":
                age = now - self.ll_at
                if age > SHUTDOWN_TIMEOUT_S:
                    self._motors_off("setpoint watchdog")
                elif age > STABILIZE_TIMEOUT_S:
                    want = np.array([0.0, 0.0, -ph.kd * self.v[2]])
                elif self.ll_kind == "velocity":
                    want = ph.kd * (self.ll_ref[1] - self.v)
                elif self.ll_kind == "hover":
                    want = ph.kd * (self.ll_ref[1] - self.v)
                    want[2] = ph.kp * (self.ll_ref[0][2] - self.p[2]) - ph.kd * self.v[2]
                else:
                    want = self._pd(*self.ll_ref)
        if self.motors:
            norm = float(np.linalg.norm(want))
            if norm > ph.max_accel_mps2:
                want *= ph.max_accel_mps2 / norm
            self.a += (want - self.a) * min(1.0, h / ph.tau_s)
        else:
            self.a = np.array([0.0, 0.0, -G]) if self.p[2] > 0.0 else np.zeros(3)
        self.v = self.v + self.a * h
        self.p = self.p + self.v * h
        if self.p[2] <= 0.0:
            if self.v[2] < -ph.crash_speed_mps:
                self.crashed = True
                self._motors_off("crashed")
                self.counts["crashes"] += 1
            self.p[2] = 0.0
            if self.v[2] < 0.0 or not self.motors:
                self.v[:] = 0.0 if not self.motors else self.v * np.array([1.0, 1.0, 0.0])
        return self._log_due(now)

    def _pd(self, pos, vel, acc) -> np.ndarray:
        ph = self.phys
        v_want = np.clip(vel + (ph.kp / ph.kd) * (pos - self.p), -ph.max_speed_mps, ph.max_speed_mps)
        return acc + ph.kd * (v_want - self.v)

    def _log_due(self, now: float) -> list[bytes]:
        out = []
        ts = int((now - (self.t0 or now)) * 1000) & 0xFFFFFF
        for bid, blk in self.blocks.items():
            if not blk.started or now < blk.next_s:
                continue
            blk.next_s = max(blk.next_s + blk.period_s, now - blk.period_s)
            data = b"".join(struct.pack(_LOG_FMT[t], self._cast(t, self._log_value(i))) for i, t in blk.ops)
            out.append(bytes([header(5, 2), bid]) + struct.pack("<I", ts)[:3] + data)
        return out

    @staticmethod
    def _cast(t: int, v: float):
        return float(v) if t in (0x07, 0x08) else int(v)


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, fleet: CrazyflieFleet, i: int) -> None:
        self.fleet, self.i = fleet, i
        self.transport = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        if self.i in self.fleet.muted:
            return
        self.fleet.peers[self.i] = addr
        trace = self.fleet.trace
        if trace is not None and len(data) >= 16 and data[0] & 0xF3 == 0x70 and data[1] == 6:
            # a full-state setpoint: (arrival [monotonic s], feed-forward x [mm/s^2]) for bench/crazyflie.py
            trace[self.i].append((time.monotonic(), struct.unpack("<h", data[14:16])[0]))
        with self.fleet.lock:
            out = self.fleet.sims[self.i].handle(data, self.fleet.sim_t)
        for o in out:
            self.transport.sendto(o, addr)


class CrazyflieFleet:
    """n simulated Crazyflies on UDP ports ``base_port .. base_port + n - 1`` of 127.0.0.1
    (``udp://127.0.0.1:PORT``), stepped at ``physics_hz``. Run it on a loop (`serve`) or in a
    background thread of its own (`start_thread` / `stop_thread`); ``lock`` guards ``sims``."""

    def __init__(self, starts_m, base_port: int, *, physics_hz: float = 250.0, host: str = "127.0.0.1",
                 **sim_kw) -> None:
        self.sims = [SimCrazyflie(p, **sim_kw) for p in np.asarray(starts_m, dtype=float)]
        self.base_port, self.host, self.physics_hz = base_port, host, physics_hz
        self.peers: dict[int, tuple] = {}
        self.muted: set[int] = set()
        """Crazyflies whose radio link is cut: nothing in, nothing out (they fly on, blind)."""
        self.trace: dict[int, list[tuple[float, int]]] | None = None
        """Set to {i: []} to record each full-state setpoint's arrival and x feed-forward (benchmarks)."""
        self.sim_t = 0.0
        """The fleet's clock [s]: it keeps up with the wall clock through gaps of up to
        ``MAX_CATCH_UP_S`` (in substeps), and falls behind in longer stalls, so a simulator starved
        by its machine slows down instead of tripping its own watchdogs."""
        self.lock = threading.Lock()
        self._protos: list[_Proto] = []
        self._stop = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def uri(self, i: int) -> str:
        return f"udp://{self.host}:{self.base_port + i}"

    async def serve(self, duration_s: float | None = None) -> None:
        loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        try:
            for i in range(len(self.sims)):
                _t, pr = await loop.create_datagram_endpoint(lambda i=i: _Proto(self, i),
                                                             local_addr=(self.host, self.base_port + i))
                self._protos.append(pr)
            self._ready.set()
            period = 1.0 / self.physics_hz
            last = time.monotonic()
            end = math.inf if duration_s is None else last + duration_s
            while not self._stop.is_set() and time.monotonic() < end:
                now = time.monotonic()
                h = min(now - last, MAX_CATCH_UP_S)
                last = now
                k = max(1, math.ceil(h / MAX_SUBSTEP_S))
                outs = [[] for _ in self.sims]
                with self.lock:
                    for _ in range(k):
                        self.sim_t += h / k
                        for i, sim in enumerate(self.sims):
                            outs[i] += sim.step(self.sim_t, h / k)
                for i, out in enumerate(outs):
                    addr = self.peers.get(i)
                    if addr is not None and i not in self.muted:
                        for o in out:
                            self._protos[i].transport.sendto(o, addr)
                try:
                    async with asyncio.timeout(max(0.0, period - (time.monotonic() - now))):
                        await self._stop.wait()
                except TimeoutError:
                    pass
        finally:
            for pr in self._protos:
                if pr.transport is not None:
                    pr.transport.close()
            self._protos.clear()

    def start_thread(self) -> CrazyflieFleet:
        def run() -> None:
            try:
                asyncio.run(self._serve_thread())
            except BaseException as exc:  # reported by stop_thread / wait_ready
                self._error = exc
                self._ready.set()

        self._thread = threading.Thread(target=run, name="crazyflie-fleet", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0) or self._error is not None:
            raise RuntimeError(f"crazyflie fleet did not start: {self._error}")
        return self

    async def _serve_thread(self) -> None:
        self._loop = asyncio.get_running_loop()
        await self.serve()

    def stop_thread(self) -> None:
        if self._thread is None:
            return
        self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(5.0)
        self._thread = None

    def truth(self) -> np.ndarray:
        with self.lock:
            return np.array([s.p.copy() for s in self.sims])


def main(argv: list[str] | None = None) -> int:
    """``python -m world.emulators.crazyflie --n N --base-port P``: a fleet until Ctrl-C."""
    ap = argparse.ArgumentParser(prog="crazyflie-sim", description="simulated Crazyflies for cflib's udp:// driver")
    ap.add_argument("--n", type=int, default=1)
    ap.add_argument("--base-port", type=int, default=19850)
    ap.add_argument("--spacing-m", type=float, default=0.5, help="start positions on a line along x")
    ap.add_argument("--duration", type=float, default=None, metavar="S")
    args = ap.parse_args(argv)
    if args.n < 1 or not 0 < args.base_port < 65536 - args.n:
        print("crazyflie-sim: error: --n must be >= 1 and the ports within 1..65535", file=sys.stderr)
        return 2
    fleet = CrazyflieFleet([[args.spacing_m * i, 0.0, 0.0] for i in range(args.n)], args.base_port)

    async def go() -> None:
        loop = asyncio.get_running_loop()
        task = asyncio.current_task()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        print(f"crazyflie-sim: {args.n} Crazyflies on {fleet.uri(0)} ..", file=sys.stderr)
        await fleet.serve(args.duration)

    try:
        asyncio.run(go())
    except (asyncio.CancelledError, KeyboardInterrupt):
        pass
    except OSError as exc:
        print(f"crazyflie-sim: error: {exc}", file=sys.stderr)
        return 1
    landed = sum(s.landed_count for s in fleet.sims)
    print(f"crazyflie-sim: summary {{\"n\": {args.n}, \"landings\": {landed}}}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
