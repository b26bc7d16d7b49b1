"""One law, two engines: from one seed, processes engine == batch engine."""

import numpy as np
import pytest

from world.batch import run_batch
from world.launch import run_processes
from world.scenario import load_scenario

pytestmark = pytest.mark.integration

# Both engines evaluate the same law functions on the same float64 inputs (positions travel
# as msgpack float64, exactly) and sum per-edge terms in the same (i, j) order, so the
# trajectories agree to the last bit; 1e-9 m leaves room only for a different summation order.
TOL_M = 1e-9


@pytest.mark.parametrize("law", ["multi_com", "single_com", "no_com"])
def test_processes_equal_batch(law):
    overrides = ["swarm.n=20", "sim.steps=300", "swarm.box_max_m=[30.0, 30.0]", f"control.law={law!r}",
                 "sim.record_every=50"]
    if law != "multi_com":
        overrides.append("sim.steps=100")
    sc = load_scenario("ch2_sine", overrides)
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=10)
    diff = np.abs(batch.final_q - proc.final_q).max()
    assert diff < TOL_M, f"max position difference {diff:.3g} m"
    assert np.abs(batch.final_p - proc.final_p).max() < TOL_M * 100
    assert proc.extra["deadline_drops"] == 0
    assert proc.extra["stats_from_agents"] == 20
    # the agents really exchanged states through Zenoh, one per agent per tick
    assert proc.extra["messages"]["sent"]["state"] == 20 * sc.sim.steps
