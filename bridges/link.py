"""One MAVLink vehicle over pymavlink, bridged into asyncio.

pymavlink blocks, so a reader thread takes messages off the connection and hands them to the
loop with ``call_soon_threadsafe`` (with the ``perf_counter`` time they arrived); everything
else, sending included, runs on the loop. Messages from another system id than the vehicle's
are counted (``wrong_sysid``) and ignored; bytes that do not parse are counted (``malformed``)
and never stop the reader.

The verbs (arm, takeoff, land, hold, the mode switches) send a COMMAND_LONG and wait for its
COMMAND_ACK; a refusal or no answer is a `VehicleError` with one line saying which.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import re
import threading
import time
from collections import Counter
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from agent.runtime.transport import Wake  # noqa: E402

__all__ = ["VehicleLink", "VehicleError", "ConnectionStringError", "open_connection", "PX4", "ARDUPILOT",
           "MASK_ACCEL", "MASK_VELOCITY", "MASK_POSITION"]

log = logging.getLogger("swarm.bridge.link")

MASK_ACCEL = 0x0C3F
"""SET_POSITION_TARGET_LOCAL_NED type_mask 3135: acceleration only (position, velocity, yaw and
yaw rate ignored)."""
MASK_VELOCITY = 0x0DC7
"""3527: velocity only (position, acceleration, yaw and yaw rate ignored)."""
MASK_POSITION = 0x0DF8
"""3576: position only (velocity, acceleration, yaw and yaw rate ignored): the hold setpoint."""

PX4 = {"OFFBOARD": (6, 0), "LOITER": (4, 3), "LAND": (4, 6)}
"""PX4 (main, sub) modes for MAV_CMD_DO_SET_MODE (custom_mode = main << 16 | sub << 24)."""
ARDUPILOT = {"GUIDED": 4, "LOITER": 5, "LAND": 9, "BRAKE": 17}
"""ArduPilot copter custom modes."""

_PREFIXES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


class VehicleError(RuntimeError):
    """The vehicle cannot be reached or refused a verb (one line)."""


class ConnectionStringError(ValueError):
    """A --vehicle string that pymavlink cannot open (a user mistake: exit 2)."""


def open_connection(conn: str, source_system: int):
    """A pymavlink connection; ConnectionStringError / VehicleError with one line on failure."""
    serial = conn.startswith("/dev/") or conn.upper().startswith("COM") or re.match(r"^[\w./-]+,\d+$", conn)
    if not conn.startswith(_PREFIXES) and not serial:
        raise ConnectionStringError(
            f"--vehicle {conn!r}: not a pymavlink connection string (udpin:HOST:PORT, udpout:HOST:PORT, "
            "tcp:HOST:PORT, tcpin:HOST:PORT or a serial device such as /dev/ttyUSB0,57600)")
    if not serial and not re.match(r"^[a-z]+:[^:]+:\d+$", conn):
        raise ConnectionStringError(f"--vehicle {conn!r}: expected KIND:HOST:PORT, e.g. udpin:127.0.0.1:14540")
    device, baud = (conn.split(",", 1) + ["57600"])[:2] if serial else (conn, "57600")
    try:
        return mavutil.mavlink_connection(device, baud=int(baud), source_system=source_system,
                                          source_component=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER,
                                          dialect="common", autoreconnect=False, retries=1)
    except OSError as exc:
        raise VehicleError(f"--vehicle {conn!r}: cannot open: {exc.strerror or exc}") from None
    except Exception as exc:  # pymavlink raises a variety (SerialException, gaierror ...)
        raise VehicleError(f"--vehicle {conn!r}: cannot open: {exc}") from None


class VehicleLink:
    """The bridge's side of one vehicle: latest telemetry, counters, verbs."""

    def __init__(self, conn: str, *, sysid: int, compid: int = 1, gcs_sysid: int = 255,
                 autopilot: str = "px4", command_timeout_s: float = 3.0,
                 on_message: Callable[[object, float], None] | None = None) -> None:
        self.conn_str = conn
        self.want_sysid, self.compid = sysid, compid
        self.gcs_sysid = gcs_sysid
        self.autopilot = autopilot
        self.command_timeout_s = command_timeout_s
        self.on_message = on_message
        self.sysid = sysid
        self.counts: Counter[str] = Counter()
        self.latest: dict[str, object] = {}
        self.latest_at: dict[str, float] = {}
        """Message type -> perf_counter time it arrived."""
        self.heard_sysids: set[int] = set()
        self.heartbeat_at = -math.inf
        self._acks: dict[int, asyncio.Future] = {}
        self._wake = Wake()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self.m = None

    # ------------------------------------------------------------------ lifecycle
    def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        self.m = open_connection(self.conn_str, self.gcs_sysid)
        self._thread = threading.Thread(target=self._reader, name="mavlink-reader", daemon=True)
        self._thread.start()
        self.send_heartbeat()  # udpout / tcp peers learn where we are

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.m is not None:
            try:
                self.m.close()
            except Exception:
                pass

    def _reader(self) -> None:
        m = self.m
        while not self._stop.is_set():
            try:
                msg = m.recv_match(blocking=True, timeout=0.2)
            except Exception as exc:  # a corrupt frame pymavlink did not absorb, a closed socket
                if self._stop.is_set():
                    return
                self._loop.call_soon_threadsafe(self._count, "malformed")
                log.debug("mavlink read: %s", exc)
                time.sleep(0.01)
                continue
            if msg is None:
                continue
            at = time.perf_counter()
            try:
                self._loop.call_soon_threadsafe(self._deliver, msg, at)
            except RuntimeError:  # loop closed
                return

    def _count(self, what: str) -> None:
        self.counts[what] += 1

    def _deliver(self, msg, at: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counts["malformed"] += 1
            return
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT" and msg.type != mavlink.MAV_TYPE_GCS and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
            self.heard_sysids.add(src)
            if self.want_sysid == 0 and self.sysid == 0:
                self.sysid = src
        if src != self.sysid or (self.sysid == 0):
            if src != self.gcs_sysid:
                self.counts["wrong_sysid"] += 1
            return
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                return
            self.heartbeat_at = at
        elif kind == "COMMAND_ACK":
            fut = self._acks.get(msg.command)
            if fut is not None and not fut.done() and msg.result != mavlink.MAV_RESULT_IN_PROGRESS:
                fut.set_result(msg.result)
        self.latest[kind] = msg
        self.latest_at[kind] = at
        self.counts[f"rx_{kind}"] += 1
        self._wake.set()
        if self.on_message is not None:
            self.on_message(msg, at)

    # ------------------------------------------------------------------ waiting
    async def wait_for(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        return await self._wake.until(pred, timeout_s, clock=time.perf_counter, poll_s=0.25)

    async def wait_heartbeat(self, timeout_s: float) -> None:
        end = time.perf_counter() + timeout_s
        while time.perf_counter() < end:
            if await self.wait_for(lambda: self.heartbeat_at > -math.inf, min(1.0, end - time.perf_counter())):
                return
            self.send_heartbeat()
        others = sorted(self.heard_sysids - {self.sysid})
        if others:
            raise VehicleError(f"--vehicle {self.conn_str!r}: heartbeats from system id {others}, none from the "
                               f"expected vehicle.system_id = {self.want_sysid}")
        raise VehicleError(f"--vehicle {self.conn_str!r}: no heartbeat from a vehicle within {timeout_s:g} s "
                           f"(unreachable, wrong port, or not a MAVLink vehicle; {self.counts['malformed']} "
                           "unparsable messages)")

    def heartbeat_age(self) -> float:
        return time.perf_counter() - self.heartbeat_at

    # ------------------------------------------------------------------ sending
    def send_heartbeat(self) -> None:
        self.m.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                  mavlink.MAV_STATE_ACTIVE)

    def setpoint(self, mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0)) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (frame LOCAL_NED) to the vehicle."""
        t_ms = int(time.monotonic() * 1000) & 0xFFFFFFFF
        self.m.mav.set_position_target_local_ned_send(t_ms, self.sysid, self.compid, mavlink.MAV_FRAME_LOCAL_NED,
                                                      mask, *map(float, pos), *map(float, vel), *map(float, acc),
                                                      0.0, 0.0)
        self.counts["setpoints"] += 1

    async def command(self, cmd: int, *params: float, what: str, accept_in_progress: bool = False) -> None:
        """COMMAND_LONG and its COMMAND_ACK (resent up to 3 times); VehicleError unless accepted."""
        p = list(params) + [0.0] * (7 - len(params))
        loop = asyncio.get_running_loop()
        for attempt in range(3):
            fut = loop.create_future()
            self._acks[cmd] = fut
            self.m.mav.command_long_send(self.sysid, self.compid, cmd, attempt, *p)
            try:
                result = await asyncio.wait_for(fut, self.command_timeout_s)
            except TimeoutError:
                continue
            finally:
                self._acks.pop(cmd, None)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                return
            name = mavlink.enums["MAV_RESULT"][result].name if result in mavlink.enums["MAV_RESULT"] else result
            raise VehicleError(f"vehicle {self.sysid} refused {what}: {name}")
        raise VehicleError(f"vehicle {self.sysid}: no COMMAND_ACK for {what} within "
                           f"{3 * self.command_timeout_s:g} s")

    def request_interval(self, msg_id: int, hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL without waiting for the ack (not every vehicle answers)."""
        self.m.mav.command_long_send(self.sysid, self.compid, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                     msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def set_param(self, name: str, value: float) -> None:
        self.m.mav.param_set_send(self.sysid, self.compid, name.encode(), float(value),
                                  mavlink.MAV_PARAM_TYPE_REAL32)

    async def set_mode(self, name: str) -> None:
        flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self.autopilot == "px4":
            main, sub = PX4[name]
            await self.command(mavlink.MAV_CMD_DO_SET_MODE, flags, main, sub, what=f"mode {name}")
        else:
            await self.command(mavlink.MAV_CMD_DO_SET_MODE, flags, ARDUPILOT[name], what=f"mode {name}")

    # ------------------------------------------------------------------ verbs
    @property
    def armed(self) -> bool:
        hb = self.latest.get("HEARTBEAT")
        return bool(hb is not None and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def landed(self) -> bool:
        ext = self.latest.get("EXTENDED_SYS_STATE")
        return ext is not None and ext.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND

    async def arm(self) -> None:
        if self.autopilot == "ardupilot":
            await self.set_mode("GUIDED")  # ArduPilot copter takes off from GUIDED
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, what="arm")

    async def disarm(self) -> None:
        await self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, what="disarm")

    async def takeoff(self, alt_m: float, timeout_s: float) -> None:
        """Take off to ``alt_m`` above home and wait until there (LOCAL_POSITION_NED z)."""
        if self.autopilot == "px4":
            self.set_param("MIS_TAKEOFF_ALT", alt_m)  # PX4 takes NaN altitude as MIS_TAKEOFF_ALT
            await asyncio.sleep(0.1)
            await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, math.nan, math.nan, math.nan, math.nan,
                               what="takeoff")
        else:
            await self.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m, what="takeoff")

        def high() -> bool:
            lp = self.latest.get("LOCAL_POSITION_NED")
            return lp is not None and -lp.z >= 0.9 * alt_m

        if not await self.wait_for(high, timeout_s):
            raise VehicleError(f"vehicle {self.sysid}: did not reach {alt_m:g} m within {timeout_s:g} s")

    async def land(self, timeout_s: float = 60.0) -> None:
        await self.command(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan, what="land")
        if not await self.wait_for(lambda: self.landed or not self.armed, timeout_s):
            raise VehicleError(f"vehicle {self.sysid}: not landed within {timeout_s:g} s")

    async def hold(self) -> None:
        """The autopilot's own position hold (PX4 AUTO.LOITER, ArduPilot LOITER)."""
        await self.set_mode("LOITER")
