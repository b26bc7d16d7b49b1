"""One tick plan per Host (lockstep): a process's node actors decided as the rows of one plan.

A ``Host`` (agent/runtime/node.py) holds several node actors in one OS process. Each actor on its own
runs the tick plan (agent/tick.py) with itself as the only row; ``SharedPlan`` instead runs ONE
plan per tick over rows = the actors that have their ``obs`` of that tick, as the batch engine
runs it over rows = every agent. The wire does not change: every exchange is still answered
actor by actor through Zenoh (each publishes its own message on its own keys and gathers
exactly its own neighbours', with the same recovery queries, liveliness drops, deadlines and
counters), and the answers are stacked into the multi-row reply the plan expects:

* ``States``: the view is the actors' rows first, then each actor's neighbours as their own
  block of rows (in id order, as a node orders them); actor r's edges point at its block;
* ``DenseRound``: the actors' own values, then each block's values as heard (a missing one: the
  block owner's own value, as a node does);
* ``SparseRound``: per actor, what it gathered.

Every step of the plan is written over rows plus an edge list, so each row gets the same floats
in the same order as its one-row plan would (tests/integration/test_equivalence.py: processes
== batch, with several actors per process).

Lockstep only: in realtime each actor acts on its own obs the moment it comes, with the newest
neighbour messages it has, so there is no common instant at which to merge the actors.

An actor whose obs of tick k is missing does not hold up the others: the plan waits at most
``recovery_after_s / 2`` after the first obs of a tick for the rest (normally they arrive in
one burst), then runs over the actors that have theirs; a late one runs its tick afterwards
(rows taken out of the shared Rows, written back per actor: ``Rows.take`` / ``Rows.concat``).
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

import numpy as np

from agent import protocol as proto
from agent.control.decide import Sensed
from agent.control.flocking import local_com
from agent.exchange import DenseRound, Exchange, SparseRound, States
from agent.tick import Rows, Sensing, plan, run_async
from agent.runtime.node import Node, stack_view
from agent.runtime.transport import Wake
from agent.mapping.params import CellObs


__all__ = ["SharedPlan", "can_share", "stack_sensing"]


def can_share(nodes: list[Node]) -> bool:
    """Whether ``nodes`` can run as one plan's rows: several lockstep actors of one configuration."""
    if len(nodes) < 2:
        return False
    first = nodes[0].s
    return all(n.s.clock == "lockstep" and n.s.config_hash == first.config_hash and n.s.decide == first.decide
               for n in nodes)


def _merge_obstacles(lists: list[list[proto.ObstacleSeen]]) -> list[proto.ObstacleSeen]:
    """The union of the actors' obstacle lists, in an order every list agrees with (each is the
    scenario's obstacles within range, in scenario order: a row's terms are then added in its
    own list's order, and the obstacles it does not see add exactly nothing)."""
    if all(lst == lists[0] for lst in lists):
        return lists[0]
    key = lambda o: (tuple(o.center_m), o.radius_m)  # noqa: E731
    seen: dict[tuple, proto.ObstacleSeen] = {}
    after: dict[tuple, set[tuple]] = {}
    before_count: dict[tuple, int] = {}
    for lst in lists:
        ks = [key(o) for o in lst]
        for o, kk in zip(lst, ks):
            seen.setdefault(kk, o)
            after.setdefault(kk, set())
            before_count.setdefault(kk, 0)
        for a, b in zip(ks, ks[1:]):
            if b not in after[a]:
                after[a].add(b)
                before_count[b] += 1
    order = [kk for kk in seen if before_count[kk] == 0]
    out = []
    while order:
        kk = order.pop(0)
        out.append(seen[kk])
        for b in sorted(after[kk], key=list(seen).index):
            before_count[b] -= 1
            if before_count[b] == 0:
                order.append(b)
    return out


def stack_sensing(nodes: list[Node], obss: list[proto.Obs]) -> Sensing:
    """The ``Sensing`` of several actors' obs of one tick, rows in the order of ``nodes``."""
    s = nodes[0].s
    dim = s.dim
    obstacles = _merge_obstacles([o.obstacles for o in obss])
    if obstacles:
        centers = np.array([o.center_m for o in obstacles], dtype=float)
        radii = np.array([o.radius_m for o in obstacles], dtype=float)
    else:
        centers, radii = np.zeros((0, dim)), np.zeros(0)

    def seen(field: str, count: int) -> Sensed:
        parts = [n._seen(getattr(o, field), count) for n, o in zip(nodes, obss)]
        return Sensed(np.concatenate([p.mask for p in parts]), np.concatenate([p.pos_m for p in parts]),
                      np.concatenate([p.vel_mps for p in parts]))

    cells = None
    if s.decide.grid is not None:  # Chapter 6: the actors' cell measurements, rows sorted by (row, cell)

        parts = [CellObs.from_wire(o.cells, s.decide.grid.n_cells) for o in obss]
        cells = CellObs(np.concatenate([np.full(len(c), r, dtype=np.int64) for r, c in enumerate(parts)]),
                        np.concatenate([c.cell for c in parts]), np.concatenate([c.value for c in parts]),
                        np.concatenate([c.var for c in parts]))
    return Sensing(obss[0].tick, np.array([o.pos_m for o in obss], dtype=float),
                   np.array([o.vel_mps for o in obss], dtype=float), seen("targets", s.n_targets), centers, radii,
                   seen("predators", s.n_predators) if s.n_predators else None, obss[0].episode, cells)


class SharedPlan:
    """Lockstep: one tick plan per tick over a host's node actors (see the module docstring)."""

    def __init__(self, nodes: list[Node], wake: Wake) -> None:
        self.nodes = sorted(nodes, key=lambda n: n.s.id)
        self.cfg = self.nodes[0].s.decide
        self.wake = wake
        """Set when an actor gets an obs (or its stop)."""
        self.window_s = min(n.s.recovery_after_s for n in nodes) / 2
        self.shared: Rows | None = None
        """Every actor's rows as one Rows (None: each actor keeps its own, after a partial tick)."""
        self._share()

    # ------------------------------------------------------------------ rows
    def _share(self) -> bool:
        """Join the actors' own Rows into the shared one (False: their memories do not stack)."""
        if self.shared is None:
            try:
                self.shared = Rows.concat([n.rows for n in self.nodes])
            except ValueError:
                return False
            for r, node in enumerate(self.nodes):
                node.rows, node.row = self.shared, r
        return True

    def _split(self, rows: Rows, group: list[Node]) -> None:
        """Give each actor of ``group`` its own row of ``rows`` back."""
        for r, node in enumerate(group):
            node.rows, node.row = rows.take(np.array([r])), 0

    def _rows_for(self, group: list[Node]) -> Rows | None:
        if len(group) == len(self.nodes):
            return self.shared if self._share() else None
        if self.shared is not None:
            shared, self.shared = self.shared, None
            self._split(shared, self.nodes)
        try:
            return Rows.concat([n.rows for n in group])
        except ValueError:
            return None

    # ------------------------------------------------------------------ loop
    async def run(self) -> None:
        """Until every actor has stopped or refused: collect each tick's obs, run the tick."""
        active = list(self.nodes)
        pending: dict[int, proto.Obs] = {}
        first: float | None = None
        while active:
            progressed = False
            for node in list(active):
                while node.s.id not in pending and not node.obs_queue.empty():
                    obs = node.obs_queue.get_nowait()
                    progressed = True
                    if obs is None:
                        active.remove(node)
                        node.close()
                        break
                    if obs.tick < 0 or obs.handshake:
                        node.begin(obs)  # acks (or refuses) at once, as a lone actor does
                        if node.refused:
                            active.remove(node)
                            break
                        continue
                    pending[node.s.id] = obs
            if progressed:
                continue
            if not pending:
                first = None
                await self.wake.wait(0.5)
                continue
            k = min(obs.tick for obs in pending.values())
            if any(n.s.id not in pending for n in active):
                now = time.monotonic()
                first = now if first is None else first
                if now - first < self.window_s:
                    await self.wake.wait(self.window_s - (now - first))
                    continue
            first = None
            group = [n for n in active if n.s.id in pending and pending[n.s.id].tick == k]
            await self.tick(group, [pending.pop(n.s.id) for n in group])

    async def tick(self, group: list[Node], obss: list[proto.Obs]) -> None:
        """Tick ``obss[0].tick`` of ``group`` (increasing ids), one plan over their rows."""
        for node, obs in zip(group, obss):
            node.begin(obs)
        rows = self._rows_for(group)
        if rows is None:  # law memories that do not stack (not seen with today's laws): one plan each
            await asyncio.gather(*(node.run_plan(obs) for node, obs in zip(group, obss)))
            return
        k = obss[0].tick
        decision = await run_async(plan(self.cfg, rows, stack_sensing(group, obss)),
                                   lambda ex: self._answer(ex, group, obss))
        if rows is not self.shared:
            self._split(rows, group)
        view, n = decision.view, len(group)
        com_q = local_com(view.q, view.p, view.edges, n, self.cfg.params)[0] \
            if k % group[0].s.belief_every == 0 else None
        heard = np.bincount(view.edges.i, minlength=n)
        for r, node in enumerate(group):
            node.finish(k, decision.u[r], decision.law, None if com_q is None else com_q[r], int(heard[r]))

    # ------------------------------------------------------------------ exchanges
    async def _answer(self, ex: Exchange, group: list[Node], obss: list[proto.Obs]) -> Any:
        pairs = list(zip(group, obss))
        match ex:
            case States():
                for r, (node, obs) in enumerate(pairs):
                    node.send_state(ex, r, obs)
                ready = [node.has_states(ex.everyone, obs) for node, obs in pairs]
                heard = await _all([node.hear_states(ex.everyone, obs) for node, obs in pairs], ready)
                return stack_view(ex, [n.s.id for n in group], heard)
            case DenseRound():
                for r, (node, obs) in enumerate(pairs):
                    node.send_dense(ex, r, obs)
                ready = [node.has(ex.channel, obs.tick, node.nbr_ids, ex.round) for node, obs in pairs]
                got = await _all([node.hear_dense(ex, obs) for node, obs in pairs], ready)
                out = list(ex.values)
                for r, node in enumerate(group):
                    out.extend(node.dense_rows(ex, ex.values[r], got[r]))
                return np.array(out, dtype=float).reshape(len(out), ex.values.shape[1])
            case SparseRound():
                for r, (node, obs) in enumerate(pairs):
                    node.send_sparse(ex, r, obs)
                ready = [ex.expect[r] is None or node.has(ex.channel, obs.tick, ex.expect[r], ex.round)
                         for r, (node, obs) in enumerate(pairs)]
                return await _all([node.hear_sparse(ex, r, obs) for r, (node, obs) in enumerate(pairs)], ready)
        raise TypeError(f"not an exchange: {ex!r}")


async def _all(coros: list, ready: list[bool]) -> list:
    """Await every coroutine: those whose messages are all in (``ready``) in turn (they finish
    without waiting), the others concurrently, each with its own recovery and deadline clock."""
    tasks = {i: asyncio.ensure_future(c) for i, (c, ok) in enumerate(zip(coros, ready)) if not ok}
    try:
        out = [None if i in tasks else await c for i, c in enumerate(coros)]
        for i, t in tasks.items():
            out[i] = await t
    finally:
        for t in tasks.values():
            t.cancel()
    return out
