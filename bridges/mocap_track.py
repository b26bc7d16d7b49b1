"""Mocap frames -> agent observations: pure logic, no sockets, no clocks of its own.

`MocapCore.frame(t_s, bodies)` takes one frame (its receive time and every rigid body the
system streamed) and returns the ``Obs`` to publish. Per body it

* maps the pose to the swarm frame (`FrameTransform`);
* refuses bad samples, counted by reason: ``nonfinite`` (NaN/inf anywhere), ``bad_rotation``
  (quaternion norm off 1), ``jump`` (faster than ``limits.max_speed_mps`` from the last accepted
  position; after ``limits.relock_after`` in a row the body is re-acquired where it is,
  counted as ``relock``);
* estimates the velocity by a filtered finite difference: v_raw = (p_k - p_j) / (t_k - t_j)
  over the last accepted sample j, then v <- v + a (v_raw - v) with a = 1 - exp(-dt / tau).
  The first difference after a (re)start seeds v directly, so there is no lag from zero;
  a body unseen for ``velocity.reset_gap_s`` restarts;
* counts dropouts: a frame in which a mapped body is absent (untracked, occluded), the longest
  gap, and frames the system itself missed (an interval over 1.5 median intervals).

Ticks: a frame received at wall time t belongs to tick floor(t / dt_s) (agent.core.clock).
The core publishes at most one obs per body per tick - the first frame of a new tick, for all
bodies at once - so ticks compare with every other realtime process and a node never sees a
repeated tick. Bodies whose newest accepted sample is older than ``limits.max_age_s`` are left
out (lost); a target body reaches the agents within its ``range_m`` as ``Obs.targets``.
"""

from __future__ import annotations

import collections
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from agent import protocol as proto
from agent.core.clock import wall_tick
from bridges.mocap_config import FrameConfig, MocapConfig

__all__ = ["FrameTransform", "BodyTrack", "FrameStats", "MocapCore", "RawBody", "REFUSALS"]

RawBody = tuple[str, float, float, float, float, float, float, float]
"""One streamed body: name, x, y, z [m; mocap frame], qw, qx, qy, qz."""

REFUSALS = ("nonfinite", "out_of_bounds", "bad_rotation", "jump")

_WINDOW = 20_000
"""Frame intervals and latencies kept for percentiles (the newest ones)."""


@dataclass(frozen=True)
class FrameTransform:
    """p_swarm = Rz(-yaw) U (p_mocap - origin), U the up-axis rotation (FrameConfig)."""

    matrix: np.ndarray
    origin_m: np.ndarray

    @classmethod
    def of(cls, f: FrameConfig) -> FrameTransform:
        up = np.eye(3) if f.up == "z" else np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
        c, s = math.cos(math.radians(f.yaw_deg)), math.sin(math.radians(f.yaw_deg))
        rz = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # Rz(-yaw)
        return cls(rz @ up, np.asarray(f.origin_m, dtype=float))

    def apply(self, pos_m: Sequence[float]) -> np.ndarray:
        return self.matrix @ (np.asarray(pos_m, dtype=float) - self.origin_m)


@dataclass
class BodyTrack:
    """One rigid body's accepted samples, velocity estimate and counters."""

    name: str
    t_s: float | None = None
    """Receive time of the newest accepted sample [s]."""
    pos_m: np.ndarray | None = None
    """Newest accepted position [m; swarm frame, 3-D]."""
    vel_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    """Filtered velocity [m/s; swarm frame]."""
    seeded: bool = False
    """True once a difference has been taken since the last (re)start."""
    accepted: int = 0
    missing: int = 0
    """Frames in which the body was absent."""
    refused: dict[str, int] = field(default_factory=dict)
    relocks: int = 0
    published: int = 0
    longest_gap_s: float = 0.0
    _jumps_in_row: int = 0

    def _refuse(self, reason: str) -> None:
        self.refused[reason] = self.refused.get(reason, 0) + 1

    def update(self, t_s: float, pos_m: np.ndarray, quat: Sequence[float], cfg: MocapConfig) -> bool:
        """Offer one sample (swarm frame); True if accepted."""
        lim = cfg.limits
        if not (np.isfinite(pos_m).all() and all(math.isfinite(q) for q in quat)):
            self._refuse("nonfinite")
            return False
        if float(np.abs(pos_m).max()) > proto.MAX_ABS_PHYS:
            self._refuse("out_of_bounds")
            return False
        if abs(math.sqrt(sum(q * q for q in quat)) - 1.0) > lim.quat_norm_tol:
            self._refuse("bad_rotation")
            return False
        if self.t_s is not None:
            gap = t_s - self.t_s
            if gap <= 0.0:
                return False  # the same or an older frame: nothing new
            self.longest_gap_s = max(self.longest_gap_s, gap)
            if gap > cfg.velocity.reset_gap_s:
                self.seeded = False
                self.vel_mps = np.zeros(3)
            else:
                v_raw = (pos_m - self.pos_m) / gap
                if float(np.linalg.norm(v_raw)) > lim.max_speed_mps:
                    self._jumps_in_row += 1
                    if self._jumps_in_row < lim.relock_after:
                        self._refuse("jump")
                        return False
                    self.relocks += 1
                    self.seeded = False
                    self.vel_mps = np.zeros(3)
                elif self.seeded:
                    tau = cfg.velocity.tau_s
                    a = 1.0 if tau == 0 else 1.0 - math.exp(-gap / tau)
                    self.vel_mps = self.vel_mps + a * (v_raw - self.vel_mps)
                else:
                    self.vel_mps, self.seeded = v_raw, True
        self._jumps_in_row = 0
        self.t_s, self.pos_m = t_s, pos_m
        self.accepted += 1
        return True

    def fresh(self, now_s: float, max_age_s: float) -> bool:
        return self.t_s is not None and now_s - self.t_s <= max_age_s

    def summary(self) -> dict:
        return {"accepted": self.accepted, "missing_frames": self.missing, "refused": dict(self.refused),
                "relocks": self.relocks, "published": self.published,
                "longest_gap_s": round(self.longest_gap_s, 4)}


@dataclass
class FrameStats:
    """Frame rate, frame intervals, frames the system missed, and frame -> publish latency."""

    frames: int = 0
    first_t_s: float | None = None
    last_t_s: float | None = None
    intervals_s: collections.deque = field(default_factory=lambda: collections.deque(maxlen=_WINDOW))
    latencies_s: collections.deque = field(default_factory=lambda: collections.deque(maxlen=_WINDOW))
    ticks_published: int = 0
    frames_same_tick: int = 0
    """Frames that arrived within a tick already published (used for velocity only)."""
    unknown_bodies: set[str] = field(default_factory=set)
    """Streamed names that are neither mapped nor targets."""
    malformed: int = 0
    """Frames or bodies that were not what the reader sends (a frame time that is not a finite
    wall time, bodies that are not a list, a body that is not a list starting with its name)."""

    def frame(self, t_s: float) -> None:
        if self.last_t_s is not None and t_s > self.last_t_s:
            self.intervals_s.append(t_s - self.last_t_s)
        self.first_t_s = t_s if self.first_t_s is None else self.first_t_s
        self.last_t_s = t_s
        self.frames += 1

    def summary(self) -> dict:
        iv = np.asarray(self.intervals_s, dtype=float)
        span = (self.last_t_s - self.first_t_s) if self.frames > 1 else 0.0
        out: dict = {"frames": self.frames, "span_s": round(span, 3),
                     "rate_hz": round((self.frames - 1) / span, 2) if span > 0 else None,
                     "ticks_published": self.ticks_published, "frames_same_tick": self.frames_same_tick,
                     "malformed": self.malformed,
                     "unknown_bodies": sorted(self.unknown_bodies)[:50]}
        if iv.size:
            med = float(np.median(iv))
            missed = int(np.maximum(np.rint(iv[iv > 1.5 * med] / med) - 1, 0).sum()) if med > 0 else 0
            out.update(interval_p50_ms=round(1e3 * med, 3), interval_p99_ms=round(1e3 * float(np.quantile(iv, 0.99)), 3),
                       interval_max_ms=round(1e3 * float(iv.max()), 3), frames_missed_est=missed,
                       dropout_fraction_est=round(missed / (missed + self.frames), 5))
        lat = np.asarray(self.latencies_s, dtype=float)
        if lat.size:
            out.update(latency_p50_ms=round(1e3 * float(np.quantile(lat, 0.5)), 3),
                       latency_p99_ms=round(1e3 * float(np.quantile(lat, 0.99)), 3))
        return out


class MocapCore:
    """Frames in, obs out, for every mapped body and target of one mocap system."""

    def __init__(self, cfg: MocapConfig) -> None:
        cfg.check_complete()
        self.cfg = cfg
        self.transform = FrameTransform.of(cfg.frame)
        self.tracks = {name: BodyTrack(name) for name in [*cfg.map, *(t.body for t in cfg.targets)]}
        self.stats = FrameStats()
        self.last_tick: int | None = None
        self._obstacles = [(np.asarray(o.center_m, dtype=float), o.radius_m) for o in cfg.obstacles]

    def _ingest(self, t_s: float, bodies: Sequence[RawBody]) -> None:
        seen = set()
        for body in bodies:
            if not (isinstance(body, (list, tuple)) and body and isinstance(body[0], str)):
                self.stats.malformed += 1
                continue
            name = body[0]
            track = self.tracks.get(name)
            if track is None:
                if len(self.stats.unknown_bodies) < 1000:
                    self.stats.unknown_bodies.add(str(name))
                continue
            seen.add(name)
            try:
                xyz = [float(v) for v in body[1:4]]
                quat = [float(v) for v in body[4:8]]
            except (TypeError, ValueError, OverflowError):
                track._refuse("nonfinite")
                continue
            if len(quat) != 4 or not all(map(math.isfinite, xyz)):
                track._refuse("nonfinite")
                continue
            track.update(t_s, self.transform.apply(xyz), quat, self.cfg)
        for name, track in self.tracks.items():
            if name not in seen:
                track.missing += 1

    def frame(self, t_s: float, bodies: Sequence[RawBody]) -> list[proto.Obs]:
        """One frame received at wall time ``t_s`` [Unix s]; the obs to publish now (maybe none)."""
        if not (isinstance(t_s, (int, float)) and abs(t_s) <= proto.MAX_ABS_PHYS) or not isinstance(bodies, (list, tuple)):
            self.stats.malformed += 1  # NaN and inf fail the comparison too
            return []
        self.stats.frame(t_s)
        self._ingest(t_s, bodies)
        k = wall_tick(self.cfg.dt_s, t_s)
        if self.last_tick is not None and k <= self.last_tick:
            self.stats.frames_same_tick += 1
            return []
        self.last_tick = k
        self.stats.ticks_published += 1
        return self._obs(k, t_s)

    def _obs(self, k: int, t_s: float) -> list[proto.Obs]:
        cfg, dim = self.cfg, self.cfg.dim
        max_age = cfg.limits.max_age_s
        targets = [(t, self.tracks[t.body]) for t in cfg.targets if self.tracks[t.body].fresh(t_s, max_age)]
        out = []
        for name, agent in cfg.map.items():
            track = self.tracks[name]
            if not track.fresh(t_s, max_age):
                continue
            pos = track.pos_m[:dim]
            seen = [proto.TargetSeen(t.index, tr.pos_m[:dim].tolist(), tr.vel_mps[:dim].tolist())
                    for t, tr in targets if float(np.linalg.norm(tr.pos_m[:dim] - pos)) <= t.range_m]
            obstacles = [proto.ObstacleSeen(c.tolist(), r) for c, r in self._obstacles
                         if float(np.linalg.norm(c - pos)) - r <= cfg.obstacle_range_m]
            out.append(proto.Obs(k, agent, t_s, pos.tolist(), track.vel_mps[:dim].tolist(), [], seen, obstacles))
            track.published += 1
        return out

    def poses(self, t_s: float) -> list[proto.BodyPose]:
        """The fresh mapped bodies' 3-D poses at wall time ``t_s`` (``publish_pose``)."""
        max_age = self.cfg.limits.max_age_s
        return [proto.BodyPose(agent, t_s, self.tracks[name].pos_m[:3].tolist(), self.tracks[name].vel_mps[:3].tolist())
                for name, agent in self.cfg.map.items() if self.tracks[name].fresh(t_s, max_age)]

    def published(self, latency_s: float) -> None:
        """The bridge reports how long after its frame's receipt a tick's obs went out."""
        self.stats.latencies_s.append(latency_s)

    def summary(self) -> dict:
        return {"frames": self.stats.summary(), "bodies": {n: t.summary() for n, t in self.tracks.items()}}
