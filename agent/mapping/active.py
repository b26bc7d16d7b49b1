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

Sums run over cells in index order per row (one row's result does not depend on the others).
"""

from __future__ import annotations

import numpy as np

from agent.control.primitives import bump, sigma_1, sigma_norm, sigma_norm_scalar

__all__ = ["distance_factor", "attraction", "repulsion"]


def distance_factor(conf_cov: np.ndarray, cov: np.ndarray, w_d: float, c: float) -> np.ndarray:
    """d_new / d per row (Algorithm 7). ``conf_cov`` (n, C) confidences, ``cov`` (n, C) covered."""
    delta = np.where(cov, w_d - conf_cov, 0.0)
    low = cov & (delta > 0)
    m = low.sum(axis=1)
    mean = np.where(m > 0, np.where(low, delta, 0.0).sum(axis=1) / np.maximum(m, 1), 0.0)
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


def attraction(q: np.ndarray, centers: np.ndarray, conf: np.ndarray, cov: np.ndarray, w_low: float, c_a: float,
               r_s: float, eps: float, h: float) -> np.ndarray:
    """f_att (n, 2) of (6.46)."""
    s, n_ik, r_a = _cell_terms(q, centers, r_s, eps)
    delta = w_low - conf
    low = cov & (delta > 0)
    c_k = c_a * delta / np.sqrt(1.0 + delta * delta)
    phi = bump(s / r_a, h) * s / np.sqrt(1.0 + s * s)
    return _sum_cells(np.where(low, c_k * phi, 0.0), n_ik)


def repulsion(q: np.ndarray, centers: np.ndarray, conf: np.ndarray, cov: np.ndarray, w_high: float, c_r: float,
              r_s: float, eps: float, h: float) -> np.ndarray:
    """f_rep (n, 2) of (6.48)."""
    s, n_ik, r_a = _cell_terms(q, centers, r_s, eps)
    delta = w_high - conf
    high = cov & (delta < 0)
    c_k = c_r * np.abs(delta) / np.sqrt(1.0 + delta * delta)
    phi = bump(s / r_a, h) * (sigma_1(s - r_a) - 1.0)
    return _sum_cells(np.where(high, c_k * phi, 0.0), n_ik)
