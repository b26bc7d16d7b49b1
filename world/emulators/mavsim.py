"""A simulated fleet of MAVLink vehicles (`swarm-world --mavlink`): each agent of a scenario as a
copter on its own loopback UDP port and MAVLink system id, flown by the same double integrator
as the world (world/sim/physics.py ``integrate``) with speed and acceleration limits.

It follows PX4 SITL's conventions closely enough that MAVSDK (an independent implementation)
flies it unchanged, and ArduPilot copter's with ``autopilot="ardupilot"``:

* vehicle i has system id i + 1, component 1; it sends to 127.0.0.1:``gcs_port + i`` (where a
  ground station or bridge listens, ``udpin``) and listens on 127.0.0.1:``listen_port + i``
  (PX4 SITL: 14540 + i and 14580 + i); it also answers whoever last sent to it;
* HEARTBEAT 1 Hz (QUADROTOR, autopilot PX4 or ARDUPILOTMEGA, CUSTOM_MODE_ENABLED, SAFETY_ARMED
  when armed; sent again at once on a mode or arming change), SYS_STATUS with the pre-arm bit,
  EXTENDED_SYS_STATE (landed state), LOCAL_POSITION_NED at ``telemetry_hz`` (changed by
  MAV_CMD_SET_MESSAGE_INTERVAL), ATTITUDE, GLOBAL_POSITION_INT, HOME_POSITION (also on
  MAV_CMD_REQUEST_MESSAGE), AUTOPILOT_VERSION on request, TIMESYNC replies;
* COMMAND_ACK for every COMMAND_LONG (UNSUPPORTED for what it does not do, so no client waits):
  arm/disarm (400), takeoff (22: PX4 AMSL altitude or NaN -> MIS_TAKEOFF_ALT; ArduPilot: the
  relative altitude, in GUIDED), land (21), DO_SET_MODE (176), SET_MESSAGE_INTERVAL (511),
  REQUEST_MESSAGE (512); PARAM_REQUEST_READ / PARAM_SET for MIS_TAKEOFF_ALT;
* SET_POSITION_TARGET_LOCAL_NED (frame LOCAL_NED) with any of the position, velocity and
  acceleration groups of the type mask. PX4 refuses OFFBOARD unless setpoints arrived in the last
  0.5 s and falls back to AUTO.LOITER when they stop for 1 s (COM_OF_LOSS_T); ArduPilot GUIDED
  holds when they stop for 3 s.

Each vehicle's LOCAL_POSITION_NED is about its own start point (its EKF origin, as on a real
vehicle): the world origin lies at ``-start_ned`` in its local frame (the bridge's
``frame.origin_ned_m``). The fleet's shared NED frame maps onto the world by
``bridges.frames.Frame(x_heading_deg=heading_deg)``.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from world.sim.physics import integrate  # noqa: E402

__all__ = ["VehicleLimits", "SimVehicle", "Fleet", "PX4_MODES", "ARDUPILOT_MODES", "px4_mode"]

log = logging.getLogger("swarm.mavsim")


def px4_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


PX4_MODES = {"POSCTL": px4_mode(3), "OFFBOARD": px4_mode(6), "TAKEOFF": px4_mode(4, 2), "LOITER": px4_mode(4, 3),
             "LAND": px4_mode(4, 6), "READY": px4_mode(4, 1)}
ARDUPILOT_MODES = {"STABILIZE": 0, "GUIDED": 4, "LOITER": 5, "LAND": 9, "BRAKE": 17}

# type_mask bits (MAVLink POSITION_TARGET_TYPEMASK)
_IGNORE_POS, _IGNORE_VEL, _IGNORE_ACC = 0b111, 0b111 << 3, 0b111 << 6
HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M = 47.397742, 8.545594, 488.0
"""Where the fleet's shared NED origin is on Earth (PX4 SITL's default home)."""
EARTH_R_M = 6378137.0


@dataclass(frozen=True)
class VehicleLimits:
    max_speed_mps: float = 12.0
    """Horizontal speed limit [m/s]."""
    max_accel_mps2: float = 6.0
    """Horizontal acceleration limit [m/s^2]."""
    max_climb_mps: float = 2.0
    max_vaccel_mps2: float = 4.0
    land_speed_mps: float = 1.0
    pos_gain: float = 1.5
    """Position hold / takeoff: a = pos_gain * vel_gain (q_sp - q) + vel_gain (v_sp - v)."""
    vel_gain: float = 3.0
    """Velocity tracking: a = vel_gain (v_sp - v) [1/s]."""


@dataclass
class SimVehicle:
    """One simulated copter: MAVLink messages in, replies and telemetry out, ``step`` physics.

    Pure apart from the MAVLink encoder: time comes in as ``now`` [s, monotonic].
    """

    index: int
    start_ned_m: np.ndarray
    """Start point in the fleet's shared NED frame [m] (its local origin)."""
    autopilot: Literal["px4", "ardupilot"] = "px4"
    limits: VehicleLimits = field(default_factory=VehicleLimits)
    telemetry_hz: float = 50.0
    sysid: int = 0
    q: np.ndarray = field(init=False)
    """Position in the vehicle's local NED frame [m]."""
    v: np.ndarray = field(init=False)
    """Velocity [m/s; NED]."""

    def __post_init__(self) -> None:
        self.sysid = self.sysid or self.index + 1
        self.mav = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.q = np.zeros(3)
        self.v = np.zeros(3)
        self.a = np.zeros(3)
        self.armed = False
        self.custom_mode = PX4_MODES["LOITER"] if self.autopilot == "px4" else ARDUPILOT_MODES["STABILIZE"]
        self.behaviour = "ground"
        """ground, takeoff, hold, land, offboard."""
        self.hold_q = np.zeros(3)
        self.takeoff_alt_m = 2.5
        self.setpoint: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None
        """(type_mask, pos, vel, acc) of the last SET_POSITION_TARGET_LOCAL_NED (NED)."""
        self.setpoint_at = -math.inf
        self.setpoints = 0
        self.bad_data = 0
        self.t0 = time.monotonic()
        self.intervals = {32: 1.0 / self.telemetry_hz, 30: 0.1, 33: 0.1, 0: 1.0, 1: 1.0, 245: 0.5, 242: 5.0}
        self._due: dict[int, float] = {}
        self.events: list[tuple[float, str]] = []
        """(time, what) of every mode change, arming and setpoint kind change (for tests)."""
        self.alive = True
        """False: the vehicle is silent (a simulated radio or power loss)."""

    # ------------------------------------------------------------------ helpers
    @property
    def in_air(self) -> bool:
        return self.behaviour != "ground"

    def _event(self, now: float, what: str) -> None:
        self.events.append((now, what))

    def _set_mode(self, now: float, custom: int) -> None:
        if custom != self.custom_mode:
            self.custom_mode = custom
            self._due[0] = 0.0  # heartbeat at once on a mode change
            self._event(now, f"mode {custom}")

    def _enter(self, now: float, behaviour: str) -> None:
        if behaviour != self.behaviour:
            if behaviour == "hold":
                self.hold_q = self.q.copy()
            self.behaviour = behaviour
            self._event(now, behaviour)

    def _mode(self, name: str) -> int:
        return (PX4_MODES if self.autopilot == "px4" else ARDUPILOT_MODES)[name]

    def _hold_mode(self) -> int:
        return self._mode("LOITER")

    def _ack(self, cmd: int, result: int, src: tuple[int, int]) -> mavlink.MAVLink_message:
        return self.mav.command_ack_encode(cmd, result, 0, 0, src[0], src[1])

    def _param(self) -> mavlink.MAVLink_message:
        name = b"MIS_TAKEOFF_ALT" if self.autopilot == "px4" else b"PILOT_TKOFF_ALT"
        val = self.takeoff_alt_m if self.autopilot == "px4" else self.takeoff_alt_m * 100.0
        return self.mav.param_value_encode(name, val, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0)

    # ------------------------------------------------------------------ inbound
    def handle(self, msg, now: float) -> list:
        """One decoded inbound message -> the replies to send."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad_data += 1
            return []
        target = getattr(msg, "target_system", None)
        if target not in (None, 0, self.sysid):
            return []
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "COMMAND_LONG":
            return self._command(msg, now, src)
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
                return []
            vals = [msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.afx, msg.afy, msg.afz]
            mask = msg.type_mask
            used = [not (mask & (1 << b)) for b in range(9)]
            if not all(math.isfinite(x) for x, u in zip(vals, used) if u):
                return []
            if self.setpoint is None or self.setpoint[0] != mask:
                self._event(now, f"setpoint {mask}")
            self.setpoint = (mask, np.array(vals[0:3]), np.array(vals[3:6]), np.array(vals[6:9]))
            self.setpoint_at = now
            self.setpoints += 1
            return []
        if kind == "PARAM_REQUEST_READ":
            return [self._param()]
        if kind == "PARAM_SET":
            if msg.param_id in ("MIS_TAKEOFF_ALT", "PILOT_TKOFF_ALT") and math.isfinite(msg.param_value):
                self.takeoff_alt_m = msg.param_value if msg.param_id == "MIS_TAKEOFF_ALT" else msg.param_value / 100
            return [self._param()]
        if kind == "PARAM_REQUEST_LIST":
            return [self._param()]
        if kind == "TIMESYNC" and msg.tc1 == 0:
            return [self.mav.timesync_encode(int(now * 1e9), msg.ts1)]
        return []

    def _command(self, msg, now: float, src: tuple[int, int]) -> list:
        c = msg.command
        ok, denied, unsupported = (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED,
                                   mavlink.MAV_RESULT_UNSUPPORTED)
        if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 >= 0.5:
                if not self.armed:
                    self.armed = True
                    self._due[0] = 0.0
                    self._event(now, "armed")
                return [self._ack(c, ok, src)]
            if self.in_air and int(msg.param2) != 21196:
                return [self._ack(c, denied, src)]
            self._disarm(now)
            return [self._ack(c, ok, src)]
        if c == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return [self._ack(c, denied, src)]
            alt = msg.param7
            if self.autopilot == "px4":
                alt = alt - (HOME_ALT_M - float(self.start_ned_m[2])) if math.isfinite(alt) else self.takeoff_alt_m
            elif self.custom_mode != ARDUPILOT_MODES["GUIDED"]:
                return [self._ack(c, denied, src)]
            if not (math.isfinite(alt) and alt > 0):
                alt = self.takeoff_alt_m
            self.hold_q = np.array([self.q[0], self.q[1], -alt])
            self.behaviour = "takeoff"
            self._event(now, "takeoff")
            if self.autopilot == "px4":
                self._set_mode(now, PX4_MODES["TAKEOFF"])
            return [self._ack(c, ok, src)]
        if c == mavlink.MAV_CMD_NAV_LAND:
            self._land(now)
            return [self._ack(c, ok, src)]
        if c == mavlink.MAV_CMD_DO_SET_MODE:
            if self.autopilot == "px4":
                custom = px4_mode(int(msg.param2), int(msg.param3))
            else:
                custom = int(msg.param2)
            return [self._ack(c, ok if self._switch(now, custom) else denied, src)]
        if c == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, us = int(msg.param1), msg.param2
            if us < 0:
                self.intervals.pop(mid, None)
            elif us > 0:
                self.intervals[mid] = us / 1e6
            return [self._ack(c, ok, src)]
        if c == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = int(msg.param1)
            out = [self._ack(c, ok if mid in (242, 148) else unsupported, src)]
            if mid == 242:
                out.append(self._home())
            elif mid == 148:
                out.append(self._version())
            return out
        if c == 520:  # MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES (deprecated)
            return [self._ack(c, ok, src), self._version()]
        return [self._ack(c, unsupported, src)]

    def _switch(self, now: float, custom: int) -> bool:
        """Mode change; False if refused."""
        if self.autopilot == "px4":
            if custom == PX4_MODES["OFFBOARD"]:
                if now - self.setpoint_at > 0.5 or self.setpoint is None:
                    return False  # PX4: setpoints must stream before OFFBOARD
                if self.in_air:
                    self._enter(now, "offboard")
            elif custom == PX4_MODES["LAND"]:
                self._land(now)
                return True
            elif custom == PX4_MODES["TAKEOFF"]:
                return False
            elif self.in_air:
                self._enter(now, "hold")
            self._set_mode(now, custom)
            return True
        if custom not in ARDUPILOT_MODES.values():
            return False
        if custom == ARDUPILOT_MODES["LAND"]:
            self._land(now)
            return True
        self._set_mode(now, custom)
        if self.in_air and self.behaviour != "takeoff":
            self._enter(now, "hold")
        return True

    def _land(self, now: float) -> None:
        if self.in_air:
            self.hold_q = self.q.copy()
            self.behaviour = "land"
            self._event(now, "land")
        self._set_mode(now, self._mode("LAND"))

    def _disarm(self, now: float) -> None:
        if self.armed:
            self.armed = False
            self._due[0] = 0.0
            self._event(now, "disarmed")
        self.behaviour = "ground"
        self.v[:] = 0.0

    # ------------------------------------------------------------------ physics
    def _pd(self, q_sp: np.ndarray, v_ff: np.ndarray) -> np.ndarray:
        lim = self.limits
        return lim.pos_gain * lim.vel_gain * (q_sp - self.q) + lim.vel_gain * (v_ff - self.v)

    def _offboard_accel(self, now: float) -> np.ndarray | None:
        """The setpoint's acceleration, None when the offboard stream is lost."""
        loss_s = 1.0 if self.autopilot == "px4" else 3.0
        if self.setpoint is None or now - self.setpoint_at > loss_s:
            return None
        mask, pos, vel, acc = self.setpoint
        a_ff = acc if not mask & _IGNORE_ACC else np.zeros(3)
        v_sp = vel if not mask & _IGNORE_VEL else np.zeros(3)
        if not mask & _IGNORE_POS:
            return self._pd(pos, v_sp) + a_ff
        if not mask & _IGNORE_VEL:
            return self.limits.vel_gain * (v_sp - self.v) + a_ff
        return a_ff

    def step(self, dt: float, now: float) -> None:
        lim = self.limits
        if self.behaviour == "offboard" or (self.autopilot == "ardupilot" and self.behaviour == "hold"
                                            and self.custom_mode == ARDUPILOT_MODES["GUIDED"]):
            a = self._offboard_accel(now)
            if a is None:
                if self.behaviour == "offboard":  # the offboard stream stopped: failsafe hold
                    self._enter(now, "hold")
                    self._set_mode(now, self._hold_mode())
                a = self._pd(self.hold_q, np.zeros(3))
            elif self.behaviour == "hold":
                self._enter(now, "offboard")
        elif self.behaviour in ("hold", "takeoff"):
            a = self._pd(self.hold_q, np.zeros(3))
            if self.behaviour == "takeoff" and abs(self.q[2] - self.hold_q[2]) < 0.1 and abs(self.v[2]) < 0.2:
                self._enter(now, "hold")
                if self.autopilot == "px4":
                    self._set_mode(now, PX4_MODES["LOITER"])
        elif self.behaviour == "land":
            a = self._pd(np.array([self.hold_q[0], self.hold_q[1], self.q[2]]), np.array([0, 0, lim.land_speed_mps]))
        else:
            self.v[:] = 0.0
            self.a[:] = 0.0
            return
        h = float(np.hypot(a[0], a[1]))
        if h > lim.max_accel_mps2:
            a[:2] *= lim.max_accel_mps2 / h
        a[2] = float(np.clip(a[2], -lim.max_vaccel_mps2, lim.max_vaccel_mps2))
        q, v = integrate(self.q, self.v, a, dt)
        h = float(np.hypot(v[0], v[1]))
        if h > lim.max_speed_mps:
            v[:2] *= lim.max_speed_mps / h
        v[2] = float(np.clip(v[2], -lim.max_climb_mps, lim.max_climb_mps))
        ground = -0.0  # the local origin is on the ground
        if q[2] >= ground and self.behaviour == "land":
            q[2], v[:] = ground, 0.0
            self._disarm(now)
            self._enter(now, "ground")
        elif q[2] > ground:
            q[2], v[2] = ground, min(0.0, v[2])
        self.q, self.v, self.a = q, v, a

    # ------------------------------------------------------------------ telemetry
    def _boot_ms(self, now: float) -> int:
        return int((now - self.t0) * 1000) & 0xFFFFFFFF

    def _global(self) -> tuple[int, int, int]:
        shared = self.q + self.start_ned_m
        lat = HOME_LAT_DEG + math.degrees(shared[0] / EARTH_R_M)
        lon = HOME_LON_DEG + math.degrees(shared[1] / (EARTH_R_M * math.cos(math.radians(HOME_LAT_DEG))))
        return int(lat * 1e7), int(lon * 1e7), int((HOME_ALT_M - shared[2]) * 1000)

    def _home(self) -> mavlink.MAVLink_message:
        saved = self.q
        self.q = np.zeros(3)
        lat, lon, alt = self._global()
        self.q = saved
        return self.mav.home_position_encode(lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    def _version(self) -> mavlink.MAVLink_message:
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
        return self.mav.autopilot_version_encode(caps, 0x010F0000, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                 self.sysid)

    def _one(self, mid: int, now: float):
        if mid == 0:
            base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            ap = mavlink.MAV_AUTOPILOT_PX4 if self.autopilot == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            status = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
            return self.mav.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, ap, base, self.custom_mode, status)
        if mid == 1:
            bits = mavlink.MAV_SYS_STATUS_PREARM_CHECK | 0b111  # gyro, accel, mag
            return self.mav.sys_status_encode(bits, bits, bits, 100, 12600, 500, 90, 0, 0, 0, 0, 0, 0)
        if mid == 245:
            landed = {"ground": 1, "takeoff": 3, "land": 4}.get(self.behaviour, 2)
            return self.mav.extended_sys_state_encode(0, landed)
        if mid == 32:
            return self.mav.local_position_ned_encode(self._boot_ms(now), *self.q.tolist(), *self.v.tolist())
        if mid == 30:
            return self.mav.attitude_encode(self._boot_ms(now), float(self.a[1]) / 20.0, -float(self.a[0]) / 20.0,
                                            0.0, 0.0, 0.0, 0.0)
        if mid == 33:
            lat, lon, alt = self._global()
            rel = int(-self.q[2] * 1000)
            vel = [int(x * 100) for x in self.v]
            return self.mav.global_position_int_encode(self._boot_ms(now), lat, lon, alt, rel, *vel, 0)
        if mid == 242:
            return self._home()
        return None

    def due(self, now: float) -> list:
        """Telemetry due at ``now`` (each stream at its interval)."""
        out = []
        for mid, every in self.intervals.items():
            if now >= self._due.get(mid, 0.0):
                self._due[mid] = now + every
                msg = self._one(mid, now)
                if msg is not None:
                    out.append(msg)
        return out


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, fleet: "Fleet", v: SimVehicle) -> None:
        self.fleet, self.v = fleet, v
        self.transport: asyncio.DatagramTransport | None = None
        self.peer: tuple[str, int] | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        if not self.v.alive:
            return
        self.peer = addr
        now = self.fleet.clock()
        try:
            msgs = self.v.mav.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some corrupt frames even when robust
            self.v.bad_data += 1
            return
        for msg in msgs:
            for reply in self.v.handle(msg, now):
                self.send(reply)

    def send(self, msg) -> None:
        if self.transport is None or not self.v.alive:
            return
        data = msg.pack(self.v.mav)
        for addr in {self.fleet.gcs_addr(self.v.index), self.peer} - {None}:
            self.transport.sendto(data, addr)


class Fleet:
    """The vehicles of a fleet on 127.0.0.1, stepped at ``physics_hz`` on the running loop."""

    def __init__(self, starts_ned_m: np.ndarray, *, gcs_port: int | None = 14540, listen_port: int = 0,
                 autopilot: Literal["px4", "ardupilot"] = "px4", limits: VehicleLimits | None = None,
                 telemetry_hz: float = 50.0, physics_hz: float = 100.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.clock = clock
        self.gcs_port, self.listen_port = gcs_port, listen_port
        self.physics_hz = physics_hz
        self.vehicles = [SimVehicle(i, np.asarray(s, dtype=float), autopilot, limits or VehicleLimits(), telemetry_hz)
                         for i, s in enumerate(starts_ned_m)]
        self._eps: list[_Endpoint] = []
        self._task: asyncio.Task | None = None

    def gcs_addr(self, i: int) -> tuple[str, int] | None:
        return ("127.0.0.1", self.gcs_port + i) if self.gcs_port else None

    def ports(self) -> list[int]:
        """The UDP port each vehicle listens on."""
        return [ep.transport.get_extra_info("sockname")[1] for ep in self._eps]

    def shared_ned(self) -> np.ndarray:
        """(n, 3) positions in the fleet's shared NED frame [m]."""
        return np.array([v.q + v.start_ned_m for v in self.vehicles])

    def velocities_ned(self) -> np.ndarray:
        return np.array([v.v for v in self.vehicles])

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        for v in self.vehicles:
            port = self.listen_port + v.index if self.listen_port else 0
            _, ep = await loop.create_datagram_endpoint(lambda v=v: _Endpoint(self, v), local_addr=("127.0.0.1", port))
            self._eps.append(ep)
        self._task = asyncio.create_task(self._run())

    async def _run(self) -> None:
        period = 1.0 / self.physics_hz
        last = self.clock()
        nxt = last
        while True:
            nxt += period
            await asyncio.sleep(max(0.0, nxt - self.clock()))
            now = self.clock()
            dt = min(now - last, 0.05)  # a stalled loop does not teleport the vehicles
            last = now
            if now - nxt > 0.5:
                nxt = now
            for v, ep in zip(self.vehicles, self._eps):
                v.step(dt, now)
                for msg in v.due(now):
                    ep.send(msg)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        for ep in self._eps:
            if ep.transport is not None:
                ep.transport.close()

    async def __aenter__(self) -> "Fleet":
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()
