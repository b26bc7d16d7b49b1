"""Chapter 4: flocking with noisy measurements, Multi-CoM-Shrink (4.16) and -Cohesion (4.18).

Both are Multi-CoM (4.1) evaluated on what the agent has: its own noisy estimates and its
neighbours' broadcast noisy estimates (the world adds the noise, world/sim/noise.py), so every
``q``, ``p`` and target below is a hat quantity of the dissertation.

* ``multi_com_shrink`` (4.10)-(4.16): the lattice distance shrinks to d = r - 2 r_w
  (``r_w_m``, the noise bound designed for) while the range r = k d of the scenario stays;
  d_new^alpha = ||r - 2 r_w||_sigma (4.11) enters phi_alpha (4.12); n_ij, a_ij (4.14, 4.15)
  and the local CoM (4.13) are computed on the estimates.
* ``multi_com_cohesion`` (4.17)-(4.18): Multi-CoM with local position and velocity cohesion
  feedbacks -c_pos (q_i - q_bar_i) - c_ve (p_i - p_bar_i) over N_i^alpha u {i}, plus the
  beta term (2.30) for obstacles unless ``cohesion_obstacles`` is false (the dissertation
  drops it for the analysis only).

Note (4.24): with c_pos = c1_mc and c_ve = c2_mc, (4.18) is exactly No-CoM with tracking gains
c1_mt + c1_mc, c2_mt + c2_mc: the q_bar terms cancel. Cohesion means something only for
c_pos != c1_mc; the default c_pos = 30 (c_ve = 2 sqrt(30)).
"""

from __future__ import annotations

from functools import lru_cache

import msgspec
import numpy as np

from agent.control.flocking import (
    FlockingParams, LawInputs, alpha_term, beta_term, local_com, tracking_term,
)
from agent.control.law import LawBase

__all__ = ["shrunk_params", "cohesion_term", "NOISY_LAWS"]


@lru_cache(maxsize=32)
def shrunk_params(prm: FlockingParams) -> FlockingParams:
    """Same range r, lattice distance d = r - 2 r_w (4.10), hence d_alpha of (4.11)."""
    prm = prm.resolved
    r = prm.r_m
    d_new = r - 2.0 * prm.r_w_m
    if not 2.0 * prm.r_w_m < d_new:
        raise ValueError(f"multi_com_shrink needs 2 r_w < r - 2 r_w (4.10); r = {r}, r_w = {prm.r_w_m}")
    return msgspec.structs.replace(prm, d_m=d_new, k=r / d_new)


def _multi_com(x: LawInputs, prm: FlockingParams, beta: bool = True) -> np.ndarray:
    """(4.1) on the rows' estimates: alpha + beta + own tracking + local-CoM tracking."""
    prm = prm.resolved
    n = x.n_out
    qo, po = x.q[:n], x.p[:n]
    u = alpha_term(x.q, x.p, x.edges, n, prm)
    if beta:
        u = u + beta_term(qo, po, x.obstacle_centers, x.obstacle_radii, prm)
    u = u + tracking_term(qo, po, x.target_q, x.target_p, x.target_known, prm.c1_mt, prm.c2_mt)
    q_c, p_c = local_com(x.q, x.p, x.edges, n, prm)
    return u + tracking_term(q_c, p_c, x.target_q, x.target_p, x.target_known, prm.c1_mc, prm.c2_mc)


def cohesion_term(x: LawInputs, prm: FlockingParams) -> np.ndarray:
    """-c_pos d_il - c_ve v_il (4.17, 4.18): pull towards the local average state."""
    prm = prm.resolved
    n = x.n_out
    q_c, p_c = local_com(x.q, x.p, x.edges, n, prm)
    return -prm.c_pos * (x.q[:n] - q_c) - prm.c_ve * (x.p[:n] - p_c)


class _Shrink(LawBase):
    name = "multi_com_shrink"
    equation = "4.16"
    example = ("ch4_sine", ("swarm.n=16", "swarm.box_max_m=[40.0, 40.0]", "sim.steps=150", "sim.record_every=50",
                            "radio.loss=0.2", "radio.partitions=[{start_s = 0.1, end_s = 0.2, ids = [0, 1, 2, 3]}]"))

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        return _multi_com(x, shrunk_params(prm))


class _Cohesion(LawBase):
    name = "multi_com_cohesion"
    equation = "4.18"
    example = ("ch4_sine", ("swarm.n=16", "swarm.box_max_m=[40.0, 40.0]", "sim.steps=150", "sim.record_every=50",
                            "radio.loss=0.2", "radio.partitions=[{start_s = 0.1, end_s = 0.2, ids = [0, 1, 2, 3]}]"))

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        return _multi_com(x, prm, beta=prm.cohesion_obstacles) + cohesion_term(x, prm)


NOISY_LAWS = {"multi_com_shrink": _Shrink(), "multi_com_cohesion": _Cohesion()}
