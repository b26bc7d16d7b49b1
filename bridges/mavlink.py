"""`swarm-bridge mavlink`: one MAVLink vehicle as agent ``id`` of a realtime swarm.

Vehicle -> agent: every LOCAL_POSITION_NED becomes an ``Obs`` on ``agent/<id>/obs`` in the world
frame (bridges/frames.py), numbered with the shared wall-clock tick (agent.core.clock.wall_tick),
at most one per tick, with ``links`` empty (a realtime node picks its neighbours by range from
the states it hears), the freshest ``target/<m>`` poses and the configured obstacles in range.

Agent -> vehicle: each ``Cmd`` on ``agent/<id>/cmd`` that passes bridges/safety.py ``check_cmd``
becomes a SET_POSITION_TARGET_LOCAL_NED at once (acceleration, type mask 3135, or velocity
integrated from u, 3527), limited by ``limit_accel``; between commands the last one is streamed
at ``vehicle.setpoint_hz``. Refusals and limits are counted and reported in ``BridgeStatus`` on
``bridge/<id>/status`` and in the exit summary.

Failsafe: no fresh command for ``safety.cmd_timeout_s``, or the agent's liveliness token gone
(a killed agent's session drops at once) -> brake (velocity 0), then hold the position once
slower than ``safety.hold_speed_mps``; fresh commands resume the flight. Vehicle heartbeat lost
for ``vehicle.heartbeat_timeout_s`` -> obs stop (the agent's neighbours drop it as stale), the
bridge's liveliness token ``bridge/<id>/alive`` is withdrawn and the state is ``gone``.

Lifecycle: heartbeat -> (arm -> takeoff) -> setpoints streaming -> OFFBOARD (PX4) or GUIDED
(ArduPilot) -> fly until ``ctl`` stop, SIGINT/SIGTERM or ``--duration`` -> land or hold.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import Counter, deque
from typing import Callable

import numpy as np

from agent import protocol as proto
from agent.core.clock import wall_tick
from agent.runtime.transport import Transport

from bridges.config import BridgeConfig
from bridges.intake import CommandIntake
from bridges.link import MASK_ACCEL, MASK_POSITION, MASK_VELOCITY, VehicleError, VehicleLink
from bridges.safety import limit_accel

__all__ = ["MavlinkBridge", "percentiles", "local_position"]

log = logging.getLogger("swarm.bridge")

TARGET_FRESH_S = 1.0
"""A target pose older than this is left out of the obs."""


def local_position(msg) -> tuple[np.ndarray, np.ndarray] | str:
    """(position, velocity) [m, m/s; NED] of a LOCAL_POSITION_NED, or why it is refused:
    ``nonfinite_position`` (NaN/inf) or ``out_of_bounds_position`` (beyond protocol.MAX_ABS_PHYS)."""
    ned_q, ned_v = np.array([msg.x, msg.y, msg.z], dtype=float), np.array([msg.vx, msg.vy, msg.vz], dtype=float)
    if not (np.isfinite(ned_q).all() and np.isfinite(ned_v).all()):
        return "nonfinite_position"
    if max(np.abs(ned_q).max(), np.abs(ned_v).max()) > proto.MAX_ABS_PHYS:
        return "out_of_bounds_position"
    return ned_q, ned_v


def percentiles(values, qs=(50, 99)) -> dict[str, float]:
    if not values:
        return {"n": 0}
    arr = np.asarray(values, dtype=float) * 1000.0
    out = {f"p{q}": round(float(np.percentile(arr, q)), 2) for q in qs}
    out["max"] = round(float(arr.max()), 2)
    out["n"] = len(arr)
    return out


class MavlinkBridge(CommandIntake):
    def __init__(self, cfg: BridgeConfig, agent_id: int, run: str, link: VehicleLink, tr: Transport, *,
                 wall: Callable[[], float] = time.time, clock: Callable[[], float] = time.perf_counter) -> None:
        self.cfg, self.id, self.run_id, self.link, self.tr = cfg, agent_id, run, link, tr
        self.wall, self.clock = wall, clock
        self.frame = cfg.frame_map
        self.limits = cfg.limits
        self.dim = cfg.swarm.dim
        self.state = "connecting"
        self.refused: Counter[str] = Counter()
        self.limited: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self.latency: deque[float] = deque(maxlen=20000)
        self.internal: deque[float] = deque(maxlen=20000)
        self._obs_in: dict[int, tuple[float, float]] = {}
        """tick -> (vehicle message arrival, obs published) [perf_counter s]."""
        self._last_obs_tick = -1
        self._cmd: proto.Cmd | None = None
        self._cmd_at = -math.inf
        self._cmd_tick = -1
        self._fresh = asyncio.Event()
        self._agent_alive = False
        self._agent_gone_at = -math.inf
        self._targets: dict[int, tuple[float, proto.TargetPose]] = {}
        self._stop = asyncio.Event()
        self._pos_w = np.zeros(3)
        self._vel_w = np.zeros(3)
        self._hold_ned: np.ndarray | None = None
        self._ned_q = np.zeros(3)
        self._v_sp: np.ndarray | None = None
        self._sp_at = clock()
        self._failsafe_since = -math.inf
        self.failsafe_s = -1.0
        self._token = None
        self.alt_sp_m = cfg.vehicle.takeoff_alt_m
        self.flying = False
        """True once the bridge streams the agent's setpoints (after the mode switch)."""
        self._streaming = False
        """The setpoint and status loops run (ended by this flag, not only by a cancel)."""
        self._lost = False
        """The vehicle's heartbeat is lost: nothing is sent, the state is ``gone``."""
        self._was_flying = False
        self._reported_back = False
        link.on_message = self._on_vehicle

    # ------------------------------------------------------------------ inbound
    def _on_vehicle(self, msg, at: float) -> None:
        if msg.get_type() != "LOCAL_POSITION_NED":
            return
        got = local_position(msg)
        if isinstance(got, str):
            self.counts[got] += 1
            return
        ned_q, ned_v = got
        self._pos_w, self._vel_w = self.frame.pos_to_world(ned_q), self.frame.vec_to_world(ned_v)
        self._ned_q = ned_q
        if not self.flying:
            return
        now_w = self.wall()
        tick = wall_tick(self.cfg.swarm.dt_s, now_w)
        if tick <= self._last_obs_tick:
            return
        self._last_obs_tick = tick
        d = self.dim
        obs = proto.Obs(tick, self.id, now_w, self._pos_w[:d].tolist(), self._vel_w[:d].tolist(), [],
                        self._targets_seen(now_w), self._obstacles_seen())
        self.tr.put(proto.obs_key(self.run_id, self.id), proto.encode(obs))
        self.counts["obs"] += 1
        self._obs_in[tick] = (at, self.clock())
        if len(self._obs_in) > 256:
            for k in sorted(self._obs_in)[:128]:
                del self._obs_in[k]

    def _targets_seen(self, now_w: float) -> list[proto.TargetSeen]:
        out = []
        rng = self.cfg.swarm.target_range_m
        for m, (at, tp) in sorted(self._targets.items()):
            if now_w - at > TARGET_FRESH_S or len(tp.pos_m) != self.dim:
                continue
            if math.dist(tp.pos_m, self._pos_w[:self.dim]) <= rng:
                out.append(proto.TargetSeen(m, tp.pos_m, tp.vel_mps))
        return out

    def _obstacles_seen(self) -> list[proto.ObstacleSeen]:
        rng = self.cfg.swarm.obstacle_range_m
        return [proto.ObstacleSeen(o.center_m, o.radius_m) for o in self.cfg.obstacles
                if math.dist(o.center_m, self._pos_w[:self.dim]) - o.radius_m <= rng]

    # ------------------------------------------------------------------ setpoints
    def _vertical_accel(self) -> float:
        """World-frame z acceleration holding the flight height (dim 2)."""
        g = self.cfg.vehicle.alt_gain_per_s
        return g * g * (self.alt_sp_m - self._pos_w[2]) - 2.0 * g * self._vel_w[2]

    def _send_cmd(self, u: np.ndarray) -> None:
        d = self.dim
        a, acted = limit_accel(u, self._pos_w[:d], self._vel_w[:d], self.limits)
        for rule in acted:
            self.limited[rule] += 1
        a3 = np.zeros(3)
        a3[:d] = a
        if d == 2:
            a3[2] = self._vertical_accel()
        else:
            s = self.cfg.safety
            z, vz = self._pos_w[2], self._vel_w[2]
            amax = self.limits.max_accel_mps2
            if z + min(vz, 0.0) * abs(vz) / (2 * amax) <= s.alt_min_m and a3[2] < amax:
                a3[2] = amax
                self.limited["altitude"] += 1
            elif z + max(vz, 0.0) * vz / (2 * amax) >= s.alt_max_m and a3[2] > -amax:
                a3[2] = -amax
                self.limited["altitude"] += 1
        now = self.clock()
        if self.cfg.vehicle.setpoint == "accel":
            self.link.setpoint(MASK_ACCEL, acc=self.frame.vec_to_ned(a3))
        else:
            if self._v_sp is None:
                self._v_sp = self._vel_w.copy()
            dt = min(max(now - self._sp_at, 0.0), 0.2)
            self._v_sp = self._v_sp + a3 * dt
            self._v_sp[:d] = np.clip(self._v_sp[:d], self._vel_w[:d] - 1.0, self._vel_w[:d] + 1.0)  # anti-windup
            speed = float(np.linalg.norm(self._v_sp[:d]))
            if speed > self.limits.max_speed_mps:
                self._v_sp[:d] *= self.limits.max_speed_mps / speed
            if d == 2:
                self._v_sp[2] = self.cfg.vehicle.alt_gain_per_s * (self.alt_sp_m - self._pos_w[2])
            self.link.setpoint(MASK_VELOCITY, vel=self.frame.vec_to_ned(self._v_sp))
        self._sp_at = now
        self.counts["setpoints"] += 1

    def _brake_or_hold(self) -> None:
        """Failsafe: velocity 0 until slow, then hold where it stopped."""
        speed = float(np.linalg.norm(self._vel_w[:self.dim]))
        if self._hold_ned is None and speed < self.cfg.safety.hold_speed_mps:
            self._hold_ned = self._ned_q.copy()
            if self.dim == 2:
                self._hold_ned[2] = self.frame.pos_to_ned(np.array([0.0, 0.0, self.alt_sp_m]))[2]
        if self._hold_ned is not None:
            self.link.setpoint(MASK_POSITION, pos=self._hold_ned)
        else:
            self.link.setpoint(MASK_VELOCITY, vel=(0.0, 0.0, 0.0))
        self._v_sp = None
        self._sp_at = self.clock()

    async def _stream(self) -> None:
        """The setpoint loop: a fresh command goes out at once, else every 1 / setpoint_hz."""
        period = 1.0 / self.cfg.vehicle.setpoint_hz
        timeout = self.cfg.safety.cmd_timeout_s
        while self._streaming:
            self._fresh.clear()
            try:  # not wait_for: in 3.11 it can swallow the cancel of a loop like this one
                async with asyncio.timeout(period):
                    await self._fresh.wait()
            except TimeoutError:
                pass
            if self._lost or not self._streaming:
                continue
            now = self.clock()
            fresh = self._cmd is not None and now - self._cmd_at <= timeout and self._agent_alive
            if fresh:
                if self.state == "failsafe":
                    log.warning("bridge %d: fresh commands again, flying", self.id)
                self._set_state("flying")
                self._hold_ned = None
                self._send_cmd(np.asarray(self._cmd.accel_mps2, dtype=float))
                rec = self._obs_in.pop(self._cmd.tick, None)
                if rec is not None:
                    out = self.clock()
                    self.latency.append(out - rec[0])
                    self.internal.append((rec[1] - rec[0]) + (out - self._cmd_at))
            else:
                if self.state == "flying":
                    since = max(self._cmd_at, self._agent_gone_at) if not self._agent_alive else self._cmd_at
                    self.failsafe_s = round(now - min(since, now), 3)
                    self.counts["failsafes"] += 1
                    why = "agent gone" if not self._agent_alive else f"no command for {timeout:g} s"
                    log.warning("bridge %d: failsafe (%s): brake and hold", self.id, why)
                    self._set_state("failsafe")
                elif self.state not in ("failsafe", "hold"):
                    self._set_state("hold")
                self._brake_or_hold()

    # ------------------------------------------------------------------ status
    def status(self) -> proto.BridgeStatus:
        lat = percentiles(self.latency)
        inner = percentiles(self.internal)
        lat.update({f"internal_{k}": v for k, v in inner.items() if k in ("p50", "p99")})
        counts = dict(self.counts)
        for k in ("malformed", "wrong_sysid"):
            counts[k] = self.link.counts.get(k, 0)
        return proto.BridgeStatus(self.id, self.state, self.link.sysid, dict(self.refused), dict(self.limited),
                                  counts, lat, self.failsafe_s)

    def publish_status(self) -> None:
        import msgspec

        self.tr.put(proto.bridge_status_key(self.run_id, self.id), msgspec.msgpack.encode(self.status()))

    def _set_state(self, state: str) -> None:
        if state != self.state:
            log.info("bridge %d: %s -> %s", self.id, self.state, state)
            self.state = state
            self.publish_status()

    async def _status_loop(self) -> None:
        while self._streaming:
            await asyncio.sleep(1.0)
            self.publish_status()

    def _in_control_mode(self) -> bool:
        """The vehicle still in the mode the bridge flies it in (OFFBOARD / GUIDED)."""
        hb = self.link.latest.get("HEARTBEAT")
        if hb is None:
            return False
        if self.cfg.vehicle.autopilot == "px4":
            return (hb.custom_mode >> 16) & 0xFF == 6
        return hb.custom_mode == 4

    async def _heartbeat_loop(self) -> None:
        """GCS heartbeat out at 1 Hz; the vehicle's heartbeat watched."""
        while True:
            self.link.send_heartbeat()
            age = self.link.heartbeat_age()
            if age > self.cfg.vehicle.heartbeat_timeout_s and not self._lost:
                self._lost = True
                self._was_flying, self.flying = self.flying, False
                if self._token is not None:
                    self._token.close()
                    self._token = None
                self.counts["vehicle_lost"] += 1
                log.error("bridge %d: no heartbeat from vehicle %d for %.1f s: agent %d reported gone",
                          self.id, self.link.sysid, age, self.id)
                self._set_state("gone")
            elif self._lost and age < 1.5:
                if self._was_flying and self._in_control_mode():
                    self._lost = False
                    self.flying = True
                    self._token = self.tr.declare_token(proto.bridge_alive_key(self.run_id, self.id))
                    log.warning("bridge %d: vehicle %d heard again, still in its offboard mode: resuming",
                                self.id, self.link.sysid)
                    self._set_state("hold")
                elif not self._reported_back:
                    self._reported_back = True
                    log.warning("bridge %d: vehicle %d heard again but no longer under the bridge's control; "
                                "leaving it to its own failsafe", self.id, self.link.sysid)
            await asyncio.sleep(0.25 if self._lost else 1.0)

    # ------------------------------------------------------------------ lifecycle
    def start_zenoh(self) -> None:
        r = self.run_id
        self.tr.subscribe(proto.cmd_key(r, self.id), self._on_cmd)
        self.tr.subscribe(proto.target_sub(r), self._on_target)
        self.tr.subscribe(proto.ctl_key(r), self._on_ctl)
        self.tr.watch_alive(proto.alive_key(r, self.id), self._on_alive)

    async def connect(self) -> None:
        v = self.cfg.vehicle
        self._set_state("connecting")
        await self.link.wait_heartbeat(v.connect_timeout_s)
        if v.telemetry_hz > 0:
            self.link.request_interval(32, v.telemetry_hz)
        if not await self.link.wait_for(lambda: "LOCAL_POSITION_NED" in self.link.latest, 5.0):
            raise VehicleError(f"vehicle {self.link.sysid} sends no LOCAL_POSITION_NED (no local position "
                               "estimate: check the EKF origin / mocap feed)")

    async def take_off(self) -> None:
        v = self.cfg.vehicle
        self._set_state("arming")
        await self.link.arm()
        self._set_state("takeoff")
        await self.link.takeoff(v.takeoff_alt_m, v.takeoff_timeout_s)

    async def engage(self) -> None:
        """Stream hold setpoints for 1 s, then switch to OFFBOARD (PX4) or GUIDED (ArduPilot)."""
        self._hold_ned = self._ned_q.copy()
        end = self.clock() + 1.0
        while self.clock() < end:
            self.link.setpoint(MASK_POSITION, pos=self._hold_ned)
            await asyncio.sleep(1.0 / self.cfg.vehicle.setpoint_hz)
        stream = asyncio.create_task(self._keep_holding())
        try:
            await self.link.set_mode("OFFBOARD" if self.cfg.vehicle.autopilot == "px4" else "GUIDED")
        finally:
            stream.cancel()
        self._set_state("hold")

    async def _keep_holding(self) -> None:
        while True:
            self.link.setpoint(MASK_POSITION, pos=self._hold_ned)
            await asyncio.sleep(1.0 / self.cfg.vehicle.setpoint_hz)

    async def fly(self, duration_s: float | None = None) -> None:
        """Obs out, setpoints in, until stop / duration; then land or hold."""
        self.flying = self._streaming = True
        self._token = self.tr.declare_token(proto.bridge_alive_key(self.run_id, self.id))
        async with asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(self._stream()), tg.create_task(self._status_loop())]
            try:
                if duration_s is None:
                    await self._stop.wait()
                else:
                    try:
                        await asyncio.wait_for(self._stop.wait(), duration_s)
                    except TimeoutError:
                        pass
            finally:
                self.flying = self._streaming = False
                self._fresh.set()
                for t in tasks:
                    t.cancel()

    async def finish(self) -> None:
        v = self.cfg.vehicle
        if self._lost:
            return
        if v.on_stop == "land":
            self._set_state("landing")
            await self.link.land()
            self._set_state("landed")
        else:
            await self.link.hold()
            self._set_state("stopped")

    async def run(self, duration_s: float | None = None) -> None:
        self.start_zenoh()
        await self.connect()
        hb = asyncio.create_task(self._heartbeat_loop())
        try:
            if self.cfg.vehicle.arm:
                await self.take_off()
            await self.engage()
            try:
                await self.fly(duration_s)
            finally:
                await asyncio.shield(self.finish())
        finally:
            hb.cancel()
            self.publish_status()
