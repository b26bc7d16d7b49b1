"""Chapter 3 post-run metrics from the recorded trajectory (documented in docs/metrics.md):
the informed agents' overshoot (Section 3.1) and per-group D_tt, t_T, t_F (Section 3.3)."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from world.sim.metrics import connectivity

__all__ = ["informed_summary", "formation_variance", "group_summary"]


def informed_summary(t_s: list[float], positions: list[np.ndarray], targets: list[list], informed: list[int],
                     target_index: int) -> dict[str, float | None]:
    """Overshoot of the informed agents' mean position past the target.

    From the first recorded step with the target present, u0 is the unit vector from the
    informed mean to the target; overshoot = max_t (q_inf(t) - q_t(t)) . u0 (>= 0), also given
    relative to the initial distance.
    """
    idx = [k for k, tg in enumerate(targets) if len(tg) > target_index and tg[target_index] is not None]
    if not informed or not idx:
        return {"informed": informed, "overshoot_m": None, "overshoot_ratio": None, "initial_distance_m": None}
    k0 = idx[0]
    start = positions[k0][informed].mean(axis=0)
    tgt0 = np.asarray(targets[k0][target_index])
    d0 = float(np.linalg.norm(tgt0 - start))
    u0 = (tgt0 - start) / d0 if d0 > 0 else np.zeros_like(tgt0)
    ahead = [float((positions[k][informed].mean(axis=0) - np.asarray(targets[k][target_index])) @ u0) for k in idx]
    dist = [float(np.linalg.norm(positions[k][informed].mean(axis=0) - np.asarray(targets[k][target_index])))
            for k in idx]
    over = max(0.0, max(ahead))
    return {"informed": informed, "initial_distance_m": d0, "overshoot_m": over,
            "overshoot_ratio": over / d0 if d0 > 0 else None, "final_distance_m": dist[-1],
            "min_distance_m": min(dist), "min_distance_t_s": t_s[idx[int(np.argmin(dist))]]}


def formation_variance(q: np.ndarray, r: float) -> float:
    """Var(||q_i - q_j||) over the edges within r of one group (t_F's condition, Section 3.3.3);
    inf while the group's own graph is not connected (it has not formed *a* network yet)."""
    if len(q) < 2:
        return 0.0
    pairs = cKDTree(q).query_pairs(r, output_type="ndarray")
    if len(pairs) == 0 or connectivity(q, r) < 1.0:
        return math.inf
    dist = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=1)
    return float(np.var(dist))


def group_summary(t_s: list[float], positions: list[np.ndarray], targets: list[list], groups: list[np.ndarray],
                  r: float, theta_t: float, theta_f: float, split_index: int) -> list[dict]:
    """Per group, from the recorded step ``split_index`` (when the groups were formed):
    D_tt (sum over members of the path length until the group's CoM first gets within Theta_T of
    its target; also per member, ``travel_distance_mean``, and the CoM's own path length,
    ``travel_distance_com``: Table 3.1 does not say which it means), t_T (that time), t_F (first time the neighbour-distance variance <= Theta_F)."""
    if not groups or split_index >= len(groups):
        return []
    out = []
    final = groups[-1]
    for g in sorted(set(groups[split_index].tolist()) | set(final.tolist())):
        members = np.flatnonzero(groups[split_index] == g)
        t0 = t_s[split_index]
        t_track = t_form = None
        travel = travel_com = 0.0
        for k in range(split_index, len(t_s)):
            tg = targets[k][g] if g < len(targets[k]) else None
            q = positions[k][members]
            if k > split_index and t_track is None:
                prev = positions[k - 1][members]
                travel += float(np.linalg.norm(q - prev, axis=1).sum())
                travel_com += float(np.linalg.norm(q.mean(axis=0) - prev.mean(axis=0)))
            if tg is not None and t_track is None and np.linalg.norm(q.mean(axis=0) - np.asarray(tg)) <= theta_t:
                t_track = t_s[k] - t0
            if t_form is None and formation_variance(q, r) <= theta_f:
                t_form = t_s[k] - t0
        final_members = np.flatnonzero(final == g)
        tg0 = targets[split_index][g] if g < len(targets[split_index]) else None
        to_target = (float(np.linalg.norm(positions[split_index][members] - np.asarray(tg0), axis=1).sum())
                     if tg0 is not None and len(members) else None)
        out.append({"id": int(g), "target": int(g), "size": int(len(members)), "members": members.tolist(),
                    "connectivity_at_split": connectivity(positions[split_index][members], r) if len(members) else None,
                    "connectivity_final": (connectivity(positions[-1][final_members], r)
                                           if len(final_members) else None),
                    "tracking_time_s": t_track, "formation_time_s": t_form,
                    "travel_distance": travel if t_track is not None else None,
                    "travel_distance_mean": travel / len(members) if t_track is not None and len(members) else None,
                    "travel_distance_com": travel_com if t_track is not None else None,
                    "target_distance_sum": to_target,
                    "final_size": int(np.sum(final == g))})
    return out
