"""Consensus weights of Chapter 6, as dense matrices (the central reference) and per link.

* Weight Design 1 (6.15): w_ij = c_1^w / (V_i + V_j) for a neighbour j, w_ii = 1 - sum_j w_ij.
  Bound (6.18): 0 < c_1^w < 2 c_v / ((r^s)^2 |N_i|) keeps w_ii > 0. W is symmetric, so CF1
  converges to the plain average of the measurements, not to (6.7).
* Weight Design 2 (6.21): w_ii = c_2^w / V_i, w_ij = (1 - w_ii) / |N_i|. Bound (6.23):
  0 < c_2^w < c_v / (r^s)^2. W is row-stochastic but not symmetric: CF1 converges to pi^T m,
  pi the left Perron vector (pi_i ~ |N_i| / (1 - w_ii) on a graph where each row spreads
  evenly), not to (6.7).
* Metropolis (6.26): w_ij = 1 / (1 + max(|N_i|, |N_j|)), w_ii = 1 - sum_j w_ij: doubly
  stochastic on a symmetric graph, so the iteration converges to the plain average.

An agent with no neighbour (|N_i| = 0) keeps its value: w_ii = 1 (6.19 would divide by 0).
Neighbours are the agents that hear each other *and observe the cell* (consensus over the
observers of a cell only).
"""

from __future__ import annotations

import numpy as np

__all__ = ["wd1_bound", "wd2_bound", "wd1_matrix", "wd2_matrix", "metropolis_matrix", "matrix",
           "link_weights"]


def wd1_bound(r_s: float, c_v: float, degree: int | np.ndarray) -> float | np.ndarray:
    """Upper bound (6.18) on c_1^w for a node with ``degree`` neighbours (equal r^s)."""
    return 2.0 * c_v / (r_s * r_s * np.maximum(degree, 1))


def wd2_bound(r_s: float, c_v: float) -> float:
    """Upper bound (6.23) on c_2^w."""
    return c_v / (r_s * r_s)


def _deg(adj: np.ndarray) -> np.ndarray:
    return adj.sum(axis=1)


def _fill_diagonal(w: np.ndarray) -> np.ndarray:
    np.fill_diagonal(w, 0.0)
    np.fill_diagonal(w, 1.0 - w.sum(axis=1))
    return w


def wd1_matrix(var: np.ndarray, adj: np.ndarray, c1: float) -> np.ndarray:
    """(6.15) on the graph ``adj`` (n, n) bool, symmetric, no self loops."""
    w = np.where(adj, c1 / (var[:, None] + var[None, :]), 0.0)
    return _fill_diagonal(w)


def wd2_matrix(var: np.ndarray, adj: np.ndarray, c2: float) -> np.ndarray:
    """(6.21)."""
    deg = _deg(adj)
    self_w = np.where(deg > 0, c2 / var, 1.0)
    w = np.where(adj, ((1.0 - self_w) / np.maximum(deg, 1))[:, None], 0.0)
    np.fill_diagonal(w, self_w)
    return w


def metropolis_matrix(adj: np.ndarray) -> np.ndarray:
    """(6.26)."""
    deg = _deg(adj)
    w = np.where(adj, 1.0 / (1.0 + np.maximum(deg[:, None], deg[None, :])), 0.0)
    return _fill_diagonal(w)


def matrix(design: str, var: np.ndarray, adj: np.ndarray, c1: float, c2: float) -> np.ndarray:
    """The CF1 weight matrix of ``design`` (``ratio`` runs Metropolis filters)."""
    if design == "wd1":
        return wd1_matrix(var, adj, c1)
    if design == "wd2":
        return wd2_matrix(var, adj, c2)
    if design in ("metropolis", "ratio"):
        return metropolis_matrix(adj)
    raise ValueError(f"unknown filter {design!r}")


def link_weights(design: str, var_o: np.ndarray, deg_o: np.ndarray, link_o: np.ndarray, var_j: np.ndarray,
                 deg_j: np.ndarray, c1: float, c2: float) -> tuple[np.ndarray, np.ndarray]:
    """Per observation o (its variance, its degree among the cell's observers) and per link
    (o, j) (j's variance and degree): (w_self (E,), w_link (L,)) of ``design``.

    Row sums are 1 by construction; sums run in link order (``np.bincount``), so one row gets
    the same floats whether the links of other rows are present (batch) or not (a node).
    """
    n_obs = len(var_o)
    if design == "wd1":
        w_link = c1 / (var_o[link_o] + var_j)
        return 1.0 - np.bincount(link_o, weights=w_link, minlength=n_obs)[:n_obs], w_link
    if design == "wd2":
        self_w = np.where(deg_o > 0, c2 / var_o, 1.0)
        w_link = (1.0 - self_w[link_o]) / np.maximum(deg_o[link_o], 1)
        return self_w, w_link
    if design in ("metropolis", "ratio"):
        w_link = 1.0 / (1.0 + np.maximum(deg_o[link_o], deg_j))
        return 1.0 - np.bincount(link_o, weights=w_link, minlength=n_obs)[:n_obs], w_link
    raise ValueError(f"unknown filter {design!r}")
