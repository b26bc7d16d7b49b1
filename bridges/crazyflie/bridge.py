"""`swarm-bridge crazyflie`: one Crazyflie as agent ``id`` of a realtime swarm.

Position: ``vehicle.position = "mocap"``: the agent's obs come from ``swarm-bridge mocap``; this
bridge takes the same body's 3-D pose (``BodyPose`` on ``agent/<id>/pose``, mocap config
``publish_pose = true``) as the vehicle's state and sends it to the Crazyflie as extpos (its own
frame, bridges/crazyflie/core.py ``CfFrame``) as each pose arrives, i.e. at the mocap rate.
``"estimate"``: the Crazyflie's own ``stateEstimate.*`` (logged every 10 ms) is the state and the
bridge publishes the obs itself (wall-clock ticks, like the MAVLink bridge).

Commands: each ``Cmd`` on ``agent/<id>/cmd`` that passes bridges/safety.py ``check_cmd`` is
limited (``limit_accel``: speed, acceleration, geofence; altitude in dim 3) and streamed at once,
then at least every 1 / ``vehicle.setpoint_hz``, as a full-state setpoint (reference integrated
from u, u as feed-forward) or a velocity-world setpoint (`SetpointCore`).

Safety (bridges/crazyflie/core.py `Failsafe`, consulted on every setpoint tick): no fresh
command for ``cmd_timeout_s`` or the agent's liveliness token gone -> notify-setpoint-stop, a
high-level go-to where the vehicle is (hover); ``hover_land_s`` later -> land. No pose for
``position_timeout_s`` (mocap lost) -> hover, then land. ``pm.vbat`` below ``battery_land_v`` ->
land. No packet from the Crazyflie for ``link_timeout_s`` -> the link is reported lost: state
``gone``, the bridge's liveliness token withdrawn (the firmware's own watchdog stops a vehicle
without setpoints after 2 s). Pairs of agents closer than ``min_separation_m`` (from every
agent's obs) are logged one line per violation and counted (``separation``).

Lifecycle: connect (TOCs, params) -> parameters (controller, estimator, extpos trust) -> logs ->
a position -> arm -> high-level take-off -> ``hold`` (hovering, waiting for the agent) ->
``flying`` -> on ``ctl`` stop, SIGINT/SIGTERM, ``--duration`` or a failsafe landing: land with
the high-level commander -> ``landed``.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import Counter, deque
from typing import Callable

import msgspec
import numpy as np

from agent import protocol as proto
from agent.core.clock import wall_tick
from agent.runtime.transport import Transport

from bridges.crazyflie.link import CfLink, CfLinkError
from bridges.crazyflie.config import CrazyflieConfig
from bridges.intake import CommandIntake
from bridges.crazyflie.core import Failsafe, SeparationMonitor, SetpointCore, limit_altitude
from bridges.mavlink import percentiles
from bridges.safety import limit_accel

__all__ = ["CrazyflieBridge", "SeparationWatch"]

log = logging.getLogger("swarm.bridge.crazyflie")

TARGET_FRESH_S = 1.0
SUPERVISOR_ARMED = 1 << 1
SUPERVISOR_FLYING = 1 << 4
VBAT_PLAUSIBLE_V = (2.5, 4.6)
"""pm.vbat outside this is a corrupt reading (counted, ignored) [V]."""
VBAT_READINGS = 3
"""The battery rule sees the highest of the last readings (100 ms apart): one low sample under a
current spike does not land the vehicle."""
_ENC = msgspec.msgpack.Encoder()


class CrazyflieBridge(CommandIntake):
    def __init__(self, cfg: CrazyflieConfig, agent_id: int, run: str, link: CfLink, tr: Transport, *,
                 wall: Callable[[], float] = time.time, clock: Callable[[], float] = time.perf_counter,
                 connect_lock: asyncio.Lock | None = None) -> None:
        """``connect_lock``: shared by the bridges of one process, so their Crazyflies connect one
        after the other (one radio's bandwidth; the TOC cache written once, then read)."""
        self.connect_lock = connect_lock
        self.cfg, self.id, self.run_id, self.link, self.tr = cfg, agent_id, run, link, tr
        self.wall, self.clock = wall, clock
        self.frame = cfg.cf_frame
        self.limits = cfg.limits
        self.dim = cfg.swarm.dim
        v = cfg.vehicle
        self.alt_w = float(self.frame.pos_to_world([0.0, 0.0, v.takeoff_alt_m])[2])
        self.core = SetpointCore(v.setpoint, self.dim, self.alt_w, cfg.safety.max_speed_mps, v.alt_gain_per_s)
        self.failsafe = Failsafe(cfg.rules)
        self.state = "connecting"
        self.refused: Counter[str] = Counter()
        self.limited: Counter[str] = Counter()
        self.counts: Counter[str] = Counter()
        self.latency: deque[float] = deque(maxlen=20000)
        """Pose (or log) in -> setpoint out through the agent [s]."""
        self.internal: deque[float] = deque(maxlen=20000)
        """Command received -> setpoint sent [s]."""
        self._obs_in: dict[int, float] = {}
        self._last_obs_tick = -1
        self._cmd: proto.Cmd | None = None
        self._cmd_at = -math.inf
        self._cmd_tick = -1
        self._fresh = asyncio.Event()
        self._stop = asyncio.Event()
        self._agent_alive = False
        self._agent_gone_at = -math.inf
        self._targets: dict[int, tuple[float, proto.TargetPose]] = {}
        self.pos_w = np.zeros(3)
        self.vel_w = np.zeros(3)
        self.pose_at = -math.inf
        self.est_w = np.zeros(3)
        """The Crazyflie's own estimate [m; swarm frame] (logged; the state in ``estimate`` mode)."""
        self.vbat: float | None = None
        self._vbats: deque[float] = deque(maxlen=VBAT_READINGS)
        self.supervisor_info = 0
        self._pm_at = -math.inf
        self.mode = "ground"
        """ground | hl (take-off / hold) | ll (streaming) | hover | land."""
        self.failsafe_s = -1.0
        self._sp_at = clock()
        self._token = None
        self._streaming = False
        self._flying_since: float | None = None
        self.flight_s = 0.0
        link.on_state, link.on_pm, link.on_lost = self._on_state, self._on_pm, self._on_link_lost

    # ------------------------------------------------------------------ inbound
    def _set_pose(self, pos_w: np.ndarray, vel_w: np.ndarray, at: float, t_s: float) -> None:
        self.pos_w, self.vel_w, self.pose_at = pos_w, vel_w, at
        tick = wall_tick(self.cfg.swarm.dt_s, t_s)
        self._obs_in.setdefault(tick, at)
        if len(self._obs_in) > 256:
            for k in sorted(self._obs_in)[:128]:
                del self._obs_in[k]

    def _on_pose(self, key: str, payload: bytes) -> None:
        drops = proto.DropCounter()
        msg = proto.decode_body_pose(payload, drops, key_id=self.id)
        if msg is None:
            self.counts["pose_refused"] += 1
            return
        pos_w = np.array(msg.pos_m, dtype=float)
        self._set_pose(pos_w, np.array(msg.vel_mps, dtype=float), self.clock(), msg.t_s)
        if self.link.cf is not None and not self.link.lost:
            self.link.extpos(self.frame.pos_to_cf(pos_w))
            self.counts["extpos"] += 1

    def _on_state(self, data: dict, at: float) -> None:
        """A stateEstimate log packet [Crazyflie frame]."""
        try:
            q = np.array([data[f"stateEstimate.{a}"] for a in "xyz"], dtype=float)
            v = np.array([data[f"stateEstimate.v{a}"] for a in "xyz"], dtype=float)
        except KeyError:
            self.counts["log_malformed"] += 1
            return
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            self.counts["log_nonfinite"] += 1
            return
        self.counts["log_state"] += 1
        self.est_w = self.frame.pos_to_world(q)
        if self.cfg.vehicle.position != "estimate":
            return
        pos_w, vel_w = self.est_w, self.frame.vec_to_world(v)
        now_w = self.wall()
        self._set_pose(pos_w, vel_w, at, now_w)
        if not self._streaming:
            return
        tick = wall_tick(self.cfg.swarm.dt_s, now_w)
        if tick <= self._last_obs_tick:
            return
        self._last_obs_tick = tick
        d = self.dim
        obs = proto.Obs(tick, self.id, now_w, pos_w[:d].tolist(), vel_w[:d].tolist(), [], self._targets_seen(now_w),
                        self._obstacles_seen())
        self.tr.put(proto.obs_key(self.run_id, self.id), proto.encode(obs))
        self.counts["obs"] += 1

    def _on_pm(self, data: dict, at: float) -> None:
        vbat = data.get("pm.vbat")
        if isinstance(vbat, float) and VBAT_PLAUSIBLE_V[0] <= vbat <= VBAT_PLAUSIBLE_V[1]:
            self._vbats.append(vbat)
            self.vbat = max(self._vbats)  # low only when the last readings all are
        else:
            self.counts["vbat_implausible"] += 1
        info = data.get("supervisor.info")
        if isinstance(info, int):
            self.supervisor_info = info
        self._pm_at = self.clock()
        self._fresh.set()

    def _on_link_lost(self, msg: str) -> None:
        self._report_gone("link lost")

    def _report_gone(self, why: str) -> None:
        if self.state == "gone":
            return
        self.counts["link_lost"] += 1
        log.error("bridge %d: Crazyflie %s: %s; agent %d reported gone", self.id, self.link.uri, why, self.id)
        if self._token is not None:
            self._token.close()
            self._token = None
        self._set_state("gone")
        self._stop.set()

    def _targets_seen(self, now_w: float) -> list[proto.TargetSeen]:
        out, rng = [], self.cfg.swarm.target_range_m
        for m, (at, tp) in sorted(self._targets.items()):
            if now_w - at <= TARGET_FRESH_S and len(tp.pos_m) == self.dim and \
                    math.dist(tp.pos_m, self.pos_w[:self.dim]) <= rng:
                out.append(proto.TargetSeen(m, tp.pos_m, tp.vel_mps))
        return out

    def _obstacles_seen(self) -> list[proto.ObstacleSeen]:
        rng = self.cfg.swarm.obstacle_range_m
        return [proto.ObstacleSeen(o.center_m, o.radius_m) for o in self.cfg.obstacles
                if math.dist(o.center_m, self.pos_w[:self.dim]) - o.radius_m <= rng]

    # ------------------------------------------------------------------ setpoints
    def _send_cmd(self, u: np.ndarray, now: float) -> None:
        d, s = self.dim, self.cfg.safety
        a, acted = limit_accel(u, self.pos_w[:d], self.vel_w[:d], self.limits)
        for rule in acted:
            self.limited[rule] += 1
        a3 = np.zeros(3)
        a3[:d] = a
        if d == 3:
            a3, hit = limit_altitude(a3, self.pos_w[2], self.vel_w[2], self.limits.max_accel_mps2,
                                     s.alt_min_m, s.alt_max_m)
            if hit:
                self.limited["altitude"] += 1
        sp = self.core.step(a3, self.pos_w, self.vel_w, now - self._sp_at)
        if sp.kind == "full_state":
            self.link.full_state(self.frame.pos_to_cf(sp.pos_m), self.frame.vec_to_cf(sp.vel_mps),
                                 self.frame.vec_to_cf(sp.acc_mps2))
        else:
            self.link.velocity(self.frame.vec_to_cf(sp.vel_mps))
        self._sp_at = now
        self.counts["setpoints"] += 1

    def _hover(self) -> None:
        """Low-level stream off, the high-level commander holds where the vehicle is."""
        self.link.notify_setpoint_stop()
        hold = self.frame.pos_to_cf(self.pos_w)
        if self.dim == 2:
            hold[2] = self.cfg.vehicle.takeoff_alt_m
        self.link.go_to(hold, 1.0)
        self.core.reset()
        self.mode = "hover"

    def _land(self) -> None:
        if self.mode in ("ll", "ground"):
            self.link.notify_setpoint_stop()
        self.link.land(self.cfg.vehicle.takeoff_s)
        self.core.reset()
        self.mode = "land"

    def _pose_age(self, now: float) -> float:
        return now - self.pose_at

    async def _stream(self) -> None:
        period = 1.0 / self.cfg.vehicle.setpoint_hz
        while self._streaming:
            self._fresh.clear()
            try:  # not wait_for: in 3.11 it can swallow the cancel of a loop like this one
                async with asyncio.timeout(period):
                    await self._fresh.wait()
            except TimeoutError:
                pass
            if not self._streaming or self.state == "gone":
                continue
            now = self.clock()
            started = self._cmd is not None
            action, why = self.failsafe.decide(
                now, cmd_age_s=now - self._cmd_at if started else 0.0,
                agent_alive=self._agent_alive or not started, pose_age_s=self._pose_age(now),
                vbat_v=self.vbat if self.mode != "ground" else None)
            if action == "fly" and started:
                if self.state == "failsafe":
                    log.warning("bridge %d: fresh commands again, flying", self.id)
                if self._flying_since is None:
                    self._flying_since = now
                self._set_state("flying")
                self.mode = "ll"
                self._send_cmd(np.asarray(self._cmd.accel_mps2, dtype=float), now)
                rec = self._obs_in.pop(self._cmd.tick, None)
                out = self.clock()
                self.internal.append(out - self._cmd_at)
                if rec is not None:
                    self.latency.append(out - rec)
            elif action == "hover" and self.mode == "ll":
                since = self._cmd_at
                if why == "agent_gone":
                    since = self._agent_gone_at
                elif why == "position_lost":
                    since = self.pose_at
                self.failsafe_s = round(now - min(since, now), 3)
                self.counts["failsafes"] += 1
                self.counts[f"hover_{why}"] += 1
                log.warning("bridge %d: failsafe (%s): hover, land in %g s unless it clears", self.id, why,
                            self.cfg.safety.hover_land_s)
                self._hover()
                self._set_state("failsafe")
            elif action == "land":
                self.counts[f"land_{why}"] += 1
                log.warning("bridge %d: failsafe (%s): landing", self.id, why)
                self._stop.set()
                return

    # ------------------------------------------------------------------ status
    def status(self) -> proto.BridgeStatus:
        lat = percentiles(self.latency)
        inner = percentiles(self.internal)
        lat.update({f"internal_{k}": v for k, v in inner.items() if k in ("p50", "p99")})
        counts = dict(self.counts)
        counts["link_rx"] = self.link.counts.get("rx", 0)
        flight = self.flight_s + (self.clock() - self._flying_since if self._flying_since is not None else 0.0)
        if flight > 0:
            counts["setpoint_hz_x10"] = int(10 * self.counts["setpoints"] / flight)
        if self.vbat is not None:
            counts["vbat_mv"] = int(1000 * self.vbat)
        return proto.BridgeStatus(self.id, self.state, 0, dict(self.refused), dict(self.limited), counts, lat,
                                  self.failsafe_s)

    def publish_status(self) -> None:
        self.tr.put(proto.bridge_status_key(self.run_id, self.id), _ENC.encode(self.status()))

    def _set_state(self, state: str) -> None:
        if state != self.state:
            log.info("bridge %d: %s -> %s", self.id, self.state, state)
            self.state = state
            self.publish_status()

    async def _status_loop(self) -> None:
        while True:
            await asyncio.sleep(1.0)
            self.publish_status()

    async def _link_watch(self) -> None:
        timeout = self.cfg.safety.link_timeout_s
        while self.state != "gone":
            await asyncio.sleep(min(0.1, timeout / 4))
            if self.link.last_rx > 0 and time.monotonic() - self.link.last_rx > timeout:
                self._report_gone(f"no packet for {timeout:g} s")

    async def _wait(self, pred: Callable[[], bool], timeout_s: float) -> bool:
        end = self.clock() + timeout_s
        while not pred():
            if self.clock() >= end or self.state == "gone":
                return False
            await asyncio.sleep(0.02)
        return True

    # ------------------------------------------------------------------ lifecycle
    def start_zenoh(self) -> None:
        r = self.run_id
        self.tr.subscribe(proto.cmd_key(r, self.id), self._on_cmd)
        self.tr.subscribe(proto.target_sub(r), self._on_target)
        self.tr.subscribe(proto.ctl_key(r), self._on_ctl)
        if self.cfg.vehicle.position == "mocap":
            self.tr.subscribe(proto.pose_key(r, self.id), self._on_pose)
        self.tr.watch_alive(proto.alive_key(r, self.id), self._on_alive)

    async def connect(self) -> None:
        v = self.cfg.vehicle
        self._set_state("connecting")
        if self.connect_lock is None:
            await self.link.connect(v.connect_timeout_s)
        else:
            async with self.connect_lock:
                await self.link.connect(v.connect_timeout_s)
        for name, value in (("stabilizer.estimator", v.estimator), ("stabilizer.controller", v.controller)):
            if value:
                self.link.set_param(name, value)
        if self.link.has_param("locSrv.extPosStdDev"):
            self.link.set_param("locSrv.extPosStdDev", v.extpos_std_m)
        if self.link.has_param("commander.enHighLevel"):
            self.link.set_param("commander.enHighLevel", 1)
        self.link.start_logs(state_ms=v.state_log_ms)
        what = "pose from swarm-bridge mocap (publish_pose = true?)" if v.position == "mocap" else \
            "stateEstimate log packet"
        if not await self._wait(lambda: self._pose_age(self.clock()) < 0.5, v.connect_timeout_s):
            raise CfLinkError(f"bridge {self.id}: no {what} within {v.connect_timeout_s:g} s")
        if self.link.has_param("kalman.resetEstimation"):
            self.link.set_param("kalman.resetEstimation", 1)
            self.link.set_param("kalman.resetEstimation", 0)

    async def take_off(self) -> None:
        v = self.cfg.vehicle
        if v.arm:
            self._set_state("arming")
            self.link.arm(True)
            if not await self._wait(lambda: self.supervisor_info & SUPERVISOR_ARMED, 5.0):
                raise CfLinkError(f"bridge {self.id}: the Crazyflie did not arm within 5 s "
                                  f"(supervisor.info 0x{self.supervisor_info:04x})")
        self._set_state("takeoff")
        self.link.takeoff(v.takeoff_alt_m, v.takeoff_s)
        self.mode = "hl"
        up = lambda: self.frame.pos_to_cf(self.pos_w)[2] >= 0.9 * v.takeoff_alt_m  # noqa: E731
        if not await self._wait(up, v.takeoff_timeout_s):
            raise CfLinkError(f"bridge {self.id}: did not reach {v.takeoff_alt_m:g} m within {v.takeoff_timeout_s:g} s")
        self._set_state("hold")

    async def fly(self, duration_s: float | None = None) -> None:
        self._streaming = True
        self._token = self.tr.declare_token(proto.bridge_alive_key(self.run_id, self.id))
        async with asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(self._stream())]
            try:
                if duration_s is None:
                    await self._stop.wait()
                else:
                    try:
                        async with asyncio.timeout(duration_s):
                            await self._stop.wait()
                    except TimeoutError:
                        pass
            finally:
                self._streaming = False
                self._fresh.set()
                for t in tasks:
                    t.cancel()
        if self._flying_since is not None:
            self.flight_s += self.clock() - self._flying_since
            self._flying_since = None

    async def finish(self) -> None:
        if self.state == "gone" or self.link.cf is None or self.mode == "ground":
            return
        self._set_state("landing")
        self._land()
        t_land = self.clock()

        def down() -> bool:  # the pose while it is fresh; else the supervisor's is-flying bit (new pm data)
            if self._pose_age(self.clock()) < self.cfg.safety.position_timeout_s:
                return self.frame.pos_to_cf(self.pos_w)[2] <= 0.05
            return self._pm_at > t_land + 0.3 and not self.supervisor_info & SUPERVISOR_FLYING

        if await self._wait(down, self.cfg.vehicle.takeoff_s + 5.0):
            await asyncio.sleep(0.2)
            self.link.stop_motors()
            self.mode = "ground"
            self._set_state("landed")
        else:
            log.error("bridge %d: not down within %g s of the land command", self.id, self.cfg.vehicle.takeoff_s + 5)
            self._set_state("landing_timeout")

    async def run(self, duration_s: float | None = None) -> None:
        self.start_zenoh()
        bg = [asyncio.create_task(self._status_loop())]
        try:
            await self.connect()
            bg.append(asyncio.create_task(self._link_watch()))
            try:
                await self.take_off()
                await self.fly(duration_s)
            finally:
                await asyncio.shield(self.finish())
        finally:
            for t in bg:
                t.cancel()
            self.publish_status()


class SeparationWatch:
    """The ground-side separation check of one bridge process: every agent's obs (one
    subscription however many Crazyflies the process flies) into a `SeparationMonitor`; a new
    violation involving one of ``bridges`` is one log line, counted on each of them in it."""

    def __init__(self, min_m: float, dim: int, bridges: dict[int, CrazyflieBridge]) -> None:
        self.monitor = SeparationMonitor(min_m)
        self.dim, self.bridges = dim, bridges
        self.positions: dict[int, np.ndarray] = {}

    def start(self, tr: Transport, run: str) -> None:
        if self.monitor.min_m > 0.0:
            tr.subscribe(proto.obs_sub(run), self._on_obs)

    def _on_obs(self, key: str, payload: bytes) -> None:
        msg = proto.decode("obs", payload, None, key_id=proto.agent_key_id(key))
        if msg is None or len(msg.pos_m) != self.dim:
            return
        self.positions[msg.id] = np.array(msg.pos_m, dtype=float)
        for i, j, d in self.monitor.check(self.positions, only=msg.id, mine=self.bridges):
            for k in (i, j):
                if k in self.bridges:
                    self.bridges[k].counts["separation"] += 1
            log.warning("separation: agents %d and %d %.2f m apart (min %.2f m), %d so far", i, j, d,
                        self.monitor.min_m, self.monitor.violations)
