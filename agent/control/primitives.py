"""Flocking primitives of Chapter 2 (Olfati-Saber's alpha/beta machinery).

Every function is pure and vectorised over a leading batch axis; vectors live on the
last axis (2-D or 3-D). Equation numbers refer to the dissertation.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "sigma_norm",
    "sigma_grad",
    "sigma_1",
    "bump",
    "phi",
    "phi_alpha",
    "phi_beta",
    "beta_agents",
]


def sigma_norm(z: np.ndarray, eps: float) -> np.ndarray:
    """sigma-norm (2.24) of vectors on the last axis: (sqrt(1 + eps |z|^2) - 1) / eps."""
    sq = np.einsum("...k,...k->...", z, z)
    return (np.sqrt(1.0 + eps * sq) - 1.0) / eps


def sigma_norm_scalar(x: float, eps: float) -> float:
    """sigma-norm of a scalar length (used for r_alpha = ||r||_sigma, d_alpha = ||d||_sigma)."""
    return float((np.sqrt(1.0 + eps * x * x) - 1.0) / eps)


def sigma_grad(z: np.ndarray, eps: float) -> np.ndarray:
    """n_ij (2.28) / n_hat (2.32): z / sqrt(1 + eps |z|^2), the gradient of the sigma-norm."""
    sq = np.einsum("...k,...k->...", z, z)
    return z / np.sqrt(1.0 + eps * sq)[..., None]


def sigma_1(z: np.ndarray) -> np.ndarray:
    """sigma_1(z) = z / sqrt(1 + z^2) for scalars (elementwise)."""
    return z / np.sqrt(1.0 + z * z)


def bump(z: np.ndarray, h: float) -> np.ndarray:
    """Bump function rho_h (2.27): 1 on [0, h), cosine fall-off on [h, 1], 0 elsewhere."""
    z = np.asarray(z, dtype=float)
    out = np.zeros_like(z)
    out[(z >= 0.0) & (z < h)] = 1.0
    mid = (z >= h) & (z <= 1.0)
    out[mid] = 0.5 * (1.0 + np.cos(np.pi * (z[mid] - h) / (1.0 - h)))
    return out


def phi(z: np.ndarray, a: float, b: float) -> np.ndarray:
    """Uneven sigmoid (2.26) with c = |a - b| / sqrt(4ab), so that phi(0) = 0."""
    c = abs(a - b) / np.sqrt(4.0 * a * b)
    return 0.5 * ((a + b) * sigma_1(z + c) + (a - b))


def phi_alpha(z: np.ndarray, r_alpha: float, d_alpha: float, h: float, a: float, b: float) -> np.ndarray:
    """Pairwise action function (2.25): rho_h(z / r_alpha) * phi(z - d_alpha)."""
    return bump(z / r_alpha, h) * phi(z - d_alpha, a, b)


def phi_beta(z: np.ndarray, d_beta: float, h: float) -> np.ndarray:
    """Repulsive action of beta-neighbours (2.34): rho_h(z / d_beta) * (sigma_1(z - d_beta) - 1)."""
    return bump(z / d_beta, h) * (sigma_1(z - d_beta) - 1.0)


def beta_agents(
    q: np.ndarray, p: np.ndarray, center: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """Projection of alpha-agents on one circular/spherical obstacle (2.35).

    Returns (q_hat, p_hat): q_hat = mu q + (1 - mu) y_k and p_hat = mu P p with
    mu = R_k / ||q - y_k||, P = I - a_k a_k^T, a_k = (q - y_k) / ||q - y_k||.
    q_hat lies on the obstacle boundary; p_hat is the tangential part of p, scaled by mu.
    """
    diff = q - center
    dist = np.sqrt(np.einsum("...k,...k->...", diff, diff))
    mu = radius / dist
    a_k = diff / dist[..., None]
    q_hat = mu[..., None] * q + (1.0 - mu)[..., None] * center
    p_normal = np.einsum("...k,...k->...", a_k, p)
    p_hat = mu[..., None] * (p - a_k * p_normal[..., None])
    return q_hat, p_hat
