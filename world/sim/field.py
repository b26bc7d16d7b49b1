"""Chapter 6, world side: the scalar field, the agents' cell measurements, the centralized
fusion reference and the map metrics. Agents never see anything here except their own
measurements (``Obs.cells`` / ``Sensing.cells``).

* ``FieldModel``: F = constant + sum_j theta_j phi_j (6.1)-(6.2), phi_j the bivariate normal
  density exp(-1/2 (z - mu_j)^T C_j^-1 (z - mu_j)) / sqrt(det(C_j) (2 pi)^2) (the printed
  exponent, +1/2 (x - mu_x) C^-1 (y - mu_y)^T, is garbled: it is not a density). scipy's
  ``multivariate_normal``.
* ``measure``: every agent measures the cells within r^s of its TRUE position (6.4), with
  variance V = (d^2 + c_v) / (r^s)^2 (6.5) and noise n ~ N(0, V) (6.3). The standard normal
  draw of cell k for agent i at tick t is entry k of the stream
  ``default_rng([seed, i, "cells", t])``: a pure function of (seed, agent, cell, tick), as
  the rest of the world's noise.
* ``CentralFusion``: the reference no agent has: every measurement of every agent, fused per
  cell by inverse variance, sum (m / V) / sum (1 / V).
* ``map_summary``: the metrics.json keys of docs/metrics.md (Chapter 6).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import multivariate_normal

from agent.mapping.params import CellObs, Grid, MappingParams, variance
from agent.mapping.path import boustrophedon
from agent.mapping.law import built_map

__all__ = ["FieldModel", "measure", "CentralFusion", "resolve_boustrophedon", "map_summary", "STREAM"]

STREAM = int.from_bytes(b"cells".ljust(8, b"\0"), "little")


class FieldModel:
    def __init__(self, f) -> None:
        self.spec = f
        self.grid = Grid(min_m=tuple(f.min_m), max_m=tuple(f.max_m), cells=tuple(f.cells))
        self.centers = self.grid.centers()
        self.truth = self.value(self.centers)
        """(C,) F at every cell centre q_c^k."""

    def value(self, z: np.ndarray) -> np.ndarray:
        f = self.spec
        out = np.full(len(z), float(f.constant))
        for th, mu, sg, c in zip(f.theta, f.means_m, f.sigmas_m, f.correlation):
            cov = np.array([[sg[0] ** 2, c * sg[0] * sg[1]], [c * sg[0] * sg[1], sg[1] ** 2]])
            out = out + th * multivariate_normal(mean=mu, cov=cov).pdf(z)
        return out


def measure(model: FieldModel, mp: MappingParams, q_true: np.ndarray, tick: int, seed: int) -> CellObs:
    """Every agent's cell measurements at ``tick`` (rows sorted by (agent, cell))."""
    c = model.centers
    d = q_true[:, None, :2] - c[None, :, :]
    dist2 = np.einsum("ick,ick->ic", d, d)
    hit = dist2 <= mp.cell_range_m ** 2
    rows, cells = np.nonzero(hit)
    var = variance(dist2[rows, cells], mp.cell_range_m, mp.c_v)
    z = np.empty(len(rows))
    bounds = np.searchsorted(rows, np.arange(len(q_true) + 1))
    for i in range(len(q_true)):
        a, b = bounds[i], bounds[i + 1]
        if b > a:
            z[a:b] = np.random.default_rng([seed, i, STREAM, int(tick)]).standard_normal(len(c))[cells[a:b]]
    return CellObs(rows, cells, model.truth[cells] + np.sqrt(var) * z, var)


class CentralFusion:
    """Inverse-variance fusion of every measurement of the run (a world-side reference)."""

    def __init__(self, n_cells: int) -> None:
        self.num = np.zeros(n_cells)
        self.den = np.zeros(n_cells)
        self.measurements = np.zeros(n_cells, dtype=np.int64)

    def add(self, obs: CellObs) -> None:
        np.add.at(self.num, obs.cell, obs.value / obs.var)
        np.add.at(self.den, obs.cell, 1.0 / obs.var)
        np.add.at(self.measurements, obs.cell, 1)

    def estimate(self) -> np.ndarray:
        return np.where(self.den > 0, self.num / np.where(self.den > 0, self.den, 1.0), np.nan)


def resolve_boustrophedon(sc, t):
    """A ``kind = "boustrophedon"`` target as the equivalent ``path`` target (agent/mapping/path.py)."""
    import msgspec


    f = sc.field
    wps, times = boustrophedon(tuple(f.min_m), tuple(f.max_m), sc.swarm.n, sc.control.d_m, sc.sensing.cell_range_m,
                               t.speed_mps, t.overlap, t.appear_s)
    return msgspec.structs.replace(t, kind="path", waypoints_m=wps.tolist(), times_s=times.tolist())


def _spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    """Rank correlation of confidence and |error| over the observed cells (< 0: more confident, smaller error)."""
    from scipy.stats import spearmanr

    if a.size < 3 or np.all(a == a[0]) or np.all(b == b[0]):
        return None
    return float(spearmanr(a, b).statistic)


def _rmse(err: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(err ** 2))) if err.size else None


def map_summary(model: FieldModel, mem, central: CentralFusion, mp: MappingParams, steps: int,
                n_agents: int) -> dict[str, object]:
    """The Chapter 6 summary keys over the agents' final maps (``MapMemory``)."""

    est, conf, avg, seen = built_map(mem)
    truth = model.truth
    err = (est - truth)[seen]
    cen = central.estimate()
    cen_seen = central.den > 0
    conf_seen = conf[seen]
    mean = float(conf_seen.mean()) if conf_seen.size else 0.0
    # border cells: the outer ring of the grid
    nx, ny = model.grid.cells
    ix, iy = np.arange(nx * ny) % nx, np.arange(nx * ny) // nx
    border = (ix == 0) | (iy == 0) | (ix == nx - 1) | (iy == ny - 1)
    msgs = int(mem.sent_msgs.sum())
    out = {
        "map_rmse": _rmse(err),
        "map_rmse_centralized": _rmse((cen - truth)[cen_seen]),
        "map_rmse_normal_average": _rmse((avg - truth)[seen]),
        "map_max_error": float(np.abs(err).max()) if err.size else None,
        "map_rmse_border": _rmse((est - truth)[seen & border]),
        "map_rmse_interior": _rmse((est - truth)[seen & ~border]),
        "confidence_min": float(conf_seen.min()) if conf_seen.size else 0.0,
        "confidence_mean": mean,
        "confidence_cv": float(conf_seen.std() / mean) if mean > 0 else None,
        "confidence_mean_border": float(conf[seen & border].mean()) if (seen & border).any() else None,
        "confidence_mean_interior": float(conf[seen & ~border].mean()) if (seen & ~border).any() else None,
        "confidence_below_low": int((conf_seen < mp.confidence_low).sum()),
        "cells": int(len(truth)),
        "cells_unobserved": int((~seen).sum()),
        "wasted_measurements": int(mem.wasted.sum()),
        "measurements": int(central.measurements.sum()),
        "cf_rounds_per_step": int(mem.rounds),
        "measurement_steps": int(mem.steps),
        "messages": msgs,
        "cf_bytes": int(mem.sent_bytes.sum()),
        "cf_cells": int(mem.sent_cells.sum()),
        "cf_messages_per_agent_step": msgs / max(1, n_agents * steps),
        "cf_bytes_per_agent_step": float(mem.sent_bytes.sum()) / max(1, n_agents * steps),
        "confidence_error_spearman": _spearman(conf_seen, np.abs(err)),
        "filter": mp.filter,
        "fusion": mp.fusion,
    }
    return out
