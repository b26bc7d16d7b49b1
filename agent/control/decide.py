"""One control decision, shared verbatim by the node and the batch engine.

A tick, for the rows a caller controls (all agents in the batch engine, one in a node):

1. ``pre_exchange``: choose the target each row tracks and the estimate it broadcasts;
2. ``round_values``: values the law exchanges in this tick's protocol rounds (if any);
3. (the caller exchanges states and round values with the neighbours)
4. ``decide``: relay target information, update law memory, compute u.

No I/O, no clocks: time is the tick number.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.control.flocking import Edges, FlockingParams, LawInputs
from agent.control.potential_field import potential_field_accel
from agent.control.registry import get_law, rounds_of
from agent.control.target_info import TargetBeliefs, relay_update

__all__ = ["DecideConfig", "View", "decide", "global_com", "pre_exchange", "round_values", "Sensed"]

Memory = dict[str, np.ndarray]


@dataclass(frozen=True)
class DecideConfig:
    law: str
    params: FlockingParams
    dt_s: float
    lambda1: float = 9.0
    p_max_mps: float | None = None
    literal_target_speed_mps: float | None = None
    """Potential-field law, dissertation's literal set: use this |p_mt| instead of the real one."""
    schedule: tuple[tuple[float, str], ...] = ()
    """(until_s, law) phases before ``law`` takes over (e.g. a rendezvous with no_com first)."""
    relay: bool = True
    """Whether target estimates are relayed by neighbours."""
    belief_timeout_ticks: int | None = None
    """Forget an estimate this many ticks after it was sensed (None: never)."""

    def law_at(self, tick: int) -> str:
        t = tick * self.dt_s
        for until_s, law in self.schedule:
            if t < until_s - 1e-12:
                return law
        return self.law

    def laws(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys([law for _, law in self.schedule] + [self.law]))


@dataclass(frozen=True)
class Sensed:
    """What a row's own sensors report about targets this tick."""

    mask: np.ndarray
    """(n_out, M) bool: row senses target m."""
    pos_m: np.ndarray
    """(n_out, M, dim)"""
    vel_mps: np.ndarray
    """(n_out, M, dim)"""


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
    group: np.ndarray | None = None
    """(n_out,) target index each controlled row tracks (None: 0 for all)."""
    rounds: dict[str, np.ndarray] = field(default_factory=dict)
    """Per channel, the values every row of the view sent this tick: (n_rows, k)."""


def global_com(q_all: np.ndarray, p_all: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(q_bar, p_bar) of (2.41) over every agent's state, rows in id order."""
    return q_all.mean(axis=0), p_all.mean(axis=0)


def pre_exchange(tick: int, ids: np.ndarray, beliefs: TargetBeliefs, group: np.ndarray, assigned: np.ndarray,
                 sensed: Sensed) -> tuple[TargetBeliefs, np.ndarray]:
    """Tracked target per row and the estimate it broadcasts.

    A row whose group is ``assigned`` (by a partition protocol) tracks that target; any other
    row tracks the lowest-index target it senses now, else keeps the one it tracked. It sends
    its own measurement of that target if it has one, else its last belief about it.
    """
    n = len(ids)
    m = sensed.mask.shape[1] if sensed.mask.ndim == 2 else 0
    group = group.copy()
    if m:
        any_sensed = sensed.mask.any(axis=1)
        first = np.argmax(sensed.mask, axis=1)
        auto = ~assigned & any_sensed
        group[auto] = first[auto]
    sent = beliefs.copy()
    stale = sent.target != group
    sent.forget(stale)
    sent.target = group.copy()
    if m:
        rows = np.arange(n)
        g = np.clip(group, 0, m - 1)
        own = (group >= 0) & sensed.mask[rows, g]
        sent.pos_m[own] = sensed.pos_m[rows[own], g[own]]
        sent.vel_mps[own] = sensed.vel_mps[rows[own], g[own]]
        sent.stamp[own] = tick
        sent.source[own] = ids[own]
    return sent, group


def _inputs(cfg: DecideConfig, v: View, memory: Memory, beliefs: TargetBeliefs) -> LawInputs:
    t_q, t_p = beliefs.at(v.tick, cfg.dt_s)
    return LawInputs(
        q=v.q, p=v.p, edges=v.edges, n_out=v.n_out, target_q=t_q, target_p=t_p, target_known=beliefs.known,
        obstacle_centers=v.obstacle_centers, obstacle_radii=v.obstacle_radii, global_com=v.global_com,
        memory=memory, rounds=v.rounds,
    )


def round_values(cfg: DecideConfig, v: View, memory: Memory) -> dict[str, np.ndarray]:
    """Values the active law sends in this tick's rounds: {channel: (n_out, k)}."""
    name = cfg.law_at(v.tick)
    if not rounds_of(name):
        return {}
    empty = TargetBeliefs.empty(v.n_out, v.q.shape[1])
    return get_law(name).round_values(_inputs(cfg, v, memory, empty), cfg.params)


def _relayed(cfg: DecideConfig, v: View) -> TargetBeliefs:
    want = v.group if v.group is not None else None
    beliefs = relay_update(v.sent, v.edges, v.n_out, want=want, relay=cfg.relay)
    if cfg.belief_timeout_ticks is not None:
        beliefs.forget(beliefs.known & (v.tick - beliefs.stamp > cfg.belief_timeout_ticks))
    return beliefs


def decide(cfg: DecideConfig, v: View, memory: Memory | None = None) -> tuple[np.ndarray, TargetBeliefs, Memory]:
    """Acceleration (n_out, dim), the beliefs the rows now hold, and the law memory."""
    memory = memory if memory is not None else {}
    beliefs = _relayed(cfg, v)
    name = cfg.law_at(v.tick)
    if name == "idle":
        return np.zeros((v.n_out, v.q.shape[1])), beliefs, memory
    if name == "potential_field":
        t_q, t_p = beliefs.at(v.tick, cfg.dt_s)
        speed = None
        if cfg.literal_target_speed_mps is not None:
            speed = np.full(v.n_out, cfg.literal_target_speed_mps)
        u = potential_field_accel(v.q[: v.n_out], v.p[: v.n_out], t_q, t_p, beliefs.known, cfg.lambda1,
                                  cfg.p_max_mps, cfg.dt_s, speed)
        return u, beliefs, memory
    law = get_law(name)
    x = _inputs(cfg, v, memory, beliefs)
    update = getattr(law, "memory_update", None)
    if update is not None:
        memory = update(x, cfg.params)
        x = _inputs(cfg, v, memory, beliefs)
    return law(x, cfg.params), beliefs, memory

