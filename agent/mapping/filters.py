"""Consensus filters 1 and 2 of Section 6.3.2, and the corrected ``ratio`` filter.

One iteration of (6.6) / (6.25) for every observation o = (agent, cell) of the controlled rows:

    x_o(l+1) = w_self[o] x_o(l) + sum_{links (o, j)} w_link x_j(l)

summed per observation with ``np.bincount`` in link order (links sorted by observation, then
by neighbour id), so a node (one row) and the batch engine (every row) add the same floats
in the same order. Which value each filter iterates (``initial``):

============  ==========================  ==========================  ====================
filter        CF1 state x (weights)       CF2 state y (Metropolis)    E, W after l_c
============  ==========================  ==========================  ====================
wd1           m (6.15)                    w_ii of (6.15)              x, y
wd2           m (6.21)                    w_ii = c_2^w / V (6.20)     x, y
metropolis    m (6.26)                    1 / V                       x, y
ratio         (1/V) m (6.26)              1 / V                       x / y, y
============  ==========================  ==========================  ====================

``ratio`` (ours): two average-consensus filters with doubly stochastic weights converge to
avg(w m) and avg(w); their ratio is (6.7) with w = 1/V exactly, on any connected set of
observers. The dense ``reference`` runs any filter on an (n, n) graph (the CF test, tests).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.mapping.weights import matrix, metropolis_matrix, wd1_matrix, wd2_matrix

__all__ = ["cf_step", "initial", "FilterRun", "reference", "perron_limit", "iterations_to", "weighted_average"]


def cf_step(x: np.ndarray, x_j: np.ndarray, w_self: np.ndarray, w_link: np.ndarray, link_o: np.ndarray) -> np.ndarray:
    """One iteration of (6.6) over observations (E,) with links (L,) sorted by observation."""
    return w_self * x + np.bincount(link_o, weights=w_link * x_j, minlength=len(x))[: len(x)]


def initial(design: str, m: np.ndarray, var: np.ndarray, w_self_design: np.ndarray, c2: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """(x(0), y(0)) of ``design`` for measurements m, variances V, and the design's w_ii."""
    if design == "wd1":
        return m.copy(), w_self_design.copy()
    if design == "wd2":
        return m.copy(), c2 / var
    if design == "metropolis":
        return m.copy(), 1.0 / var
    if design == "ratio":
        return m / var, 1.0 / var
    raise ValueError(f"unknown filter {design!r}")


def perron_limit(w: np.ndarray, x0: np.ndarray) -> float:
    """lim_l W^l x0 on a connected graph: pi^T x0, pi the left Perron vector (pi^T W = pi^T)."""
    import scipy.linalg  # here, not at import: scipy.linalg costs every agent process ~0.25 s of start-up

    vals, vecs = scipy.linalg.eig(w.T)
    k = int(np.argmin(np.abs(vals - 1.0)))
    pi = np.real(vecs[:, k])
    pi = pi / pi.sum()
    return float(pi @ x0)


def weighted_average(m: np.ndarray, w: np.ndarray) -> float:
    """E of (6.7): sum w_ii m_i / sum w_ii."""
    return float(np.sum(w * m) / np.sum(w))


@dataclass(frozen=True)
class FilterRun:
    """A filter run on a dense graph: each node's estimate per iteration and its limit."""

    design: str
    estimates: np.ndarray
    """(iterations + 1, n) E_i(l): x (or x / y for ratio)."""
    confidence: np.ndarray
    """(iterations + 1, n) y_i(l) (CF2, Metropolis)."""
    limit: float
    """Where every node's estimate converges (pi^T x0; ratio: (6.7) with w = 1/V)."""
    weighted_average: float
    """E of (6.7) with this filter's w_ii (metropolis and ratio: w = 1/V)."""
    plain_average: float
    """mean of the measurements."""
    w_self: np.ndarray
    """(n,) the w_ii used in (6.7)."""


def reference(design: str, m: np.ndarray, var: np.ndarray, adj: np.ndarray, iterations: int, c1: float,
              c2: float) -> FilterRun:
    """Run ``design`` for ``iterations`` on the dense graph ``adj`` (central reference)."""
    w = matrix(design, var, adj, c1, c2)
    if design == "wd1":
        w_ii = np.diag(wd1_matrix(var, adj, c1)).copy()
    elif design == "wd2":
        w_ii = c2 / var
    else:
        w_ii = 1.0 / var
    x0, y0 = initial(design, m, var, np.diag(w).copy(), c2)
    wm = metropolis_matrix(adj)
    xs = np.empty((iterations + 1, len(m)))
    ys = np.empty_like(xs)
    x, y = x0, y0
    xs[0], ys[0] = x, y
    for it in range(iterations):
        x, y = w @ x, wm @ y
        xs[it + 1], ys[it + 1] = x, y
    if design == "ratio":
        est = xs / ys
        limit = weighted_average(m, w_ii)
    else:
        est = xs
        limit = perron_limit(w, x0)
    return FilterRun(design, est, ys, limit, weighted_average(m, w_ii), float(np.mean(m)), w_ii)


def iterations_to(est: np.ndarray, limit: float, tol: float) -> tuple[int | None, int | None]:
    """(first l from which every node stays within ``tol`` of ``limit``, the node that got there
    last); (None, None) if the run ends before."""
    err = np.abs(est - limit)
    above = err > tol
    if above[-1].any():
        return None, None
    last = np.where(above.any(axis=0), len(est) - 1 - np.argmax(above[::-1], axis=0), -1)
    return int(last.max() + 1), int(np.argmax(last))
