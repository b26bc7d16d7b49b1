"""What a control decision needs besides the neighbours: the law's configuration and the
tracked-target choice made before the state broadcast (agent/tick.py runs the tick).

No I/O, no clocks: time is the tick number.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.control import kernel
from agent.control.flocking import FlockingParams
from agent.control.target_info import TargetBeliefs

__all__ = ["DecideConfig", "global_com", "pre_exchange", "Sensed"]


@dataclass(frozen=True)
class DecideConfig:
    law: str
    params: FlockingParams
    dt_s: float
    lambda1: float = 9.0
    p_max_mps: float | None = None
    literal_target_speed_mps: float | None = None
    """Potential-field law, dissertation's literal set: use this |p_mt| instead of the real one."""
    velocity_command: str = "literal"
    """Potential-field law: 'literal' u = (p_r - p) / dt, 'exact' u = 2 (p_r - p) / dt (agent.config.LawConfig)."""
    schedule: tuple[tuple[float, str], ...] = ()
    """(until_s, law) phases before ``law`` takes over (e.g. a rendezvous with no_com first)."""
    relay: bool = True
    """Whether target estimates are relayed by neighbours."""
    belief_timeout_ticks: int | None = None
    """Forget an estimate this many ticks after it was sensed (None: never)."""
    seed: int = 0
    """Seed of the laws' per-agent random streams (``agent.control.law.RowRng``)."""
    n_agents: int = 1
    """Swarm size (ids 0 .. n_agents-1)."""
    learning: Any = None
    """Chapter 5: the ``[learning]`` table (``agent.learning.params.LearningParams``)."""
    extrapolate_states: bool = False
    """Advance heard neighbour positions by velocity x age before the law (``Neighbourhood.age_ticks``)."""
    delay_ticks: int = 0
    """Lockstep radio delay of neighbour states [ticks] (agent/core/delay.py), applied by the engine."""
    delay_jitter_ticks: int = 0
    """Plus a delay uniform in 0..this per (receiver, sender, tick)."""
    mapping: Any = None
    """Chapter 6: the mapping's ``[sensing]`` keys (``agent.mapping.params.MappingParams``)."""
    grid: Any = None
    """Chapter 6: the map's grid (``agent.mapping.params.Grid``)."""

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
    group = kernel.i64(group).copy()
    sent = beliefs.copy()
    mask = sensed.mask if sensed.mask.ndim == 2 else np.zeros((len(group), 0), dtype=bool)
    sent.stamp, sent.source = kernel.i64(sent.stamp), kernel.i64(sent.source)
    sent.target = kernel.i64(sent.target)
    kernel.pre_exchange_rows(int(tick), kernel.i64(ids), np.ascontiguousarray(mask, dtype=bool),
                             kernel.f64(sensed.pos_m), kernel.f64(sensed.vel_mps),
                             np.ascontiguousarray(assigned, dtype=bool), group, sent.pos_m, sent.vel_mps, sent.stamp,
                             sent.source, sent.target)
    return sent, group
