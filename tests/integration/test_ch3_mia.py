"""C3.1 on the batch engine: 2 of 50 agents informed after a rendezvous (Algorithm 3, option 2).

Measured (seed 3, c1_t = 3): after the rendezvous (3.1) is connected 55% of the time (the
two informed agents leave, C = 0.98), Algorithm 3 100%. The overshoot of the informed agents
is 0.52 x the initial distance without damping and 0.46 with K_dam = 10: Algorithm 2 barely
helps (the claim "overshoot (almost) gone" does not hold with these gains)."""

import numpy as np
import pytest

from world.engines.batch import run_batch
from world.runs.output import metrics_document
from world.scenario import load_scenario


def _doc(law, *extra):
    return metrics_document(run_batch(load_scenario("ch3_mia", [f"control.law={law!r}", *extra])))


def test_rendezvous_then_two_informed_agents():
    doc = _doc("mia", "sim.steps=1600")
    assert len(doc["informed"]["informed"]) == 2
    assert doc["summary"]["connectivity_min_from"] == 1.0  # the rendezvous formed one network


def test_mia_keeps_the_network_connected_where_the_baseline_breaks():
    base = _doc("informed_baseline")["summary"]
    mia = _doc("mia")["summary"]
    assert base["connectivity_min_from"] < 1.0
    assert base["connected_fraction_from"] < 0.7
    assert mia["connectivity_min_from"] == 1.0
    assert mia["collisions"] == 0 and base["collisions"] == 0


def test_damping_term_reduces_but_does_not_remove_the_overshoot():
    no_damp = _doc("mia", "control.K_dam=0")["informed"]
    damp = _doc("mia")["informed"]
    assert no_damp["overshoot_ratio"] > 0.4            # structural: 2 of 50 agents feel the target
    assert damp["overshoot_m"] < no_damp["overshoot_m"]
    assert damp["overshoot_ratio"] > 0.3               # "(almost) gone" does not reproduce


@pytest.mark.integration
@pytest.mark.parametrize("law", ["mia", "informed_baseline", "mia_relative_damping"])
def test_processes_engine_matches_batch_with_schedule_memory_and_informed_sensing(law):
    from world.engines.launch import run_processes

    sc = load_scenario("ch3_mia_7", [f"control.law={law!r}", "sim.steps=500", "control.schedule.0.until_s=0.4",
                                      "targets.0.disappear_s=0.4", "targets.1.appear_s=0.4",
                                      "targets.1.start_m=[60.0, 60.0]", "sim.record_every=50"])
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=7)
    assert proc.extra["informed"] == batch.extra["informed"] and len(batch.extra["informed"]) == 2
    assert np.abs(batch.final_q - proc.final_q).max() < 1e-9
