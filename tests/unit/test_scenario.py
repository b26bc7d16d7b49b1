"""Strict scenario schema, --set overrides and the `swarm run` CLI (the run-output contract)."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from world.engines.batch import run_batch
from world.cli.swarm import main
from world.scenario import ScenarioError, apply_override, load_scenario, scenario_names

SUMMARY_KEYS = (
    "com_error_mean", "com_error_final", "com_error_obstacle_mean", "connectivity_min", "connectivity_final",
    "connected_fraction", "min_inter_agent_distance", "collisions", "min_obstacle_clearance",
    "velocity_mismatch_final",
)


def test_bundled_scenarios_are_listed():
    names = scenario_names()
    assert {"ch2_sine", "ch2_circle", "ch2_free_space", "ch2_single_sensor", "demo"} <= set(names)


@pytest.mark.parametrize("name", scenario_names())
def test_every_bundled_scenario_loads_and_runs(name):
    sc = load_scenario(name, ["sim.steps=20", "sim.record_every=5"])
    assert sc.sim.steps == 20
    res = run_batch(sc)
    assert res.final_q.shape == (sc.swarm.n, sc.sim.dim)
    assert np.isfinite(res.final_q).all() and np.isfinite(res.final_p).all()
    assert len(res.recorder.rows) == 5  # steps 0, 5, 10, 15 and the final one
    s = res.recorder.summary()
    for key in SUMMARY_KEYS:
        v = s[key]
        assert v is None or (isinstance(v, (int, float)) and math.isfinite(v)), (key, v)


def test_seed_argument_overrides_the_file():
    assert load_scenario("ch2_sine", ["seed=5"]).seed == 5
    assert load_scenario("ch2_sine", ["seed=5"], seed=42).seed == 42


# --- errors name the key ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "override, key",
    [
        ("swarm.nn=3", "swarm.nn"),
        ("nope=1", "nope"),
        ("targets.0.bogus=1", "targets[0].bogus"),
        ('swarm.n="many"', "swarm.n"),
        ("sim.dt_s=-1.0", "sim.dt_s"),
        ("swarm.box_min_m=[0.0, 0.0, 0.0]", "swarm.box_min_m"),
        ("targets.0.offset_m=[1.0]", "targets[0].offset_m"),
        ("obstacles.1.center_m=[1.0, 2.0, 3.0]", "obstacles[1].center_m"),
        ("control.law=flocking_deluxe", "control.law"),
        ("targets.7.kind=line", "targets.7.kind"),
        ("sim.steps.x=1", "sim.steps.x"),
    ],
)
def test_bad_scenarios_give_errors_naming_the_key(override, key):
    with pytest.raises(ScenarioError) as info:
        load_scenario("ch2_sine", [override])
    msg = str(info.value)
    assert msg.startswith(f"{key}:"), msg
    assert "\n" not in msg


def test_unknown_law_lists_the_known_ones():
    with pytest.raises(ScenarioError, match="multi_com"):
        load_scenario("ch2_sine", ["control.law=flocking_deluxe"])


def test_unknown_scenario_and_missing_equals():
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario("no_such_scenario")
    with pytest.raises(ScenarioError, match="key=value"):
        load_scenario("ch2_sine", ["swarm.n"])


def test_a_misspelt_scenario_name_gets_the_closest_one(tmp_path):
    with pytest.raises(ScenarioError, match=r"^scenario 'ch2_sinee' not found; did you mean ch2_sine\? "):
        load_scenario("ch2_sinee")
    with pytest.raises(ScenarioError, match="did you mean demo[?]"):
        load_scenario("dmeo")
    with pytest.raises(ScenarioError) as info:
        load_scenario("zzz")
    assert "did you mean" not in str(info.value)


def test_an_empty_scenario_file_names_the_file_and_the_key(tmp_path):
    path = tmp_path / "empty.toml"
    path.write_text("")
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert str(info.value) == f"{path}: name: missing (a required key)"


def test_scenario_from_a_toml_path(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('name = "mine"\n[swarm]\nn = 3\n[[targets]]\nkind = "static"\npos_m = [1.0, 2.0]\n')
    sc = load_scenario(str(path))
    assert sc.name == "mine" and sc.swarm.n == 3 and sc.targets[0].pos_m == [1.0, 2.0]
    path.write_text('name = "mine"\n[swarm]\nn = 3\ncolour = "red"\n')
    with pytest.raises(ScenarioError, match=r"^swarm\.colour: unknown key"):
        load_scenario(str(path))


# --- --set parsing ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "raw, value",
    [
        ("3", 3),
        ("-4", -4),
        ("2.5", 2.5),
        ("1e-3", 1e-3),
        ("inf", math.inf),
        ('"text"', "text"),
        ("bare_word", "bare_word"),
        ("true", True),
        ("[1.0, 2, 3.5]", [1.0, 2, 3.5]),
        ("[[0.0, 1.0], [2.0, 3.0]]", [[0.0, 1.0], [2.0, 3.0]]),
    ],
)
def test_set_values_are_parsed_as_toml(raw, value):
    data: dict = {}
    apply_override(data, f"a.b={raw}")
    assert data == {"a": {"b": value}}
    assert type(data["a"]["b"]) is type(value)


def test_set_indexes_lists_and_creates_tables():
    data = {"targets": [{"kind": "sine"}, {"kind": "line"}], "sim": {"steps": 3}}
    apply_override(data, "targets.1.start_m=[1.0, 2.0]")
    apply_override(data, " sim.dt_s = 0.01")
    apply_override(data, "radio.range_m=12.0")
    apply_override(data, "targets.0=7")
    assert data["targets"][1] == {"kind": "line", "start_m": [1.0, 2.0]}
    assert data["sim"] == {"steps": 3, "dt_s": 0.01}
    assert data["radio"] == {"range_m": 12.0}
    assert data["targets"][0] == 7
    with pytest.raises(ScenarioError, match=r"^targets\.x\.kind: no element 'x'"):
        apply_override(data, "targets.x.kind=line")


def test_set_types_reach_the_scenario():
    sc = load_scenario("ch2_sine", ["swarm.n=7", "control.d_m=5", "sensing.target_range_m=inf", "control.law=no_com"])
    assert sc.swarm.n == 7 and sc.control.d_m == 5.0 and sc.sensing.target_range_m == math.inf
    assert sc.control.law == "no_com"
    # a float where an int is required is refused (strict), not truncated
    with pytest.raises(ScenarioError, match=r"^swarm\.n:"):
        load_scenario("ch2_sine", ["swarm.n=7.5"])


# --- the CLI ---------------------------------------------------------------------------------


def test_cli_bad_key_is_one_line_on_stderr(capsys, tmp_path):
    rc = main(["run", "ch2_sine", "--set", "swarm.nn=3", "--out", str(tmp_path / "x"), "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 2
    assert err.strip() == "swarm: error: swarm.nn: unknown key; did you mean swarm.n?"
    assert "Traceback" not in err and out == ""
    assert not (tmp_path / "x").exists()


def test_cli_bad_agents_per_process(capsys):
    assert main(["run", "ch2_sine", "--agents-per-process", "0", "--quiet"]) == 2
    assert capsys.readouterr().err.startswith("swarm: error: --agents-per-process")


def test_cli_tiny_batch_run_writes_the_contract(capsys, tmp_path):
    out_dir = tmp_path / "run"
    rc = main(["run", "ch2_sine", "--engine", "batch", "--set", "swarm.n=6", "--set", "sim.steps=30",
               "--set", "control.law=multi_com", "--set", "swarm.box_max_m=[20.0, 20.0]",
               "--set", "sim.record_every=10", "--out", str(out_dir), "--no-plots", "--quiet", "--seed", "3"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert str(out_dir) in out
    doc = json.loads((out_dir / "metrics.json").read_text())
    assert doc["engine"] == "batch" and doc["agents"] == 6 and doc["steps"] == 30 and doc["seed"] == 3
    assert doc["law"] == "multi_com" and doc["equation"] == "2.43"
    for key in SUMMARY_KEYS:
        assert key in doc["summary"], key
    with (out_dir / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["step"]) for r in rows] == [0, 10, 20, 30]
    assert {"t", "com_error", "connectivity", "min_distance"} <= set(rows[0])
    assert not (out_dir / "plots").exists()
