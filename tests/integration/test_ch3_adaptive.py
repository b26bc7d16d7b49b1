"""C3.2 on the batch engine: adaptive flocking (3.12) shrinks through an 18 m gap that makes
regular flocking (2.38) fragment and lag; it recovers its size after the gap. Seed 4:
adaptive C_final = 1, CoM error 3.8 m; regular C_final = 0.96, 32.8 m."""

import csv

import numpy as np
import pytest

from world.engines.batch import run_batch
from world.runs.output import write_outputs
from world.scenario import load_scenario


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for law in ("adaptive", "no_com"):
        res = run_batch(load_scenario("ch3_adaptive", [f"control.law={law!r}"]))
        d = tmp_path_factory.mktemp(law)
        write_outputs(res, d, plots=False)
        out[law] = (res.recorder.summary(), list(csv.DictReader((d / "timeseries.csv").open())))
    return out


def test_adaptive_passes_whole_where_regular_flocking_fragments(runs):
    ada, reg = runs["adaptive"][0], runs["no_com"][0]
    assert ada["connectivity_final"] == 1.0 and reg["connectivity_final"] < 1.0
    assert ada["past_gap_final"] == 50
    assert ada["com_error_final"] < 0.3 * reg["com_error_final"]
    assert ada["collisions"] == 0


def test_the_network_shrinks_in_the_gap_and_recovers(runs):
    rows = [r for r in runs["adaptive"][1] if r["d_alpha_mean"]]
    d_alpha = float(rows[0]["d_alpha_mean"])
    mins = np.array([float(r["d_alpha_min"]) for r in rows])
    near = np.array([r["near_obstacle"] == "1.0" for r in rows])
    assert mins[near].min() < 0.8 * d_alpha          # agents at the gap shrank their d_i
    assert float(rows[-1]["d_alpha_mean"]) == pytest.approx(d_alpha)  # and all recovered
