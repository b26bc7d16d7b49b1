"""Section 3.1: flocking with a minority of informed agents.

* ``informed_baseline`` (3.1): alpha terms plus target feedback for the informed agents only
  (I_i = 1 when the agent has a target estimate of its own).
* ``mia`` (Algorithm 3): alpha terms, the navigation term of Algorithm 1 (weak, distance-scaled
  attraction while ||q_i - q_t|| > K1 ||q_i(0) - q_t(0)||, the usual linear feedback after) and
  the damping term of Algorithm 2 (-K_dam p_i while ||q_i - q_t|| < K4 r).
* ``mia_relative_damping``: our corrected variant, damping -K_dam (p_i - p_t) relative to the
  target's velocity, so a moving target is not lagged (Algorithm 2 damps absolute velocity).

``q_i(0) - q_t(0)`` is taken when the agent first holds an estimate of its target (law memory
``nav_d0``), i.e. when it becomes informed.
"""

from __future__ import annotations

import msgspec
import numpy as np

from agent.control.flocking import FlockingParams, LawInputs, alpha_term, tracking_term
from agent.control.law import LawBase, no_rounds

__all__ = ["navigation_term", "damping_term", "nav_memory", "NavMemory", "INFORMED_LAWS"]

_EXAMPLE = ("ch3_mia", ("swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=60", "sim.record_every=30",
                        "control.schedule=[{until_s = 0.04, law = 'no_com'}]", "targets.0.disappear_s=0.04",
                        "targets.1.appear_s=0.04"))


class NavMemory(msgspec.Struct):
    """MIA's per-row memory."""

    nav_d0: np.ndarray
    """(n,) ||q_i - q_t|| when the row became informed [m] (NaN: not informed)."""


def _dist(q: np.ndarray, q_t: np.ndarray) -> np.ndarray:
    d = q - q_t
    return np.sqrt(np.einsum("ik,ik->i", d, d))


def nav_memory(x: LawInputs, memory: NavMemory | None) -> NavMemory:
    """Initial distance to the target, latched when a row becomes informed, cleared when not."""
    n = x.n_out
    d0 = memory.nav_d0.copy() if memory is not None else np.full(n, np.nan)
    dist = _dist(x.q[:n], x.target_q)
    fresh = x.target_known & np.isnan(d0)
    d0[fresh] = dist[fresh]
    d0[~x.target_known] = np.nan
    return NavMemory(d0)


def navigation_term(x: LawInputs, prm: FlockingParams, d0: np.ndarray) -> np.ndarray:
    """Algorithm 1."""
    prm = prm.resolved
    n = x.n_out
    q, p = x.q[:n], x.p[:n]
    dist = _dist(q, x.target_q)
    weak = dist > prm.K1 * d0
    safe = np.where(dist > 0, dist, 1.0)[:, None]
    f_weak = -(prm.K2 / safe) * (q - x.target_q) - (prm.K3 / safe) * (p - x.target_p)
    f_lin = -prm.c1_mt * (q - x.target_q) - prm.c2_mt * (p - x.target_p)
    out = np.where(weak[:, None], f_weak, f_lin)
    out[~x.target_known] = 0.0
    return out


def damping_term(x: LawInputs, prm: FlockingParams, relative: bool) -> np.ndarray:
    """Algorithm 2 (relative=False) or our target-relative variant (relative=True)."""
    n = x.n_out
    p = x.p[:n]
    dist = _dist(x.q[:n], x.target_q)
    active = x.target_known & (dist < prm.K4 * prm.r_m)
    ref = x.target_p if relative else 0.0
    out = -prm.K_dam * (p - ref)
    out[~active] = 0.0
    return out


class _InformedBaseline(LawBase):
    name = "informed_baseline"
    equation = "3.1"
    example = _EXAMPLE

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        prm = prm.resolved
        n = x.n_out
        u = alpha_term(x.q, x.p, x.edges, n, prm)
        return u + tracking_term(x.q[:n], x.p[:n], x.target_q, x.target_p, x.target_known, prm.c1_mt, prm.c2_mt)


class _Mia(LawBase):
    example = _EXAMPLE

    def __init__(self, name: str, relative: bool, equation: str) -> None:
        self.name, self.relative, self.equation = name, relative, equation

    def exchange(self, x: LawInputs, cfg, memory: NavMemory | None, rng):
        return (yield from no_rounds(nav_memory(x, memory)))

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        u = alpha_term(x.q, x.p, x.edges, x.n_out, prm)
        u = u + navigation_term(x, prm, x.memory.nav_d0)
        return u + damping_term(x, prm, self.relative)


INFORMED_LAWS = {
    "informed_baseline": _InformedBaseline(),
    "mia": _Mia("mia", False, "Algorithm 3"),
    "mia_relative_damping": _Mia("mia_relative_damping", True, "Algorithm 3, damping relative to p_t (ours)"),
}
