"""Active sensing (Section 6.5): controllers driven by each agent's own confidence map.

Inputs per controlled row i: its position q_i, the cell centres q_c^k it covers (O_i^c of
(6.41): within r^s) and its confidence Wbar_i^k of those cells.

* ``distance_factor`` (Algorithm 7): Delta^k = W_d - Wbar^k over the covered cells; if M > 0
  of them have Delta > 0, d_new = d - (K^c / M) sum Delta with K^c = d / (mean Delta + c),
  i.e. d_new = d c / (mean Delta + c) (> 0 for any c > 0); else d_new = d. Returns
  d_new / d per row. W_d is W_d^L.
* ``attraction`` (Algorithm 8 / the first sum of 6.46): over O_i^L (covered cells with
  Wbar < W_d^L), C_k = c_a Delta / sqrt(1 + Delta^2) with Delta = W_d^L - Wbar, and
  f_att = sum_k C_k phi_att(||q_c - q_i||_sigma) n_ik, phi_att(s) = rho_h(s / r_alpha^s) s /
  sqrt(1 + s^2), n_ik = (q_c - q_i) / sqrt(1 + eps ||q_c - q_i||^2). The sign is that of (6.46)
  (towards the cell: attraction); Algorithm 8 prints a leading minus, which would repel.
* ``repulsion`` (Algorithm 9 / the first sum of 6.48): over O_i^H (covered cells with
  Wbar > W_d^H), C_k = c_r |Delta| / sqrt(1 + Delta^2), Delta = W_d^H - Wbar, and
  f_rep = sum_k C_k phi_rep(s) n_ik with phi_rep(s) = rho_h(s / r_alpha^s)
  (sigma_1(s - r_alpha^s) - 1) <= 0: away from the cell.

* ``confidence_bounds``: W_d^L and W_d^H per row. ``absolute`` (as written): the configured
  numbers. ``mean`` (our corrected variant, docs/claims.md C6.4): the run's own scale, the
  configured pair divided by its midpoint, times the row's mean confidence over the cells it has
  some confidence in (0 before it has any). The printed 0.5e5 / 1.9e5 become 0.417 and 1.583 x
  that mean: the dissertation's ratio, whatever unit the confidence is in. Our confidence sums
  the observers' average 1/V per measurement step, a unit in which no cell ever reaches the
  printed (or /100) W_d^H, so (6.48)'s repulsion never acts with absolute bounds.

Sums run over cells in index order per row (one row's result does not depend on the others).
"""

from __future__ import annotations

import numpy as np

from agent.control.primitives import bump, sigma_1, sigma_norm, sigma_norm_scalar

__all__ = ["confidence_bounds", "distance_factor", "attraction", "repulsion"]


def confidence_bounds(conf: np.ndarray, low: float, high: float, scale: str) -> tuple[np.ndarray, np.ndarray]:
    """(W_d^L, W_d^H), each (n, 1), for the rows' confidence maps ``conf`` (n, C) (module docstring)."""
    n = conf.shape[0]
    if scale == "absolute":
        return np.full((n, 1), float(low)), np.full((n, 1), float(high))
    if scale != "mean":
        raise ValueError(f"unknown confidence scale {scale!r}")
    seen = conf > 0.0
    count = seen.sum(axis=1)
    mean = np.where(count > 0, np.where(seen, conf, 0.0).sum(axis=1) / np.maximum(count, 1), 0.0)[:, None]
    mid = 0.5 * (float(low) + float(high))
    if mid <= 0.0:
        return np.zeros((n, 1)), np.zeros((n, 1))
    return (float(low) / mid) * mean, (float(high) / mid) * mean


def distance_factor(conf_cov: np.ndarray, cov: np.ndarray, w_d: float | np.ndarray, c: float | np.ndarray
                    ) -> np.ndarray:
    """d_new / d per row (Algorithm 7). ``conf_cov`` (n, C) confidences, ``cov`` (n, C) covered,
    ``w_d`` a number or (n, 1) per row; ``c`` a number or (n,) per row."""
    delta = np.where(cov, w_d - conf_cov, 0.0)
    low = cov & (delta > 0)
    m = low.sum(axis=1)
    mean = np.where(m > 0, np.where(low, delta, 0.0).sum(axis=1) / np.maximum(m, 1), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(m > 0, c / (mean + c), 1.0)


def _cell_terms(q: np.ndarray, centers: np.ndarray, r_s: float, eps: float) -> tuple[np.ndarray, np.ndarray, float]:
    z = centers[None, :, :] - q[:, None, :2]                      # (n, C, 2): q_c - q_i
    s = sigma_norm(z, eps)                                         # ||q_c - q_i||_sigma
    n_ik = z / np.sqrt(1.0 + eps * np.einsum("ick,ick->ic", z, z))[..., None]
    return s, n_ik, sigma_norm_scalar(r_s, eps)


def _sum_cells(coef: np.ndarray, n_ik: np.ndarray) -> np.ndarray:
    """sum_k coef[i, k] n_ik[i, k] in cell order (sequential, per row)."""
    out = np.zeros((coef.shape[0], 2))
    for axis in range(2):
        vals = coef * n_ik[..., axis]
        out[:, axis] = np.cumsum(vals, axis=1)[:, -1] if vals.shape[1] else 0.0
    return out


def attraction(q: np.ndarray, centers: np.ndarray, conf: np.ndarray, cov: np.ndarray, w_low: float | np.ndarray,
               c_a: float, r_s: float, eps: float, h: float) -> np.ndarray:
    """f_att (n, 2) of (6.46); ``w_low`` a number or (n, 1) per row."""
    s, n_ik, r_a = _cell_terms(q, centers, r_s, eps)
    delta = w_low - conf
    low = cov & (delta > 0)
    c_k = c_a * delta / np.sqrt(1.0 + delta * delta)
    phi = bump(s / r_a, h) * s / np.sqrt(1.0 + s * s)
    return _sum_cells(np.where(low, c_k * phi, 0.0), n_ik)


def repulsion(q: np.ndarray, centers: np.ndarray, conf: np.ndarray, cov: np.ndarray, w_high: float | np.ndarray,
              c_r: float, r_s: float, eps: float, h: float) -> np.ndarray:
    """f_rep (n, 2) of (6.48); ``w_high`` a number or (n, 1) per row."""
    s, n_ik, r_a = _cell_terms(q, centers, r_s, eps)
    delta = w_high - conf
    high = cov & (delta < 0)
    c_k = c_r * np.abs(delta) / np.sqrt(1.0 + delta * delta)
    phi = bump(s / r_a, h) * (sigma_1(s - r_a) - 1.0)
    return _sum_cells(np.where(high, c_k * phi, 0.0), n_ik)
