"""The plug-in contract (agent/control/law.py), checked over every registered law."""

from __future__ import annotations

import numpy as np
import pytest

from agent import protocol as proto
import agent.laws as registry
from agent.control.law import LawBase, RowRng
from agent.exchange import DenseRound, SparseRound, answer_batch
from agent.tick import Rows, Sensing, plan, run_sync
from world.to_agent import decide_config
from world.sim.physics import target_paths
from world.sim.sensors import Sensors
from world.sim.physics import initial_state, obstacle_arrays
from world.scenario import load_scenario


@pytest.mark.parametrize("name", registry.LAW_NAMES)
def test_every_law_follows_the_contract(name):
    law = registry.get_law(name)
    assert isinstance(law, LawBase) and law.name == name
    for channel in law.channels:  # every channel it uses is registered with a round type
        assert issubclass(proto.ROUND_CHANNELS[channel], proto.RoundMsg)
    scenario, overrides = law.example
    sc = load_scenario(scenario, [*overrides, f"control.law={name!r}"])
    assert sc.sim.steps * sc.swarm.n <= 5000, "examples run in CI on both engines: keep them small"
    # one tick through the plan: every exchange it yields is of a known kind and on a declared channel
    cfg = decide_config(sc)
    q, p = initial_state(sc)
    sensors = Sensors(sc, target_paths(sc))
    centers, radii = obstacle_arrays(sc)
    obs = sensors.observe(q, p, 0.0)
    seen = []

    def answer(ex):
        seen.append(ex)
        return answer_batch(ex, obs.edges)

    rows = Rows.start(np.arange(sc.swarm.n), sc.sim.dim)
    decision = run_sync(plan(cfg, rows, Sensing(0, obs.q, obs.p, obs.sensed, centers, radii)), answer)
    assert decision.u.shape == q.shape and np.isfinite(decision.u).all()
    rounds = [ex for ex in seen if isinstance(ex, (DenseRound, SparseRound))]
    assert {ex.channel for ex in rounds} <= set(law.channels)
    if law.channels:
        assert rounds, f"{name} declares channels {law.channels} but exchanged nothing"


def test_row_streams_depend_only_on_the_agent_id():
    """The batch engine (all rows) and a node (its own row) draw the same numbers for one agent."""
    all_rows = RowRng(7, np.arange(5), "learn")
    node3 = RowRng(7, np.array([3]), "learn")
    for tick in (0, 1, 250):
        assert all_rows.random(tick)[3] == node3.random(tick)[0]
        assert all_rows.random(tick, round=2)[3] == node3.random(tick, round=2)[0]
    assert all_rows.random(1)[3] != all_rows.random(2)[3]
    assert RowRng(8, np.array([3]), "learn").random(1)[0] != node3.random(1)[0]
    assert RowRng(7, np.array([3]), "other").random(1)[0] != node3.random(1)[0]
