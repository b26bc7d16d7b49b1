"""What the MAVLink bridge lets through to a vehicle, whatever the agent asks. Pure: no clock,
no I/O (the bridge passes times and ticks in), so every rule is unit-tested.

* ``check_cmd``: a command is refused (and counted under the returned reason) when it holds
  NaN/inf (``nonfinite``), has the wrong number of components (``wrong_dim``), names another
  agent (``wrong_id``), is older than ``max_cmd_age_ticks`` by the shared wall-clock tick
  (``stale``), is for a tick after the next one (``future_tick``: it would make every later
  command ``out_of_order``), or is older than the command already applied (``out_of_order``).
* ``limit_accel``: the acceleration actually sent: clipped to ``max_accel_mps2``; at the speed
  limit the component that would speed the vehicle up is replaced by a brake; near the geofence
  (a world-frame box) the vehicle brakes hard enough to stop inside it, and outside it is
  pushed back in. Each rule that acted is reported (the bridge counts them).
* The command watchdog (no fresh command for ``cmd_timeout_s`` -> brake, then hold) lives in
  the bridge's setpoint loop, which knows the time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["Limits", "check_cmd", "limit_accel"]


@dataclass(frozen=True)
class Limits:
    max_speed_mps: float = 5.0
    max_accel_mps2: float = 3.0
    fence_min_m: tuple[float, ...] = ()
    """World-frame box corner [m] (empty: no fence)."""
    fence_max_m: tuple[float, ...] = ()
    max_cmd_age_ticks: int = 5
    speed_gain_per_s: float = 2.0
    """Brake rate above the speed limit: a = -gain (|v| - v_max) along v [1/s]."""


def check_cmd(accel: Sequence[float], cmd_id: int, cmd_tick: int, *, own_id: int, dim: int, now_tick: int,
              last_tick: int, limits: Limits) -> str | None:
    """None if the command may be applied, else the refusal reason."""
    if cmd_id != own_id:
        return "wrong_id"
    if len(accel) != dim:
        return "wrong_dim"
    if not all(isinstance(a, (int, float)) and math.isfinite(a) for a in accel):
        return "nonfinite"
    if now_tick - cmd_tick > limits.max_cmd_age_ticks:
        return "stale"
    if cmd_tick > now_tick + 1:
        return "future_tick"  # answers an obs this bridge has not sent yet (it would block every later command)
    if cmd_tick < last_tick:
        return "out_of_order"
    return None


def limit_accel(u: np.ndarray, pos: np.ndarray, vel: np.ndarray, limits: Limits) -> tuple[np.ndarray, list[str]]:
    """The acceleration to send [m/s^2; world frame, same dim as u] and the rules that acted."""
    a = np.array(u, dtype=float)
    acted: list[str] = []
    amax, vmax = limits.max_accel_mps2, limits.max_speed_mps
    norm = float(np.linalg.norm(a))
    if norm > amax:
        a *= amax / norm
        acted.append("accel_limit")
    speed = float(np.linalg.norm(vel))
    if speed > 0.0 and speed >= vmax:
        along = vel / speed
        push = float(a @ along)
        if push > -limits.speed_gain_per_s * (speed - vmax):
            a -= along * (push + limits.speed_gain_per_s * (speed - vmax))
            acted.append("speed_limit")
    if limits.fence_min_m:
        lo, hi = np.asarray(limits.fence_min_m, float), np.asarray(limits.fence_max_m, float)
        fenced = False
        for k in range(len(a)):
            v, q = float(vel[k]), float(pos[k])
            stop = v * v / (2.0 * amax)   # distance needed to stop at full braking
            if q < lo[k] or (v < 0 and q - stop <= lo[k]):
                a[k] = amax if (q < lo[k] and v <= 0.5) or v < 0 else max(a[k], 0.0)
                fenced = True
            elif q > hi[k] or (v > 0 and q + stop >= hi[k]):
                a[k] = -amax if (q > hi[k] and v >= -0.5) or v > 0 else min(a[k], 0.0)
                fenced = True
        if fenced:
            acted.append("geofence")
    return a, acted
