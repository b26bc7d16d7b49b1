"""One Crazyflie over cflib, bridged into asyncio.

cflib runs its own threads (the link driver's reader, the incoming-packet handler, the param
updater); its callbacks (connection, log data) are handed to the loop with
``call_soon_threadsafe``. Sending (setpoints, extpos, high-level commands) is done from the loop:
cflib's ``send_packet`` takes a lock and queues or writes one datagram, it does not wait.

Connection: ``open_link`` -> protocol version -> log TOC -> memories -> param TOC -> every
param value (``fully_connected``); TOCs are cached by CRC in ``cache_dir`` (cflib's rw_cache),
so the second connection skips the download. Every packet received marks the link alive
(``last_rx``): the bridge reports the link lost when nothing arrives for a while.
"""

from __future__ import annotations

import asyncio
import logging
import os
import time
from collections import Counter
from typing import Callable

import cflib.crtp
from cflib.crazyflie import Crazyflie
from cflib.crazyflie.log import LogConfig

__all__ = ["CfLink", "CfLinkError", "STATE_VARS"]

log = logging.getLogger("swarm.bridge.cflink")

STATE_VARS = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
              "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz")
PM_VARS = (("pm.vbat", "float"), ("supervisor.info", "uint16_t"))
_drivers = [False]


class CfLinkError(RuntimeError):
    """The Crazyflie cannot be reached or refused a step (one line)."""


class CfLink:
    def __init__(self, uri: str, *, cache_dir: str | None = None,
                 on_state: Callable[[dict, float], None] | None = None,
                 on_pm: Callable[[dict, float], None] | None = None,
                 on_lost: Callable[[str], None] | None = None) -> None:
        self.uri = uri
        self.cache_dir = os.path.expanduser(cache_dir) if cache_dir else None
        self.on_state, self.on_pm, self.on_lost = on_state, on_pm, on_lost
        self.cf: Crazyflie | None = None
        self.counts: Counter[str] = Counter()
        self.last_rx = -1.0
        """time.monotonic() of the last packet from the Crazyflie (written on cflib's thread)."""
        self.lost = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._logs: list[LogConfig] = []

    # ------------------------------------------------------------------ connection
    async def connect(self, timeout_s: float) -> None:
        if not _drivers[0]:
            cflib.crtp.init_drivers()
            _drivers[0] = True
        self._loop = loop = asyncio.get_running_loop()
        done: asyncio.Future = loop.create_future()

        def settle(exc: BaseException | None) -> None:
            if not done.done():
                done.set_exception(exc) if exc is not None else done.set_result(None)

        if self.cache_dir:
            # cflib makes the folder after checking that it is missing: bridges started together
            # with one cache folder raced there (FileExistsError). It exists before cflib looks.
            os.makedirs(self.cache_dir, exist_ok=True)
        cf = self.cf = Crazyflie(rw_cache=self.cache_dir) if self.cache_dir else Crazyflie()
        cf.fully_connected.add_callback(lambda uri: loop.call_soon_threadsafe(settle, None))
        cf.connection_failed.add_callback(lambda uri, msg: loop.call_soon_threadsafe(
            settle, CfLinkError(f"{uri}: connection failed: {str(msg).splitlines()[0] if msg else '?'}")))
        cf.connection_lost.add_callback(lambda uri, msg: loop.call_soon_threadsafe(self._lost, str(msg)))
        cf.packet_received.add_callback(self._rx)
        cf.open_link(self.uri)
        try:
            async with asyncio.timeout(timeout_s):
                await done
        except TimeoutError:
            self.close()
            raise CfLinkError(f"{self.uri}: no complete connection (link, TOCs, parameters) within {timeout_s:g} s "
                              f"({self.counts['rx']} packets heard)") from None
        except CfLinkError:
            self.close()
            raise

    def _rx(self, pk) -> None:  # cflib's thread: two plain stores
        self.last_rx = time.monotonic()
        self.counts["rx"] += 1

    def _lost(self, msg: str) -> None:
        if not self.lost:
            self.lost = True
            log.error("crazyflie %s: link lost: %s", self.uri, msg.splitlines()[0] if msg else "")
            if self.on_lost is not None:
                self.on_lost(msg)

    def set_param(self, name: str, value) -> None:
        try:
            self.cf.param.set_value(name, str(value))
        except (KeyError, AttributeError) as exc:
            raise CfLinkError(f"{self.uri}: parameter {name}: {exc}") from None
        self.counts["params_set"] += 1

    def has_param(self, name: str) -> bool:
        return self.cf.param.toc.get_element_by_complete_name(name) is not None

    def start_logs(self, state_ms: int = 10, pm_ms: int = 100) -> None:
        """stateEstimate.{x,y,z,vx,vy,vz} every ``state_ms``, pm.vbat + supervisor.info every ``pm_ms``."""
        st = LogConfig("swarm_state", state_ms)
        for v in STATE_VARS:
            st.add_variable(v, "float")
        pm = LogConfig("swarm_pm", pm_ms)
        for v, t in PM_VARS:
            pm.add_variable(v, t)
        for conf, cb in ((st, self.on_state), (pm, self.on_pm)):
            try:
                self.cf.log.add_config(conf)
            except (KeyError, AttributeError) as exc:
                raise CfLinkError(f"{self.uri}: log block {conf.name}: {exc}") from None
            if cb is not None:
                conf.data_received_cb.add_callback(self._handoff(cb))
            conf.start()
            self._logs.append(conf)

    def _handoff(self, cb):
        loop = self._loop

        def on_data(ts, data, conf) -> None:
            try:
                loop.call_soon_threadsafe(cb, data, time.perf_counter())
            except RuntimeError:  # loop closed
                pass
        return on_data

    # ------------------------------------------------------------------ sending
    def arm(self, on: bool = True) -> None:
        self.cf.supervisor.send_arming_request(on)

    def takeoff(self, z_m: float, duration_s: float) -> None:
        self.cf.high_level_commander.takeoff(z_m, duration_s)

    def land(self, duration_s: float) -> None:
        self.cf.high_level_commander.land(0.0, duration_s)

    def go_to(self, pos_cf, duration_s: float) -> None:
        self.cf.high_level_commander.go_to(float(pos_cf[0]), float(pos_cf[1]), float(pos_cf[2]), 0.0, duration_s)

    def hl_stop(self) -> None:
        self.cf.high_level_commander.stop()

    def stop_motors(self) -> None:
        """The generic commander's stop setpoint: motors off (after a landing)."""
        self.cf.commander.send_stop_setpoint()

    def notify_setpoint_stop(self) -> None:
        self.cf.commander.send_notify_setpoint_stop()

    def full_state(self, pos, vel, acc) -> None:
        self.cf.commander.send_full_state_setpoint([float(x) for x in pos], [float(x) for x in vel],
                                                   [float(x) for x in acc], [0.0, 0.0, 0.0, 1.0], 0.0, 0.0, 0.0)

    def velocity(self, vel) -> None:
        self.cf.commander.send_velocity_world_setpoint(float(vel[0]), float(vel[1]), float(vel[2]), 0.0)

    def extpos(self, pos) -> None:
        self.cf.extpos.send_extpos(float(pos[0]), float(pos[1]), float(pos[2]))

    def close(self) -> None:
        cf, self.cf = self.cf, None
        if cf is None:
            return
        for conf in self._logs:
            try:
                conf.stop()
            except Exception:  # the link may be gone already
                pass
        try:
            cf.close_link()
        except Exception as exc:  # a driver that failed half-way
            log.debug("close_link: %s", exc)
