"""The pure parts of `swarm-bridge crazyflie`: no clock, no cflib, no Zenoh (the runner passes
times and states in), so every rule is unit-tested.

* `CfFrame`: swarm (world) frame <-> the Crazyflie's frame, both right-handed z up:
  ``world = origin + R(yaw) cf``, ``cf = R(-yaw) (world - origin)``.
* `SetpointCore`: the agent's acceleration u (already through bridges/safety.py ``limit_accel``)
  -> the setpoint streamed. ``full_state``: a reference (p, v) integrated from u, kept within
  ``max_lead_m`` / ``max_lead_mps`` of the measured state (no wind-up while the vehicle lags),
  with u as the acceleration feed-forward; ``velocity``: v integrated from u the same way. In
  dim 2 the height is held at the flight height (z reference, no vertical feed-forward).
* `limit_altitude`: dim 3: the vertical acceleration that keeps z in [alt_min, alt_max].
* `Failsafe`: what the bridge does each setpoint tick: ``fly``, ``hover`` or ``land``, and why.
  Battery below ``battery_land_v`` -> land (latched). Position lost (no pose for
  ``position_timeout_s``), agent gone (liveliness) or no fresh command for ``cmd_timeout_s`` ->
  hover; still so ``hover_land_s`` later -> land (latched). Fresh commands during the hover
  resume the flight.
* `SeparationMonitor`: pairs closer than ``min_m``: one report per pair each time it comes
  closer (re-armed once the pair is 10 % beyond ``min_m``), counted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Collection, Literal

import numpy as np

__all__ = ["CfFrame", "SetpointCore", "Setpoint", "limit_altitude", "FailsafeRules", "Failsafe",
           "SeparationMonitor"]


@dataclass(frozen=True)
class CfFrame:
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """The Crazyflie frame's origin in the swarm frame [m]."""
    yaw_deg: float = 0.0
    """Angle of the Crazyflie's +x from the swarm's +x, counter-clockwise [deg]."""

    def _r(self, sign: float) -> np.ndarray:
        h = math.radians(sign * self.yaw_deg)
        c, s = math.cos(h), math.sin(h)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def vec_to_cf(self, world) -> np.ndarray:
        return self._r(-1.0) @ np.asarray(world, dtype=float)

    def vec_to_world(self, cf) -> np.ndarray:
        return self._r(1.0) @ np.asarray(cf, dtype=float)

    def pos_to_cf(self, world) -> np.ndarray:
        return self.vec_to_cf(np.asarray(world, dtype=float) - np.asarray(self.origin_m))

    def pos_to_world(self, cf) -> np.ndarray:
        return self.vec_to_world(cf) + np.asarray(self.origin_m)


@dataclass(frozen=True)
class Setpoint:
    """What goes to the Crazyflie [swarm frame; the runner maps it with `CfFrame`]."""

    kind: Literal["full_state", "velocity"]
    pos_m: np.ndarray
    vel_mps: np.ndarray
    acc_mps2: np.ndarray


@dataclass
class SetpointCore:
    mode: Literal["full_state", "velocity"]
    dim: int
    alt_m: float
    """dim 2: the flight height [m; swarm frame z]."""
    max_speed_mps: float
    alt_gain_per_s: float = 2.0
    max_lead_m: float = 0.25
    max_lead_mps: float = 0.5
    _p: np.ndarray | None = None
    _v: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the reference (after a hover or a high-level command)."""
        self._p = self._v = None

    def step(self, accel3: np.ndarray, pos3: np.ndarray, vel3: np.ndarray, dt: float) -> Setpoint:
        """One setpoint from the limited acceleration (3 values), the measured state, ``dt`` [s]
        since the last setpoint."""
        a = np.asarray(accel3, dtype=float).copy()
        pos3, vel3 = np.asarray(pos3, dtype=float), np.asarray(vel3, dtype=float)
        dt = min(max(dt, 0.0), 0.2)
        if self._v is None:
            self._p, self._v = pos3.copy(), vel3.copy()
            if self.dim == 2:
                self._p[2], self._v[2] = self.alt_m, 0.0
        d = self.dim
        if d == 2:
            a[2] = 0.0
        v = self._v + a * dt
        v[:d] = np.clip(v[:d], vel3[:d] - self.max_lead_mps, vel3[:d] + self.max_lead_mps)
        speed = float(np.linalg.norm(v[:d]))
        if speed > self.max_speed_mps:
            v[:d] *= self.max_speed_mps / speed
        p = self._p + v * dt
        p[:d] = np.clip(p[:d], pos3[:d] - self.max_lead_m, pos3[:d] + self.max_lead_m)
        if d == 2:
            p[2], v[2] = self.alt_m, 0.0
        self._p, self._v = p, v
        if self.mode == "velocity":
            out_v = v.copy()
            if d == 2:
                out_v[2] = self.alt_gain_per_s * (self.alt_m - pos3[2])
            return Setpoint("velocity", pos3.copy(), out_v, np.zeros(3))
        return Setpoint("full_state", p.copy(), v.copy(), a)


def limit_altitude(a3: np.ndarray, z: float, vz: float, amax: float, alt_min: float, alt_max: float
                   ) -> tuple[np.ndarray, bool]:
    """dim 3: brake before leaving [alt_min, alt_max]; (acceleration, whether the rule acted)."""
    a = np.asarray(a3, dtype=float).copy()
    if z + min(vz, 0.0) * abs(vz) / (2 * amax) <= alt_min and a[2] < amax:
        a[2] = amax
        return a, True
    if z + max(vz, 0.0) * vz / (2 * amax) >= alt_max and a[2] > -amax:
        a[2] = -amax
        return a, True
    return a, False


@dataclass(frozen=True)
class FailsafeRules:
    cmd_timeout_s: float = 0.3
    hover_land_s: float = 2.0
    battery_land_v: float = 3.4
    position_timeout_s: float = 0.3


@dataclass
class Failsafe:
    rules: FailsafeRules
    hover_since: float | None = None
    hover_reason: str = ""
    landing: str = ""
    """Why the bridge lands (latched; "" while it does not)."""

    def decide(self, now: float, *, cmd_age_s: float, agent_alive: bool, pose_age_s: float,
               vbat_v: float | None) -> tuple[str, str]:
        """(``fly`` | ``hover`` | ``land``, reason) at time ``now`` [s]."""
        r = self.rules
        if self.landing:
            return "land", self.landing
        if vbat_v is not None and vbat_v < r.battery_land_v:
            self.landing = "low_battery"
            return "land", self.landing
        if pose_age_s > r.position_timeout_s:
            problem = "position_lost"
        elif not agent_alive:
            problem = "agent_gone"
        elif cmd_age_s > r.cmd_timeout_s:
            problem = "cmd_timeout"
        else:
            self.hover_since, self.hover_reason = None, ""
            return "fly", ""
        if self.hover_since is None:
            self.hover_since, self.hover_reason = now, problem
        if now - self.hover_since >= r.hover_land_s:
            self.landing = self.hover_reason
            return "land", self.landing
        return "hover", problem


@dataclass
class SeparationMonitor:
    min_m: float
    violations: int = 0
    closest_m: float = math.inf
    _close: set[tuple[int, int]] = field(default_factory=set)

    def check(self, positions: dict[int, np.ndarray], only: int | None = None,
              mine: Collection[int] | None = None) -> list[tuple[int, int, float]]:
        """New violations ``(i, j, distance)`` with i < j among ``positions`` (id -> position [m]);
        ``only``: just the pairs with this id (the one whose position just changed); ``mine``: just
        the pairs with at least one of these ids (the vehicles this ground station flies)."""
        if self.min_m <= 0.0:
            return []
        ids = sorted(positions)
        new = []
        for a_i, i in enumerate(ids):
            for j in ids[a_i + 1:]:
                if only is not None and only not in (i, j):
                    continue
                if mine is not None and i not in mine and j not in mine:
                    continue
                d = float(np.linalg.norm(np.asarray(positions[i]) - np.asarray(positions[j])))
                self.closest_m = min(self.closest_m, d)
                pair = (i, j)
                if d < self.min_m and pair not in self._close:
                    self._close.add(pair)
                    self.violations += 1
                    new.append((i, j, d))
                elif d > 1.1 * self.min_m:
                    self._close.discard(pair)
        return new
