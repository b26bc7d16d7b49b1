"""The tick plan: one tick of the rows an engine controls, the same in both engines.

``plan(cfg, rows, sensing)`` is a generator. It runs the tick's order of operations and
yields an exchange (agent/exchange.py) wherever the rows must hear their neighbours; the
engine answers it (the batch engine by indexing over all agents, a node through Zenoh) and
the plan goes on, ending with the command. In order:

1. choose the target each row tracks and the estimate it broadcasts (``pre_exchange``);
2. ``States``: broadcast the state, hear the link set's (and everyone's for Single-CoM);
3. the partition protocol's round, while an event runs (``SparseRound`` on ``sggp``);
4. relay target information over the heard states (``relay_update``);
5. the law's own rounds (``law.exchange``: any number of ``DenseRound``/``SparseRound``);
6. the law's command ``law.control``.

Rows are the agents the caller controls: all of them (ids 0..n-1) in the batch engine, a
process's node actors in the processes engine (lockstep, agent/runtime/hostplan.py), one in a node of
its own or in realtime. Every step is written over rows plus a directed edge list, so both engines add the
same floats in the same order and agree to the last bit.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Generator
from dataclasses import dataclass, field, replace
from typing import Any

import msgspec
import numpy as np

from agent.control.decide import DecideConfig, Sensed, pre_exchange
from agent.control.flocking import LawInputs
from agent.control.law import RowRng
from agent.laws import get_law
from agent.control.target_info import TargetBeliefs, relay_update
from agent.exchange import Exchange, Neighbourhood, SparseRound, States, extrapolated
from agent.partition.runtime import CHANNEL as PARTITION_CHANNEL
from agent.partition.runtime import PartitionConfig, Partitioner, alpha_neighbour_lists, update_group

__all__ = ["Rows", "Sensing", "Decision", "plan", "run_sync", "run_async"]


@dataclass
class Rows:
    """What an engine keeps between ticks for the rows it controls."""

    ids: np.ndarray
    """(n_out,) agent ids of the rows, increasing."""
    beliefs: TargetBeliefs
    """Target estimate each row holds after the last tick."""
    group: np.ndarray
    """(n_out,) index of the target each row tracks (its group)."""
    assigned: np.ndarray
    """(n_out,) whether the group was assigned by a partition protocol (else: the target it senses)."""
    memory: dict[str, Any] = field(default_factory=dict)
    """Law name -> that law's typed memory (its ``init_memory`` / ``exchange`` Struct)."""
    partitioners: list[Partitioner] = field(default_factory=list)
    """One per row when a partition protocol runs (else empty)."""
    partition_events: dict[int, int] = field(default_factory=dict)
    """Target index -> tick at which a row of these started a partition event for it."""

    @classmethod
    def start(cls, ids: np.ndarray, dim: int, partition: PartitionConfig = PartitionConfig()) -> "Rows":
        ids = np.asarray(ids, dtype=np.int64)
        n = len(ids)
        parts = [Partitioner(int(i), partition) for i in ids] if partition.method != "none" else []
        return cls(ids, TargetBeliefs.empty(n, dim), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=bool),
                   partitioners=parts)

    @classmethod
    def concat(cls, parts: list["Rows"]) -> "Rows":
        """One Rows of ``parts``' rows in order (a host's actors as one plan's rows; their laws'
        memories stacked row-wise, see ``_stack``)."""
        names = [sorted(p.memory) for p in parts]
        if any(n != names[0] for n in names):
            raise ValueError("rows with different law memories cannot be stacked")
        b = [p.beliefs for p in parts]
        events: dict[int, int] = {}
        for p in parts:
            for m, k in p.partition_events.items():
                events[m] = min(k, events.get(m, k))
        return cls(np.concatenate([p.ids for p in parts]),
                   TargetBeliefs(*(np.concatenate([getattr(x, f) for x in b]) for f in _BELIEF_FIELDS)),
                   np.concatenate([p.group for p in parts]), np.concatenate([p.assigned for p in parts]),
                   {name: _stack([p.memory[name] for p in parts]) for name in names[0]},
                   [part for p in parts for part in p.partitioners], events)

    def take(self, idx: np.ndarray) -> "Rows":
        """The rows ``idx`` (increasing) as their own Rows (copies; the partitioners are shared)."""
        n = len(self.ids)
        return Rows(self.ids[idx], self.beliefs.take(idx), self.group[idx].copy(), self.assigned[idx].copy(),
                    {name: _take(m, idx, n) for name, m in self.memory.items()},
                    [self.partitioners[i] for i in idx] if self.partitioners else [], dict(self.partition_events))

    def columns(self) -> dict[str, float]:
        """Named scalars of the laws' memories (e.g. d_alpha_mean), for the timeseries."""
        out: dict[str, float] = {}
        for name, memory in self.memory.items():
            out.update(get_law(name).columns(memory))
        return out


_BELIEF_FIELDS = ("pos_m", "vel_mps", "stamp", "source", "target")


def _stack(vals: list[Any]) -> Any:
    """Values of one law-memory field over several Rows, as one: arrays stacked row-wise, Structs
    field by field, a scalar the largest (the memories' scalars are "the most any row took"
    counters and flags; the same in every row otherwise). ValueError if they do not fit."""
    first = vals[0]
    if len(vals) == 1:
        return first
    if isinstance(first, np.ndarray):
        return np.concatenate(vals) if first.ndim else first
    if isinstance(first, msgspec.Struct):
        if any(type(v) is not type(first) for v in vals):
            raise ValueError("law memories of different types")
        return msgspec.structs.replace(first, **{f: _stack([getattr(v, f) for v in vals])
                                                 for f in first.__struct_fields__})
    if first is None:
        if any(v is not None for v in vals):
            raise ValueError("a law memory field set in some rows only")
        return None
    if isinstance(first, (bool, int, float, np.number, np.bool_)):
        return max(vals)
    return first


def _take(v: Any, idx: np.ndarray, n: int) -> Any:
    """Rows ``idx`` of a law memory (or one of its fields) over ``n`` rows."""
    if isinstance(v, np.ndarray):
        return v[idx] if v.ndim and v.shape[0] == n else v
    if isinstance(v, msgspec.Struct):
        return msgspec.structs.replace(v, **{f: _take(getattr(v, f), idx, n) for f in v.__struct_fields__})
    return v


@dataclass(frozen=True)
class Sensing:
    """What the rows' own sensors report at this tick."""

    tick: int
    q: np.ndarray
    """(n_out, dim) own measured positions [m]."""
    p: np.ndarray
    """(n_out, dim) own measured velocities [m/s]."""
    sensed: Sensed
    """Targets each row senses, with what it measured."""
    obstacle_centers: np.ndarray
    """(K, dim) obstacles the rows can see [m]."""
    obstacle_radii: np.ndarray
    """(K,) their radii [m]."""
    predators: Sensed | None = None
    """Predators each row senses within R2 (Chapter 5), else None."""
    episode: int = 0
    """Learning episode (Chapter 5 runs; 0 otherwise)."""
    cells: Any = None
    """Cell measurements of the rows this tick (Chapter 6, ``agent.mapping.params.CellObs``), else None."""


@dataclass(frozen=True)
class Decision:
    """The outcome of one tick."""

    u: np.ndarray
    """(n_out, dim) commanded acceleration [m/s^2]."""
    law: str
    """The law that ran (``control.law`` or a schedule phase)."""
    view: Neighbourhood
    """The view rows and edges the tick used."""


def _partition_round(k: int, rows: Rows, s: Sensing, nb: Neighbourhood, r_m: float
                     ) -> Generator[Exchange, Any, None]:
    """One round of the partition protocol for every row (channel ``sggp``)."""
    parts = rows.partitioners
    n = len(parts)
    mask = s.sensed.mask
    local = alpha_neighbour_lists(nb.q, nb.edges.i, nb.edges.j, n, r_m)
    for i, part in enumerate(parts):
        m = part.new_target(mask[i])
        if m is not None:
            dist = float(np.linalg.norm(s.q[i] - s.sensed.pos_m[i, m]))
            part.start(m, int(mask[i].sum()), dist, [int(nb.ids[j]) for j in local[i]])
            rows.partition_events.setdefault(m, k)
    out = [part.outgoing(k) if part.active else None for part in parts]
    expect = [part.expected() if part.active else None for part in parts]
    if any(o is not None for o in out) or any(e is not None for e in expect):
        got = yield SparseRound(PARTITION_CHANNEL, 0, out, expect)
        for part, want, msgs in zip(parts, expect, got):
            if want is not None:
                part.incoming(msgs)
    for i, part in enumerate(parts):
        rows.group[i], rows.assigned[i] = update_group(part, int(rows.group[i]), bool(rows.assigned[i]), mask[i])
        if part.waiting:  # a straggler of sggp_wait / sggp_connected: join once connected
            js = local[i]
            got_group = part.join_when_connected(
                [int(nb.ids[j]) for j in js], [float(np.linalg.norm(nb.q[j] - nb.q[i])) for j in js],
                [int(nb.sent.target[j]) for j in js])
            if got_group is not None:
                rows.group[i], rows.assigned[i] = got_group, True


def plan(cfg: DecideConfig, rows: Rows, s: Sensing) -> Generator[Exchange, Any, Decision]:
    """One tick of ``rows`` (see the module docstring); updates ``rows`` in place."""
    k = s.tick
    n = len(rows.ids)
    sent, rows.group = pre_exchange(k, rows.ids, rows.beliefs, rows.group, rows.assigned, s.sensed)
    name = cfg.law_at(k)
    law = get_law(name)
    nb: Neighbourhood = yield States(s.q, s.p, sent, everyone=law.needs.global_com)
    if cfg.extrapolate_states:
        nb = extrapolated(nb, cfg.dt_s)
    if rows.partitioners:
        yield from _partition_round(k, rows, s, nb, cfg.params.r_m)
    beliefs = relay_update(nb.sent, nb.edges, n, want=rows.group, relay=cfg.relay)
    if cfg.belief_timeout_ticks is not None:
        beliefs.forget(beliefs.known & (k - beliefs.stamp > cfg.belief_timeout_ticks))
    t_q, t_p = beliefs.at(k, cfg.dt_s)
    memory = rows.memory.get(name)
    if memory is None:
        memory = law.init_memory(n)
    x = LawInputs(q=nb.q, p=nb.p, edges=nb.edges, n_out=n, target_q=t_q, target_p=t_p,
                  target_known=beliefs.known, obstacle_centers=s.obstacle_centers,
                  obstacle_radii=s.obstacle_radii, global_com=nb.global_com, tick=k, ids=nb.ids,
                  predators=s.predators, episode=s.episode, cells=s.cells,
                  memory=memory,
                  rng=RowRng(cfg.seed, rows.ids, name) if law.needs.rng else None)
    memory = yield from law.exchange(x, cfg, x.memory, x.rng)
    if memory is not None:
        rows.memory[name] = memory
        x = replace(x, memory=memory)
    u = law.control(x, cfg)
    rows.beliefs = beliefs
    return Decision(u, name, nb)


def _next(gen: Generator[Exchange, Any, Decision], reply: Any) -> tuple[bool, Any]:
    """(True, the Decision) when the plan is done, else (False, its next exchange)."""
    try:
        return False, gen.send(reply)
    except StopIteration as stop:
        return True, stop.value


def run_sync(gen: Generator[Exchange, Any, Decision], answer: Callable[[Exchange], Any]) -> Decision:
    """Drive a plan with a synchronous ``answer`` (the batch engine, tests)."""
    done, got = _next(gen, None)
    while not done:
        done, got = _next(gen, answer(got))
    return got


async def run_async(gen: Generator[Exchange, Any, Decision], answer: Callable[[Exchange], Awaitable[Any]]) -> Decision:
    """Drive a plan with an asynchronous ``answer`` (the processes engine: answers over Zenoh)."""
    done, got = _next(gen, None)
    while not done:
        done, got = _next(gen, await answer(got))
    return got
