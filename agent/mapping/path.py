"""The virtual leader's boustrophedon path (Section 6.4), sized from the field, n and r^s.

The leader knows n and the lattice distance d, so it knows the flock's size: n agents on an
alpha-lattice cover about n (sqrt(3)/2) d^2, a disc of radius R = d sqrt(n sqrt(3) / (2 pi)).
Cells within r^s of some agent are measured, so one pass sweeps a strip of width
2 (R + r^s). Lanes run along x, ``overlap`` of a strip apart less (lane spacing
(1 - overlap) 2 (R + r^s)); the first lane lies half a spacing inside the field's lower edge
and lanes are added until the upper edge is within half a spacing of the last one. The
leader moves at constant speed; ``waypoints`` returns the corners and the times it passes them.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["flock_radius", "lane_spacing", "boustrophedon", "covered_by_path"]


def flock_radius(n: int, d_m: float) -> float:
    """Radius R [m] of a disc holding n agents on a hexagonal lattice of spacing d."""
    return d_m * math.sqrt(n * math.sqrt(3.0) / (2.0 * math.pi))


def lane_spacing(n: int, d_m: float, r_s: float, overlap: float = 0.25) -> float:
    """Distance between two lanes [m]."""
    if not 0.0 <= overlap < 1.0:
        raise ValueError(f"overlap must be in [0, 1), got {overlap}")
    return (1.0 - overlap) * 2.0 * (flock_radius(n, d_m) + r_s)


def boustrophedon(lo: tuple[float, float], hi: tuple[float, float], n: int, d_m: float, r_s: float,
                  speed_mps: float, overlap: float = 0.25, start_s: float = 0.0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(waypoints (W, 2) [m], times (W,) [s]) of the lawn-mower path over [lo, hi]."""
    if speed_mps <= 0:
        raise ValueError("speed_mps must be > 0")
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    spacing = lane_spacing(n, d_m, r_s, overlap)
    inset = min(0.5 * spacing, 0.5 * (hi_a[1] - lo_a[1]))
    height = hi_a[1] - lo_a[1] - 2.0 * inset
    lanes = max(1, int(math.ceil(height / spacing - 1e-9)) + 1)
    ys = np.linspace(lo_a[1] + inset, hi_a[1] - inset, lanes) if lanes > 1 else np.array([lo_a[1] + inset])
    x_in = min(r_s, 0.5 * (hi_a[0] - lo_a[0]))
    left, right = lo_a[0] + x_in, hi_a[0] - x_in
    pts = []
    for k, y in enumerate(ys):
        a, b = (left, right) if k % 2 == 0 else (right, left)
        pts += [(a, y), (b, y)]
    wps = np.asarray(pts, dtype=float)
    seg = np.linalg.norm(np.diff(wps, axis=0), axis=1)
    times = start_s + np.concatenate([[0.0], np.cumsum(seg)]) / speed_mps
    return wps, times


def covered_by_path(wps: np.ndarray, centers: np.ndarray, reach_m: float, step_m: float = 0.05) -> np.ndarray:
    """(C,) bool: cell centres within ``reach_m`` of the polyline (sampled every ``step_m``)."""
    pts = [wps[0]]
    for a, b in zip(wps[:-1], wps[1:]):
        k = max(1, int(math.ceil(np.linalg.norm(b - a) / step_m)))
        pts.extend(a + (b - a) * (np.arange(1, k + 1) / k)[:, None])
    pts = np.asarray(pts)
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(pts).query(centers)
    return dist <= reach_m
