"""The transport floor (bench/floor.py): the minimal lockstep exchange the processes engine is
measured against runs on real Zenoh and exchanges exactly the link sets."""

from __future__ import annotations

import numpy as np
import pytest

from agent import protocol as proto
from agent.config import CELL_MARGIN
from bench.floor import cell_inbound, layout, layout_range, run_floor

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


def test_cell_inbound_counts_everyone_in_the_listened_cells():
    q, _, comm = layout_range(120, seed=3)
    side, radius = comm, comm * (1.0 + CELL_MARGIN)
    brute = [sum(1 for j in range(120) if j != i and proto.cell_of(q[j].tolist(), side)
                 in proto.cells_covering(q[i].tolist(), radius, side)) for i in range(120)]
    assert cell_inbound(q, comm) == pytest.approx(np.mean(brute))
    assert cell_inbound(q, comm) > 5.0  # cells bring more than the links


def test_discovery_floor_runs_lockstep_on_the_engines_cell_keys(busy_cores):
    row = run_floor(40, 10, 20, cells=True)
    q, links, comm = layout_range(40, 1)
    assert row["pattern"] == "cells" and row["steps"] == 20 and row["ticks_per_s"] > 0
    assert row["inbound_state_per_agent_tick"] == round(cell_inbound(q, comm), 2)
    assert row["inbound_state_per_agent_tick"] > np.mean([len(ls) for ls in links])
