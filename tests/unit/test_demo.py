"""The demo does what docs/scenarios.md says: the flock passes the gap and gathers at the stopped target."""

from world.engines.batch import run_batch
from world.runs.output import metrics_document
from world.scenario import load_scenario


def test_demo_flock_passes_the_gap_and_gathers_at_the_stopped_target():
    sc = load_scenario("demo")
    assert sc.seed == 7
    s = metrics_document(run_batch(sc))["summary"]
    # docs/scenarios.md, `demo`: seed 7 gives 30 of 30 past the gap and a CoM error of 5.1 m at t = 5 s.
    assert s["past_gap_final"] == sc.swarm.n == 30
    assert 3.0 < s["com_error_final"] < 8.0
    assert s["collisions"] == 0
    assert s["connectivity_final"] == 1.0
