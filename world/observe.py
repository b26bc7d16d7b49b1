"""What each agent's sensors give it at tick k (the content of ``agent/<id>/obs``).

Shared by the world process and the batch engine so both feed the laws the same floats.
Noise hooks draw from per-agent streams (zero by default; the noise issue fills them in).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.control.flocking import Edges
from world.physics import TargetPath
from world.radio import link_edges
from world.scenario import Scenario

__all__ = ["Observation", "observe", "target_truth"]


@dataclass(frozen=True)
class Observation:
    q: np.ndarray
    """(n, dim) own position as measured [m]."""
    p: np.ndarray
    """(n, dim) own velocity as measured [m/s]."""
    edges: Edges
    """The radio's link set this tick (true positions)."""
    sensed: np.ndarray
    """(n,) bool: agent senses its target this tick."""
    target_q: np.ndarray
    """(n, dim) sensed target position (valid where ``sensed``)."""
    target_p: np.ndarray
    """(n, dim) sensed target velocity."""


def target_truth(paths: list[TargetPath], t_s: float) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """(q, p) of every target at t, None for targets not present."""
    return [(tp.position(t_s), tp.velocity(t_s)) if tp.active(t_s) else None for tp in paths]


def observe(sc: Scenario, q: np.ndarray, p: np.ndarray, t_s: float, paths: list[TargetPath],
            target_of: np.ndarray) -> Observation:
    """Observation of every agent; ``target_of[i]`` is the target index agent i tracks."""
    n, dim = q.shape
    edges = link_edges(q, sc.radio_range_m)
    truth = target_truth(paths, t_s)
    sensed = np.zeros(n, dtype=bool)
    tq = np.zeros((n, dim))
    tp = np.zeros((n, dim))
    for k, tr in enumerate(truth):
        if tr is None:
            continue
        rows = target_of == k
        if not rows.any():
            continue
        dist = np.linalg.norm(q[rows] - tr[0], axis=1)
        hit = np.zeros(n, dtype=bool)
        hit[np.flatnonzero(rows)[dist <= sc.sensing.target_range_m]] = True
        sensed |= hit
        tq[hit] = tr[0]
        tp[hit] = tr[1]
    return Observation(q=q.copy(), p=p.copy(), edges=edges, sensed=sensed, target_q=tq, target_p=tp)
