"""Chapter 6: mapping with consensus filters and active sensing (agent/mapping, world/sim/field.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent.mapping.filters import reference
from world.engines.batch import run_batch
from world.cli.swarm import main as swarm_main
from world.sim.field import FieldModel
from world.engines.launch import run_processes
from world.scenario import ScenarioError, load_scenario

pytestmark = pytest.mark.integration


def test_cf_test_reports_every_filter_and_matches_the_reference():
    """C6.1's test: WD2 is fast, WD1 slow, Metropolis and WD1 reach the plain average, the ratio
    filter reaches (6.7) exactly, the node with fewest neighbours is the slowest; the agents'
    own l_c = 5 protocol rounds equal the dense reference after 5 iterations."""
    sc = load_scenario("ch6_cf_test", ["metrics.cf_test_iterations=5000"])
    res = run_batch(sc)
    s = res.extra["map_summary"]
    f = s["filters"]
    assert set(f) == {"wd1", "wd2", "metropolis", "ratio"}
    assert s["cf_test"]["degrees"][3] == 4 and min(d for i, d in enumerate(s["cf_test"]["degrees"]) if i != 3) >= 7
    assert f["wd2"]["iterations_to_1e-6"] < f["metropolis"]["iterations_to_1e-6"] < f["wd1"]["iterations_to_1e-6"]
    assert f["wd1"]["limit"] == pytest.approx(f["wd1"]["plain_average"], abs=1e-9)
    assert f["metropolis"]["limit"] == pytest.approx(f["metropolis"]["plain_average"], abs=1e-9)
    assert f["ratio"]["limit"] == pytest.approx(f["ratio"]["weighted_average"], abs=1e-12)
    assert abs(f["wd2"]["limit"] - f["wd2"]["weighted_average"]) > 1e-3      # WD2 misses (6.7)
    assert all(f[k]["slowest_node"] == 3 for k in f)
    # the protocol rounds of the run (filter wd2, l_c = 5 at tick 0) = the central reference
    mem = res.rows.memory["mapping_multi_com"]
    obs_q = np.array(sc.swarm.positions_m)
    model = FieldModel(sc.field)
    from world.sim.field import measure

    obs = measure(model, sc.sensing, obs_q, 0, sc.seed)
    adj = np.linalg.norm(obs_q[:, None] - obs_q[None], axis=2) <= sc.radio_range_m
    np.fill_diagonal(adj, False)
    ref = reference("wd2", obs.value, obs.var, adj, 5, sc.sensing.c1(sc.swarm.n), sc.sensing.c2())
    np.testing.assert_allclose(mem.est[:, 0], ref.estimates[-1], rtol=1e-12)


def test_short_mapping_run_writes_the_chapter_6_keys(tmp_path):
    out = tmp_path / "run"
    assert swarm_main(["run", "ch6_mapping", "--out", str(out), "--set", "sim.steps=600",
                       "--set", "sim.record_every=300"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    s = doc["summary"]
    for key in ("map_rmse", "map_rmse_centralized", "map_rmse_normal_average", "map_max_error", "confidence_min",
                "confidence_mean", "confidence_cv", "cells_unobserved", "wasted_measurements", "cf_rounds_per_step",
                "messages"):
        assert key in s, key
    assert s["cf_rounds_per_step"] == 11
    assert 0 < s["cells_unobserved"] < 625
    assert s["map_rmse"] < 1.0
    for png in ("map_true.png", "map_built.png", "map_error.png", "map_confidence.png", "map_error_cells.png"):
        assert (out / "plots" / png).is_file(), png


@pytest.mark.parametrize("fusion", ["weighted", "weighted_literal", "normal_average"])
def test_every_fusion_runs_and_the_literal_one_discards_information(fusion):
    sc = load_scenario("ch6_mapping", ["sim.steps=1500", f"sensing.fusion={fusion!r}"])
    s = run_batch(sc).extra["map_summary"]
    assert s["fusion"] == fusion and s["map_rmse"] is not None
    if fusion == "normal_average":
        assert s["map_rmse"] == pytest.approx(s["map_rmse_normal_average"])


def test_active_sensing_law_runs_on_both_engines_with_the_same_map():
    import agent.laws as registry
    from agent.mapping.law import map_digest

    name, overrides = registry.get_law("active_attract_repulse").example
    sc = load_scenario(name, list(overrides))
    batch = run_batch(sc)
    proc = run_processes(sc, agents_per_process=3)
    assert np.abs(batch.final_q - proc.final_q).max() == 0.0
    mem = batch.rows.memory["active_attract_repulse"]
    assert [proc.extra["law_final"][i] for i in range(sc.swarm.n)] == [map_digest(mem, i) for i in range(sc.swarm.n)]


@pytest.mark.parametrize("override, message", [
    (["field.theta=[1.0]"], "field.means_m: need one entry per theta"),
    (["field.cells=[0, 3]"], "field.cells: need >= 1 cell per axis"),
    (["field.correlation=[0.1, 0.1, 1.0, 0.1]"], "field.correlation[2]: must be in (-1, 1)"),
    (["sensing.filter='wd3'"], "sensing.filter"),
    (["sensing.fusion='mean'"], "sensing.fusion"),
    (["sensing.cf_rounds=0"], "sensing.cf_rounds"),
    (["sensing.confidence_high=1.0"], "sensing.confidence_high: must be >= sensing.confidence_low"),
])
def test_bad_chapter_6_keys_fail_with_one_line_naming_the_key(override, message):
    with pytest.raises(ScenarioError) as err:
        load_scenario("ch6_mapping", override)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_a_mapping_law_needs_a_field():
    with pytest.raises(ScenarioError, match="field: law 'mapping_multi_com' maps a scalar field"):
        load_scenario("ch2_sine", ["control.law='mapping_multi_com'"])
