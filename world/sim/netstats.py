"""Post-run network statistics on the graph the agents BELIEVE in (Chapter 4).

Under sensor noise an agent counts ``j`` as an alpha-neighbour when it hears ``j`` (the
tick's link set: true distance within range, message not lost) and ``j``'s broadcast estimate
is within r of its own estimate. Noise and loss are pure functions of (seed, tick)
(world/sim/noise.py, world/sim/radio.py), so this is recomputed exactly from the recorded true
positions of either engine, after the run, without touching the control loop.
"""

from __future__ import annotations

import numpy as np

from world.sim.record import RunResult
from world.sim.physics import target_paths
from world.sim.sensors import Sensors

__all__ = ["estimated_neighbours", "noisy_summary"]


def estimated_neighbours(res: RunResult) -> np.ndarray:
    """Per recorded step: mean |{j heard : ||q_hat_j - q_hat_i|| <= r}| over agents."""
    sc = res.scenario
    r = sc.r_m
    sensors = Sensors(sc, target_paths(sc))
    out = np.empty(len(res.positions))
    for k, (row, q) in enumerate(zip(res.recorder.rows, res.positions)):
        obs = sensors.observe(q, np.zeros_like(q), row["t"])
        e = obs.edges
        z = obs.q[e.j] - obs.q[e.i]
        out[k] = float(np.count_nonzero(np.einsum("ek,ek->e", z, z) <= r * r)) / len(q)
    return out


def noisy_summary(res: RunResult) -> dict[str, float | int | None]:
    """The Chapter 4 comparison numbers of one run (documented in docs/metrics.md)."""
    s = res.recorder.summary()
    rows = res.recorder.rows
    est = estimated_neighbours(res)
    t_end = rows[-1]["t"]
    late = np.array([r["t"] >= 0.5 * t_end - 1e-12 for r in rows])
    dt = res.scenario.sim.dt_s

    def secs(step: int | None) -> float | None:
        return None if step is None else step * dt

    conn = np.array([r["connectivity"] for r in rows])
    first = s["first_connected_step"]
    after = conn[[r["step"] >= first for r in rows]] if first is not None else np.zeros(0)
    return {
        "first_connected_step": first,
        "first_connected_s": secs(first),
        "connected_from_step": s["connected_from_step"],
        "connected_from_s": secs(s["connected_from_step"]),
        "connected_fraction": s["connected_fraction"],
        "connected_fraction_after_first": float(np.mean(after >= 1.0 - 1e-12)) if after.size else 0.0,
        "connectivity_min_late": float(conn[late].min()),
        "com_error_mean": s["com_error_mean"],
        "com_error_mean_late": s["com_error_mean_late"],
        "neighbours_true_late": s["neighbours_mean_late"],
        "neighbours_est_late": float(est[late].mean()),
        "rms_radius_late": s["rms_radius_late"],
    }
