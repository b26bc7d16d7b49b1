"""Run metrics (documented in docs/metrics.md). Pure functions over ground truth."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

__all__ = [
    "connectivity",
    "com_error",
    "velocity_mismatch",
    "min_pair_distance",
    "close_pairs",
    "obstacle_clearance",
    "deviation_energy",
    "past_gate",
    "mean_degree",
    "rms_radius",
    "connected_from",
    "Recorder",
]


def _components(q: np.ndarray, r: float) -> int:
    n = len(q)
    pairs = cKDTree(q).query_pairs(r, output_type="ndarray")
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else coo_matrix((n, n))
    return int(connected_components(adj, directed=False)[0])


def connectivity(q: np.ndarray, r: float) -> float:
    """C(t) = rank(L(t)) / (n - 1); rank(L) = n - (number of connected components)."""
    n = len(q)
    if n <= 1:
        return 1.0
    return (n - _components(q, r)) / (n - 1)


def com_error(q: np.ndarray, q_target: np.ndarray) -> float:
    """||q_bar - q_target||: distance from the network's CoM to the target [m]."""
    return float(np.linalg.norm(q.mean(axis=0) - q_target))


def velocity_mismatch(p: np.ndarray) -> float:
    """(1/n) sum_i ||p_i - p_bar||^2 [m^2/s^2]: zero when all velocities agree."""
    dev = p - p.mean(axis=0)
    return float(np.einsum("ik,ik->", dev, dev) / len(p))


def min_pair_distance(q: np.ndarray) -> float:
    if len(q) < 2:
        return math.inf
    dist, _ = cKDTree(q).query(q, k=2)
    return float(dist[:, 1].min())


def close_pairs(q: np.ndarray, threshold: float) -> set[tuple[int, int]]:
    return {(int(a), int(b)) for a, b in cKDTree(q).query_pairs(threshold, output_type="ndarray")}


def obstacle_clearance(q: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(n,) distance of each agent to the nearest obstacle boundary [m] (inf if none)."""
    if len(radii) == 0:
        return np.full(len(q), math.inf)
    d = np.linalg.norm(q[:, None, :] - centers[None, :, :], axis=2) - radii[None, :]
    return d.min(axis=1)


def deviation_energy(q: np.ndarray, r: float, d: float) -> float:
    """Lattice deviation energy 1/(|E|+1) sum_{(i,j) in E} (||q_j - q_i|| - d)^2 [m^2]."""
    pairs = cKDTree(q).query_pairs(r, output_type="ndarray")
    if len(pairs) == 0:
        return 0.0
    dist = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1)
    return float(np.sum((dist - d) ** 2) / (len(pairs) + 1))


def mean_degree(q: np.ndarray, r: float) -> float:
    """Mean number of neighbours within r per agent (true positions)."""
    if len(q) < 2:
        return 0.0
    return 2.0 * len(cKDTree(q).query_pairs(r, output_type="ndarray")) / len(q)


def rms_radius(q: np.ndarray) -> float:
    """sqrt((1/n) sum_i ||q_i - q_bar||^2) [m]: the size of the network."""
    dev = q - q.mean(axis=0)
    return float(np.sqrt(np.einsum("ik,ik->", dev, dev) / len(q)))


def connected_from(steps: list[int], conn: np.ndarray) -> tuple[int | None, int | None]:
    """(first step with C = 1, first step from which C = 1 at every later recorded step)."""
    ok = conn >= 1.0 - 1e-12
    if not ok.any():
        return None, None
    first = steps[int(np.argmax(ok))]
    if not ok[-1]:
        return first, None
    broken = np.flatnonzero(~ok)
    return first, steps[int(broken[-1]) + 1] if broken.size else steps[0]


def past_gate(q: np.ndarray, a: np.ndarray, b: np.ndarray, side_of_start: float) -> int:
    """Agents on the far side of the line through obstacle centres a and b (2-D: x, y)."""
    ab = b[:2] - a[:2]
    rel = q[:, :2] - a[:2]
    cross = ab[0] * rel[:, 1] - ab[1] * rel[:, 0]
    return int(np.sum(np.sign(cross) == -np.sign(side_of_start)))


@dataclass
class Recorder:
    """Collects per-step metrics and a few snapshots; turns them into the summary."""

    r_m: float
    d_m: float
    r_prime_m: float
    collision_m: float
    centers: np.ndarray
    radii: np.ndarray
    gate: tuple[int, int] | None = None
    gate_after_s: float = 1.0
    from_s: float = 0.0
    """Count agents past the gap this long after the target crossed it (the same time for every law)."""
    rows: list[dict[str, float]] = field(default_factory=list)
    collided: set[tuple[int, int]] = field(default_factory=set)
    min_dist: float = math.inf
    initial_min_dist: float = math.inf
    min_clear: float = math.inf
    _gate_side: float | None = None
    _obstacle_steps: list[float] = field(default_factory=list)
    _all_errors: list[float] = field(default_factory=list)

    def observe(self, step: int, t_s: float, q: np.ndarray, p: np.ndarray, target_q: np.ndarray | None,
                extra: dict[str, float] | None = None) -> dict[str, float]:
        err = com_error(q, target_q) if target_q is not None else math.nan
        clear = obstacle_clearance(q, self.centers, self.radii)
        near = bool(np.any(clear <= self.r_prime_m))
        row = {
            "step": step,
            "t": t_s,
            "com_error": err,
            "connectivity": connectivity(q, self.r_m),
            "velocity_mismatch": velocity_mismatch(p),
            "min_distance": min_pair_distance(q),
            "min_obstacle_clearance": float(clear.min()) if len(clear) else math.inf,
            "deviation_energy": deviation_energy(q, self.r_m, self.d_m),
            "near_obstacle": float(near),
            "neighbours_mean": mean_degree(q, self.r_m),
            "rms_radius": rms_radius(q),
        }
        if self.gate is not None:
            a, b = self.centers[self.gate[0]], self.centers[self.gate[1]]
            if self._gate_side is None:
                ab, rel = b[:2] - a[:2], q.mean(axis=0)[:2] - a[:2]
                self._gate_side = float(ab[0] * rel[1] - ab[1] * rel[0]) or 1.0
            row["past_gap"] = past_gate(q, a, b, self._gate_side)
            if target_q is not None:
                row["target_past_gap"] = float(past_gate(target_q[None, :], a, b, self._gate_side))
        if extra:
            row.update(extra)
        if self.rows:  # the random initial placement is not a collision of the controller
            self.collided |= close_pairs(q, self.collision_m)
            self.min_dist = min(self.min_dist, row["min_distance"])
        else:
            self.initial_min_dist = row["min_distance"]
        self.min_clear = min(self.min_clear, row["min_obstacle_clearance"])
        if not math.isnan(err):
            self._all_errors.append(err)
            if near:
                self._obstacle_steps.append(err)
        self.rows.append(row)
        return row

    EMPTY_SUMMARY_KEYS = ("com_error_mean", "com_error_final", "com_error_obstacle_mean", "connectivity_min",
                          "connectivity_final", "connected_fraction", "min_inter_agent_distance",
                          "initial_min_distance", "min_obstacle_clearance", "velocity_mismatch_final",
                          "deviation_energy_final")

    def summary(self) -> dict[str, object]:
        """The summary numbers over the recorded rows; with none (a run stopped before its first
        step) every number is None and the counts are 0."""
        if not self.rows:
            return {**dict.fromkeys(self.EMPTY_SUMMARY_KEYS), "collisions": 0, "obstacle_window_steps": 0}
        conn = np.array([r["connectivity"] for r in self.rows])
        last = self.rows[-1]
        errs = self._all_errors

        def fin(x: float) -> float | None:
            return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else float(x)

        out: dict[str, object] = {
            "com_error_mean": fin(float(np.mean(errs))) if errs else None,
            "com_error_final": fin(last["com_error"]),
            "com_error_obstacle_mean": fin(float(np.mean(self._obstacle_steps))) if self._obstacle_steps else None,
            "connectivity_min": float(conn.min()),
            "connectivity_final": float(conn[-1]),
            "connected_fraction": float(np.mean(conn >= 1.0 - 1e-12)),
            "min_inter_agent_distance": fin(self.min_dist),
            "initial_min_distance": fin(self.initial_min_dist),
            "collisions": len(self.collided),
            "min_obstacle_clearance": fin(self.min_clear),
            "velocity_mismatch_final": fin(last["velocity_mismatch"]),
            "deviation_energy_final": fin(last["deviation_energy"]),
            "obstacle_window_steps": len(self._obstacle_steps),
        }
        steps = [int(r["step"]) for r in self.rows]
        first, stays = connected_from(steps, conn)
        out["first_connected_step"] = first
        out["connected_from_step"] = stays
        half = [r for r in self.rows if r["t"] >= 0.5 * last["t"] - 1e-12]
        out["neighbours_mean_late"] = float(np.mean([r["neighbours_mean"] for r in half]))
        out["rms_radius_late"] = float(np.mean([r["rms_radius"] for r in half]))
        late_err = [r["com_error"] for r in half if not math.isnan(r["com_error"])]
        out["com_error_mean_late"] = float(np.mean(late_err)) if late_err else None
        late = np.array([r["connectivity"] for r in self.rows if r["t"] >= self.from_s - 1e-12])
        if self.from_s > 0 and late.size:
            out["connectivity_min_from"] = float(late.min())
            out["connected_fraction_from"] = float(np.mean(late >= 1.0 - 1e-12))
        if self.gate is not None:
            past = [r["past_gap"] for r in self.rows]
            window = [r["past_gap"] for r in self.rows if r["near_obstacle"]]
            out["past_gap_final"] = int(past[-1])
            out["past_gap_obstacle_mean"] = float(np.mean(window)) if window else None
            crossed = [r["t"] for r in self.rows if r.get("target_past_gap")]
            out["past_gap_after_target"] = None
            if crossed and crossed[0] + self.gate_after_s <= self.rows[-1]["t"] + 1e-9:
                t_at = crossed[0] + self.gate_after_s
                row = min(self.rows, key=lambda r: abs(r["t"] - t_at))
                out["past_gap_after_target"] = int(row["past_gap"])
            out["target_gap_crossing_s"] = crossed[0] if crossed else None
        return out
