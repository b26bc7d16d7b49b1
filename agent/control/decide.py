"""One control decision, shared verbatim by the node and the batch engine.

Given the rows to control (first ``n_out`` rows of the view), their neighbours' states
and the target estimates everyone broadcast this tick, return the acceleration command
and the target beliefs the rows now hold. No I/O, no clocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.control.flocking import Edges, FlockingParams, LawInputs, get_law
from agent.control.potential_field import potential_field_accel
from agent.control.target_info import TargetBeliefs, relay_update

__all__ = ["DecideConfig", "View", "decide", "global_com"]


@dataclass(frozen=True)
class DecideConfig:
    law: str
    params: FlockingParams
    dt_s: float
    lambda1: float = 9.0
    p_max_mps: float | None = None
    literal_target_speed_mps: float | None = None
    """Potential-field law, dissertation's literal set: use this |p_mt| instead of the real one."""


@dataclass(frozen=True)
class View:
    tick: int
    q: np.ndarray
    """(n_rows, dim) observed positions [m]; controlled rows first."""
    p: np.ndarray
    """(n_rows, dim) observed velocities [m/s]."""
    edges: Edges
    n_out: int
    sent: TargetBeliefs
    """Target beliefs every row of the view broadcast this tick (n_rows)."""
    obstacle_centers: np.ndarray
    obstacle_radii: np.ndarray
    global_com: tuple[np.ndarray, np.ndarray] | None = None


def global_com(q_all: np.ndarray, p_all: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q_bar, p_bar) of (2.41) over every agent's state, rows in id order."""
    return q_all.mean(axis=0), p_all.mean(axis=0)


def decide(cfg: DecideConfig, v: View) -> tuple[np.ndarray, TargetBeliefs]:
    beliefs = relay_update(v.sent, v.edges, v.n_out)
    t_q, t_p = beliefs.at(v.tick, cfg.dt_s)
    known = beliefs.known
    if cfg.law == "idle":
        return np.zeros((v.n_out, v.q.shape[1])), beliefs
    if cfg.law == "potential_field":
        speed = None
        if cfg.literal_target_speed_mps is not None:
            speed = np.full(v.n_out, cfg.literal_target_speed_mps)
        u = potential_field_accel(
            v.q[: v.n_out], v.p[: v.n_out], t_q, t_p, known, cfg.lambda1, cfg.p_max_mps, cfg.dt_s, speed
        )
        return u, beliefs
    law = get_law(cfg.law)
    x = LawInputs(
        q=v.q, p=v.p, edges=v.edges, n_out=v.n_out, target_q=t_q, target_p=t_p, target_known=known,
        obstacle_centers=v.obstacle_centers, obstacle_radii=v.obstacle_radii, global_com=v.global_com,
    )
    return law(x, cfg.params), beliefs
