"""Wall-clock ticks for realtime runs and hardware bridges.

In lockstep the world numbers the ticks. In realtime, every process that stamps messages (the
world at ``sim.realtime_hz``, a bridge per vehicle, a mocap bridge for many bodies) derives the
tick from the same wall clock, so ticks of different processes compare: tick k covers
[k dt, (k + 1) dt) seconds since the Unix epoch. Hosts must share a clock (NTP/PTP); the error
between them is part of the latency budget (docs/robots.md).
"""

from __future__ import annotations

import math
import time

__all__ = ["wall_tick", "tick_time"]


def wall_tick(dt_s: float, now_s: float | None = None) -> int:
    """The tick that wall time ``now_s`` (default: now, Unix seconds) falls in."""
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
    return int(math.floor((time.time() if now_s is None else now_s) / dt_s))


def tick_time(tick: int, dt_s: float) -> float:
    """The wall time [Unix s] at which ``tick`` begins."""
    return tick * dt_s
