"""Temporal fusion of Algorithm 6, Step 3: each agent's map over its measurement steps.

At measurement step t an agent that observed cell k has the spatial estimate E^k(t) and its
confidence W^k(t) from the consensus filters; an agent that did not has W^k(t) = 0.

* ``weighted``: Wbar(t) = W(0) + ... + W(t) (the sum includes t) and
  Ebar(t) = (Wbar(t-1) Ebar(t-1) + W(t) E(t)) / (Wbar(t-1) + W(t)), starting at the cell's
  first observation: Ebar is exactly the batch weighted mean sum W E / sum W.
* ``weighted_literal``: (6.37) as printed, Wbar(t) = W(t-1) + ... + W(0) (the sum stops at t-1),
  used in (6.39) as Wbar(t-1) = W(t-2) + ... + W(0). Started at the first observation
  ((6.38) assumes one at t = 0). Observed at two consecutive steps, the first observation
  gets weight 0. The confidence it reports is its Wbar(t).
* ``normal_average``: the unweighted running mean of E over the steps that observed the cell
  (confidence still sum W, so the active controllers work with it).

All three work on (n, C) arrays in place; pure numpy, elementwise (no summation order issue).
"""

from __future__ import annotations

import numpy as np

__all__ = ["FusionState", "fuse", "batch_weighted_mean"]


class FusionState:
    """Arrays of one map (n agents x C cells)."""

    def __init__(self, n: int, c: int) -> None:
        self.est = np.zeros((n, c))
        """Ebar: the fused estimate of the configured fusion."""
        self.conf = np.zeros((n, c))
        """Wbar: the confidence (weighted, normal_average: sum up to t; literal: up to t-1)."""
        self.acc = np.zeros((n, c))
        """weighted_literal: W(0) + ... + W(t-1) after step t-1 (unused by the others)."""
        self.avg = np.zeros((n, c))
        """Normal (unweighted) average of E, kept for every fusion as the baseline."""
        self.count = np.zeros((n, c), dtype=np.int64)
        """Measurement steps that observed the cell (the agent's measurements of it)."""


def fuse(st: FusionState, fusion: str, rows: np.ndarray, cells: np.ndarray, e: np.ndarray, w: np.ndarray) -> None:
    """One measurement step: (rows[o], cells[o]) observed with estimate e[o], confidence w[o]."""
    first = st.count[rows, cells] == 0
    st.count[rows, cells] += 1
    st.avg[rows, cells] += (e - st.avg[rows, cells]) / st.count[rows, cells]
    if fusion == "weighted":
        old = st.conf[rows, cells]
        new = old + w
        st.est[rows, cells] = np.where(first, e, (old * st.est[rows, cells] + w * e) / new)
        st.conf[rows, cells] = new
    elif fusion == "weighted_literal":
        # before this step: conf = W(0..t-2) (the Wbar(t-1) of (6.39)), acc = W(0..t-1)
        prev = st.conf[rows, cells]
        den = prev + w
        st.est[rows, cells] = np.where(first, e, (prev * st.est[rows, cells] + w * e) / den)
        wt = np.zeros_like(st.acc)
        wt[rows, cells] = w
        st.conf = st.acc.copy()      # Wbar(t) = W(0..t-1)
        st.acc = st.acc + wt         # W(0..t) for the next step
    elif fusion == "normal_average":
        st.est[rows, cells] = st.avg[rows, cells]
        st.conf[rows, cells] += w
    else:
        raise ValueError(f"unknown fusion {fusion!r}")


def batch_weighted_mean(e: np.ndarray, w: np.ndarray) -> float:
    """sum w e / sum w over one cell's observations (the reference of ``weighted``)."""
    return float(np.sum(w * e) / np.sum(w))
