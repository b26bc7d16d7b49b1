"""One tick plan per Host (agent/runtime/hostplan.py): a packed process's actors as the rows of one plan
give every actor the command its own one-row plan gives, to the last bit, also when an actor's
obs is missing or late (the others do not wait for it)."""

from __future__ import annotations

import asyncio
import dataclasses

import numpy as np
import pytest

from agent.tick import Rows
from bench.nodecost import PackedHost


def _run(law: str, shared: bool, script, actors: int = 6, links: int = 3, overrides=(), fast: bool = False,
         scenario: str = "ch2_sine", save_q=None, tables=None):
    """Commands {(tick, id): accel} of ``script`` (a list of tick() keyword sets) on a packed host."""
    def settings(s):
        if fast:
            s = dataclasses.replace(s, recovery_after_s=0.05, round_deadline_s=0.3)
        if tables is not None:
            s = dataclasses.replace(s, q_table=tables[s.id])
        return dataclasses.replace(s, save_q=save_q) if save_q is not None else s

    async def main():
        h = PackedHost(law, actors, links, shared, list(overrides), settings, scenario)
        h.start()
        await h.tick(-1)
        out = {}
        for kw in script:
            got = await h.tick(spin=False, **kw)
            out.update({(kw["k"], i): tuple(c.accel_mps2) for i, c in got.items()})
        await h.stop()
        return out, h

    return asyncio.run(main())


@pytest.mark.parametrize("law", ["no_com", "single_com", "multi_com", "consensus_rendezvous", "adaptive"])
def test_one_plan_over_the_actors_gives_each_its_own_plans_bits(law):
    script = [{"k": k} for k in range(8)]
    shared, h = _run(law, True, script)
    alone, h1 = _run(law, False, script)
    assert shared == alone  # exact tuples of floats
    assert len(shared) == 6 * 8
    assert any(any(v != 0.0 for v in u) for u in shared.values())  # the law did something
    # per actor, the same messages went out and came in
    for a, b in zip(h.host.nodes, h1.host.nodes):
        assert dict(a.sent) == dict(b.sent) and dict(a.received) == dict(b.received)
        assert a.deadline_drops == b.deadline_drops == 0


def test_each_actor_publishes_a_belief_the_world_decodes_with_either_plan():
    from agent import protocol as proto

    script = [{"k": k} for k in range(3)]
    beliefs = []
    for shared in (True, False):
        _, h = _run("multi_com", shared, script)
        drops = proto.DropCounter()
        got = [proto.decode("belief", b, drops, known_ids=range(h.cfg.n_agents), dim=h.cfg.dim) for b in h.tr.beliefs]
        assert got and None not in got, drops.by_reason  # e.g. a (1, dim) CoM instead of (dim,): undecodable
        assert all(len(b.com_m) == h.cfg.dim for b in got)
        beliefs.append(sorted((b.tick, b.id, tuple(b.com_m)) for b in got))
    assert beliefs[0] == beliefs[1] and {i for _, i, _ in beliefs[0]} == set(range(6))


def test_a_missing_or_late_obs_holds_nobody_up_and_changes_no_bits():
    # tick 3: actor 2 gets no obs at all; tick 5: actor 4's comes only after the others' tick.
    script = [{"k": 0}, {"k": 1}, {"k": 2}, {"k": 3, "skip": (2,)}, {"k": 4},
              {"k": 5, "skip": (4,)}, {"k": 5, "only": (4,)}, {"k": 6}, {"k": 7}]
    shared, h = _run("multi_com", True, script, fast=True)
    alone, h1 = _run("multi_com", False, script, fast=True)
    assert shared == alone
    assert (3, 2) not in shared and (5, 4) in shared and (7, 2) in shared
    # those that hear 2 dropped it at the deadline of tick 3, those that hear 4 dropped it at tick 5
    # (its obs came after their tick); 4 itself, late, found its neighbours' states waiting
    hear = {j: {i for i, ln in h.links.items() if j in ln} for j in (2, 4)}
    assert hear[2] and hear[4] and 4 not in hear[4]
    assert [n.deadline_drops for n in h.host.nodes] == [(i in hear[2]) + (i in hear[4]) for i in range(6)]
    assert [n.deadline_drops for n in h1.host.nodes] == [n.deadline_drops for n in h.host.nodes]


def test_rows_concat_and_take_round_trip_law_memories():
    from agent.learning.predator import fresh_memory
    from agent.learning.params import LearningParams

    lp = LearningParams()
    parts = []
    for i in range(3):
        r = Rows.start(np.array([i]), 2)
        mem = fresh_memory(1, 2, lp, None, 0, 4)
        r.memory["predator_avoidance"] = mem
        r.memory["predator_avoidance"].q[:] = i + 1.0
        r.beliefs.stamp[:] = 10 + i
        parts.append(r)
    rows = Rows.concat(parts)
    assert rows.ids.tolist() == [0, 1, 2] and rows.beliefs.stamp.tolist() == [10, 11, 12]
    assert rows.memory["predator_avoidance"].q.shape[0] == 3
    back = rows.take(np.array([1]))
    assert back.ids.tolist() == [1] and back.beliefs.stamp.tolist() == [11]
    assert (back.memory["predator_avoidance"].q == 2.0).all()
    with pytest.raises(ValueError):
        Rows.concat([parts[0], Rows.start(np.array([5]), 2)])  # a law memory in one only


def test_each_actor_starts_from_and_saves_its_own_learned_table(tmp_path):
    """--q-table / --save-q in a packed process: the actors' tables are stacked into the shared
    learning memory and each actor writes back its own row (no predator here: nothing learns)."""
    script = [{"k": k} for k in range(6)]
    _run("predator_avoidance", True, script, scenario="ch5_predator", save_q=str(tmp_path / "first"))
    shape = np.load(tmp_path / "first" / "agent-0.npy").shape
    tables = {i: np.full(shape, i + 1.0) for i in range(6)}
    for shared in (True, False):
        out = tmp_path / str(shared)
        _run("predator_avoidance", shared, script, scenario="ch5_predator", save_q=str(out),
             tables=tables)
        for i in range(6):
            assert np.array_equal(np.load(out / f"agent-{i}.npy"), tables[i])
