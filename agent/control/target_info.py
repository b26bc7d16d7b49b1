"""Target information by own sensing or multi-hop relaying (Section 2.2.2's assumption).

An agent that senses the target uses its own measurement. Any other agent adopts the
freshest estimate among its own last one and those its neighbours broadcast this tick
(largest sensing stamp; ties go to the smaller source id), so information spreads one
hop per tick. A relayed estimate is extrapolated with its velocity over its age.

Pure and vectorised over rows, shared by the batch engine and the node.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.control import kernel
from agent.core.graph import Edges

__all__ = ["TargetBeliefs", "relay_update", "NO_STAMP"]

NO_STAMP = -1
"""Stamp of "no estimate"."""


@dataclass
class TargetBeliefs:
    """Per-row target estimates: what each agent knows about its target."""

    pos_m: np.ndarray
    """(n, dim) estimated target position at the sensing tick [m]."""
    vel_mps: np.ndarray
    """(n, dim) estimated target velocity [m/s]."""
    stamp: np.ndarray
    """(n,) tick at which the estimate was sensed (NO_STAMP: none)."""
    source: np.ndarray
    """(n,) id of the agent that sensed it."""
    target: np.ndarray | None = None
    """(n,) index of the target the estimate is about (default 0)."""

    def __post_init__(self) -> None:
        if self.target is None:
            self.target = np.zeros(len(self.stamp), dtype=np.int64)

    @staticmethod
    def empty(n: int, dim: int) -> "TargetBeliefs":
        return TargetBeliefs(
            np.zeros((n, dim)), np.zeros((n, dim)), np.full(n, NO_STAMP, dtype=np.int64), np.full(n, -1, dtype=np.int64)
        )

    def copy(self) -> "TargetBeliefs":
        return TargetBeliefs(self.pos_m.copy(), self.vel_mps.copy(), self.stamp.copy(), self.source.copy(),
                             self.target.copy())

    def forget(self, mask: np.ndarray) -> None:
        """Drop the estimates of rows in ``mask`` (in place)."""
        self.stamp[mask] = NO_STAMP
        self.source[mask] = -1

    @property
    def known(self) -> np.ndarray:
        return self.stamp != NO_STAMP

    def take(self, idx: np.ndarray) -> "TargetBeliefs":
        return TargetBeliefs(self.pos_m[idx], self.vel_mps[idx], self.stamp[idx], self.source[idx], self.target[idx])

    def at(self, tick: int, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Estimate extrapolated to ``tick``: q + p (tick - stamp) dt, and p."""
        age = np.where(self.known, tick - self.stamp, 0).astype(float)
        return self.pos_m + self.vel_mps * (age * dt_s)[:, None], self.vel_mps


def relay_update(sent: TargetBeliefs, edges: Edges, n_out: int, want: np.ndarray | None = None,
                 relay: bool = True) -> TargetBeliefs:
    """Freshest estimate among row i's own sent estimate and its neighbours' sent ones.

    ``sent`` covers every row of the view (controlled rows first); rows that sensed the
    target this tick already carry a stamp equal to the current tick, which nothing beats.
    ``want[i]`` is the target row i tracks: only estimates of that target count (none:
    all count). With ``relay=False`` a row keeps only its own estimate.
    """
    use_want = want is not None
    w = kernel.i64(want) if use_want else np.zeros(n_out, dtype=np.int64)
    best = kernel.relay_best(kernel.i64(sent.stamp), kernel.i64(sent.source), kernel.i64(sent.target), w, use_want,
                             kernel.ids(edges.i), kernel.ids(edges.j), n_out, relay)
    out = sent.take(best)
    if use_want:
        out.forget(out.target != w)
        out.target = w.copy()
    return out
