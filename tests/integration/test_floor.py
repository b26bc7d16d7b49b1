"""The transport floor (bench/floor.py): the minimal lockstep exchange the processes engine is
measured against runs on real Zenoh and exchanges exactly the link sets."""

from __future__ import annotations

import numpy as np
import pytest

from bench.floor import layout, run_floor

pytestmark = [pytest.mark.integration, pytest.mark.timeout(180)]


@pytest.mark.parametrize("n", [20, 120, 500])
def test_layout_has_the_asked_mean_degree_and_symmetric_links(n):
    q, links = layout(n, seed=2, degree=5.0)
    assert q.shape == (n, 2)
    assert abs(np.mean([len(ls) for ls in links]) - 5.0) < 0.1
    assert all(i not in ls and all(i in links[j] for j in ls) for i, ls in enumerate(links))


def test_floor_runs_lockstep_with_packed_actors(busy_cores):
    row = run_floor(6, 3, 20, degree=2.0)
    _, links = layout(6, 1, 2.0)
    assert row["steps"] == 20 and row["ticks_per_s"] > 0 and row["agents_per_process"] == 3
    assert row["inbound_state_per_agent_tick"] == round(float(np.mean([len(ls) for ls in links])), 2)
    assert row["startup_s"] > 0
