"""A plain vectorised reference of the Chapter 2 flocking step, to measure the batch engine against.

The textbook formulation of Olfati-Saber's alpha + beta + gamma law (dissertation 2.22, 2.30,
2.38) and of Multi-CoM's local-CoM feedback (2.43, 2.44), written for clarity, not to lose:

* neighbours: ``cKDTree(q).query_pairs(r)``, each unordered pair once;
* the alpha term per pair with numpy; the pair's force on ``j`` is minus its force on ``i``
  (z and p_j - p_i change sign, the action function and a_ij do not), so one pass over the
  pairs and two ``np.bincount`` per axis give every agent's sum;
* the beta term obstacle by obstacle, vectorised over agents (the projection 2.35);
* gamma: linear feedback to the target (every agent knows it: ``sensing.target_range_m = inf``);
* Multi-CoM: the same feedback to the CoM of N_i^alpha and i;
* the exact zero-order-hold step of the double integrator (2.18).

It knows nothing of the tick plan, the radio, target relaying or the nodes: it is what a
single-process simulation of the same law would be. ``Reference.step`` agrees with one batch
engine step to ~1e-12 relative (tests/unit/test_reference.py); the sums run in another order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from world.sim.physics import TargetPath
from world.scenario import Scenario, flocking_params

__all__ = ["Reference", "LAWS"]

LAWS = ("no_com", "multi_com")
"""The laws the reference implements."""


def _bump(z: np.ndarray, h: float) -> np.ndarray:
    """rho_h (2.27) for z >= 0."""
    fall = 0.5 * (1.0 + np.cos(np.pi * (z - h) / (1.0 - h)))
    return np.where(z < h, 1.0, np.where(z <= 1.0, fall, 0.0))


def _sigma_1(z: np.ndarray) -> np.ndarray:
    return z / np.sqrt(1.0 + z * z)


@dataclass
class Reference:
    """The flocking step of scenario ``sc`` (``control.law`` in ``LAWS``), vectorised over agents."""

    sc: Scenario

    def __post_init__(self) -> None:
        law = self.sc.control.law
        if law not in LAWS:
            raise ValueError(f"the reference implements {', '.join(LAWS)}, not {law!r}")
        self.multi_com = law == "multi_com"
        self.prm = flocking_params(self.sc).resolved
        self.centers = np.array([o.center_m for o in self.sc.obstacles], float).reshape(-1, self.sc.sim.dim)
        self.radii = np.array([o.radius_m for o in self.sc.obstacles], float)
        self.target = TargetPath(self.sc.targets[0], self.sc.sim.dim, self.sc.sim.dt_s)

    def alpha(self, q: np.ndarray, p: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """f^alpha (2.22) of every agent from the pairs (i, j), i < j, within r."""
        prm = self.prm
        eps = prm.eps
        z = q[j] - q[i]
        s = np.sqrt(1.0 + eps * np.sum(z * z, axis=1))
        z_sigma = (s - 1.0) / eps                      # ||z||_sigma (2.24)
        n_ij = z / s[:, None]                          # its gradient (2.28)
        c = abs(prm.a - prm.b) / np.sqrt(4.0 * prm.a * prm.b)
        phi = 0.5 * ((prm.a + prm.b) * _sigma_1(z_sigma - prm.d_alpha + c) + (prm.a - prm.b))
        rho = _bump(z_sigma / prm.r_alpha, prm.h_alpha)  # rho_h(z / r_alpha) = a_ij as well
        f = prm.c1_alpha * (rho * phi)[:, None] * n_ij + prm.c2_alpha * rho[:, None] * (p[j] - p[i])
        n = len(q)
        return np.stack([np.bincount(i, f[:, k], n) - np.bincount(j, f[:, k], n) for k in range(q.shape[1])], axis=1)

    def beta(self, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """f^beta (2.30): one beta-agent per obstacle within r'."""
        prm = self.prm
        eps = prm.eps
        out = np.zeros_like(q)
        for y, radius in zip(self.centers, self.radii):
            d = q - y
            dist = np.linalg.norm(d, axis=1)
            mu = radius / dist
            a = d / dist[:, None]
            q_hat = mu[:, None] * q + (1.0 - mu)[:, None] * y
            p_hat = mu[:, None] * (p - a * np.sum(a * p, axis=1)[:, None])
            z = q_hat - q
            s = np.sqrt(1.0 + eps * np.sum(z * z, axis=1))
            z_sigma = (s - 1.0) / eps
            rho = _bump(z_sigma / prm.d_beta, prm.h_beta)
            f = (prm.c1_beta * (rho * (_sigma_1(z_sigma - prm.d_beta) - 1.0))[:, None] * (z / s[:, None])
                 + prm.c2_beta * rho[:, None] * (p_hat - p))
            out += np.where((np.linalg.norm(z, axis=1) <= prm.r_prime_m)[:, None], f, 0.0)
        return out

    def control(self, q: np.ndarray, p: np.ndarray, t_s: float) -> np.ndarray:
        """u of every agent at time ``t_s``."""
        prm = self.prm
        pairs = cKDTree(q).query_pairs(prm.r_m, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        q_t, p_t = self.target.position(t_s), self.target.velocity(t_s)
        u = self.alpha(q, p, i, j) + self.beta(q, p) - prm.c1_mt * (q - q_t) - prm.c2_mt * (p - p_t)
        if self.multi_com:
            n = len(q)
            count = 1.0 + np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
            q_c = np.stack([q[:, k] + np.bincount(i, q[j, k], n) + np.bincount(j, q[i, k], n)
                            for k in range(q.shape[1])], axis=1) / count[:, None]
            p_c = np.stack([p[:, k] + np.bincount(i, p[j, k], n) + np.bincount(j, p[i, k], n)
                            for k in range(q.shape[1])], axis=1) / count[:, None]
            u += -prm.c1_mc * (q_c - q_t) - prm.c2_mc * (p_c - p_t)
        return u

    def step(self, q: np.ndarray, p: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One tick from time ``t_s``: (q, p) at ``t_s + dt``."""
        dt = self.sc.sim.dt_s
        u = self.control(q, p, t_s)
        return q + p * dt + u * (0.5 * dt * dt), p + u * dt

    def run(self, q: np.ndarray, p: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """``steps`` ticks from t = 0."""
        for k in range(steps):
            q, p = self.step(q, p, k * self.sc.sim.dt_s)
        return q, p
