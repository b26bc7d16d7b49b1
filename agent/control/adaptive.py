"""Section 3.2: adaptive flocking (3.3)-(3.12).

Each agent derives its own lattice distance d_i^alpha from the obstacle repulsion it feels
(3.3), and from it r_i^alpha (3.4) and the active range r_i (3.5); the agents agree on them
by a local average over N_i^alpha u {i} (3.6), one protocol round per tick (channel
``adaptive``); agents with fewer than 3 neighbours use the weak-connection gains (3.7, 3.8);
the law (3.12) uses each agent's own parameters (3.9)-(3.11).

Choices the dissertation leaves open, documented in the scenario: c_a (default d^alpha, so
d_i is continuous where the repulsion vanishes), c1_alpha' (default c1_alpha / 2) and c1_mt'
(default 2 c1_mt). The averaging set of (3.6) is the neighbours within the agent's previous
agreed active range (memory ``r_active``, initially r).
"""

from __future__ import annotations

import msgspec
import numpy as np

from agent.control.flocking import FlockingParams, LawInputs, beta_term
from agent.core.graph import row_sum
from agent.control.law import LawBase
from agent.control.primitives import beta_agents, bump, phi, phi_beta, sigma_grad, sigma_norm
from agent.exchange import DenseRound
from agent.protocol import Values, register_round

__all__ = ["beta_repulsion", "own_parameters", "ADAPTIVE_LAWS", "inv_sigma", "AdaptiveMemory", "AdaptiveValues"]

ROUND = "adaptive"


class AdaptiveValues(Values):
    """Round message of (3.6): the sender's [d_i^alpha, r_i^alpha, r_i] before agreement."""


register_round(ROUND, AdaptiveValues)


class AdaptiveMemory(msgspec.Struct):
    """Per-row agreed parameters (3.6), kept from tick to tick."""

    agreed: np.ndarray
    """(n, 3) rows [d_i^alpha, r_i^alpha, r_i] after the local average."""

    @property
    def d_alpha(self) -> np.ndarray:
        return self.agreed[:, 0]

    @property
    def r_alpha(self) -> np.ndarray:
        return self.agreed[:, 1]

    @property
    def r_active(self) -> np.ndarray:
        """The agreed active range r_i: the averaging set of the next tick's (3.6)."""
        return self.agreed[:, 2]


def inv_sigma(s: np.ndarray, eps: float) -> np.ndarray:
    """Length whose sigma-norm is s: sqrt(((eps s + 1)^2 - 1) / eps)."""
    return np.sqrt(((eps * s + 1.0) ** 2 - 1.0) / eps)


def beta_repulsion(q: np.ndarray, p: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                   prm: FlockingParams) -> np.ndarray:
    """sum_k phi_beta(||q_hat_ik - q_i||_sigma) over beta-neighbours within r' (scalar per row)."""
    acc = np.zeros(len(q))
    for center, radius in zip(centers, radii):
        q_hat, _ = beta_agents(q, p, center, float(radius))
        z = q_hat - q
        dist = np.sqrt(np.einsum("ik,ik->i", z, z))
        val = phi_beta(sigma_norm(z, prm.eps), prm.d_beta, prm.h_beta)
        acc = acc + np.where(dist <= prm.r_prime_m, val, 0.0)
    return acc


def own_parameters(q: np.ndarray, p: np.ndarray, centers: np.ndarray, radii: np.ndarray,
                   prm: FlockingParams) -> np.ndarray:
    """(3.3)-(3.5): rows of [d_i^alpha, r_i^alpha, r_i] before agreement."""
    prm = prm.resolved
    s = beta_repulsion(q, p, centers, radii, prm)
    d_i = np.where(s == 0.0, prm.d_alpha, prm.c_a / (np.abs(s) + 1.0))
    r_alpha_i = (np.sqrt(1.0 + prm.eps * (prm.k * inv_sigma(d_i, prm.eps)) ** 2) - 1.0) / prm.eps
    r_alpha_i = np.where(s == 0.0, prm.r_alpha, r_alpha_i)
    r_i = np.where(s == 0.0, prm.r_m, inv_sigma(r_alpha_i, prm.eps))
    return np.stack([d_i, r_alpha_i, r_i], axis=1)


class _Adaptive(LawBase):
    name = "adaptive"
    equation = "3.12"
    channels = (ROUND,)
    example = ("ch3_adaptive", ("swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=120",
                                "obstacles.0.center_m=[10.0, 23.0]", "obstacles.0.radius_m=6.0",
                                "obstacles.1.center_m=[-12.0, 10.0]", "obstacles.1.radius_m=8.0",
                                "sim.record_every=40"))

    def exchange(self, x: LawInputs, cfg, memory: AdaptiveMemory | None, rng):
        """One round of (3.6): send own (3.3)-(3.5) parameters, average the neighbours'."""
        prm = cfg.params
        n = x.n_out
        own = own_parameters(x.q[:n], x.p[:n], x.obstacle_centers, x.obstacle_radii, prm)
        vals = yield DenseRound(ROUND, 0, own, AdaptiveValues)
        return AdaptiveMemory(self.agreed(x, prm, vals, memory))

    def agreed(self, x: LawInputs, prm: FlockingParams, vals: np.ndarray, memory: AdaptiveMemory | None) -> np.ndarray:
        """(3.6): local average of the exchanged rows over N_i u {i} (within the previous r_i)."""
        n = x.n_out
        r_prev = memory.r_active if memory is not None else np.full(n, prm.r_m)
        z = x.q[x.edges.j] - x.q[x.edges.i]
        dist = np.sqrt(np.einsum("ek,ek->e", z, z))
        mask = (dist <= r_prev[x.edges.i]).astype(float)
        count = 1.0 + np.bincount(x.edges.i, weights=mask, minlength=n)[:n]
        total = vals[:n] + row_sum(x.edges.i, vals[x.edges.j] * mask[:, None], n)
        return total / count[:, None]

    def columns(self, memory: AdaptiveMemory | None) -> dict[str, float]:
        if memory is None:
            return {}
        return {"d_alpha_mean": float(memory.d_alpha.mean()), "d_alpha_min": float(memory.d_alpha.min())}

    def belief(self, memory: AdaptiveMemory | None, row: int = 0) -> dict[str, float]:
        if memory is None:
            return {}
        return {"d_alpha_i": float(memory.d_alpha[row]), "r_i": float(memory.r_active[row])}

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        prm = prm.resolved
        n = x.n_out
        agreed = x.memory.agreed
        d_i, r_alpha_i, r_i = agreed[:, 0], agreed[:, 1], agreed[:, 2]
        e = x.edges
        z = x.q[e.j] - x.q[e.i]
        dist = np.sqrt(np.einsum("ek,ek->e", z, z))
        mask = dist <= r_i[e.i]                                            # (3.9)
        n_nbrs = np.bincount(e.i, weights=mask.astype(float), minlength=n)[:n]
        weak = n_nbrs < prm.weak_neighbours
        c1a = np.where(weak, prm.c1_alpha_weak, prm.c1_alpha)              # (3.7)
        c1t = np.where(weak, prm.c1_mt_weak, prm.c1_mt)                    # (3.8)
        sn = sigma_norm(z, prm.eps)
        grad = (bump(sn / prm.r_alpha, prm.h_alpha) * phi(sn - d_i[e.i], prm.a, prm.b))[:, None] \
            * sigma_grad(z, prm.eps)                                       # (3.11)
        a_ij = bump(sn / r_alpha_i[e.i], prm.h_alpha)                      # (3.10)
        cons = a_ij[:, None] * (x.p[e.j] - x.p[e.i])
        per_edge = c1a[e.i][:, None] * grad + (2.0 * np.sqrt(c1a[e.i]))[:, None] * cons
        per_edge[~mask] = 0.0
        u = row_sum(e.i, per_edge, n)
        qo, po = x.q[:n], x.p[:n]
        u = u + beta_term(qo, po, x.obstacle_centers, x.obstacle_radii, prm)
        fb = -c1t[:, None] * (qo - x.target_q) - (2.0 * np.sqrt(c1t))[:, None] * (po - x.target_p)
        fb[~x.target_known] = 0.0
        return u + fb


ADAPTIVE_LAWS = {"adaptive": _Adaptive()}
