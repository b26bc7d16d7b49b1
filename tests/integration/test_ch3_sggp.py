"""C3.3 / C3.4 on the batch engine (the processes engine selects the same agents: see
tests/integration/test_equivalence.py).

Measured (seed 5, 120 agents): SGGP splits 60 / 60 in 76 rounds and 1,513 messages; both groups
keep their lattice (t_F = 0) and track within Theta_T = 40 m after 1.2 s / 2.3 s; random
selection (RS) leaves two interleaved halves that the alpha cohesion holds together: neither
group forms or tracks within the run. Merge: after target 2 vanishes all 120 agents track
target 1 again (one connected group, final CoM error 7 m)."""

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from agent.partition.reference import sggp_reference
from world.engines.batch import run_batch
from world.runs.output import metrics_document
from world.scenario import load_scenario


@pytest.fixture(scope="module")
def sggp():
    sc = load_scenario("ch3_sggp")
    res = run_batch(sc)
    return sc, res, metrics_document(res)


def test_sggp_splits_exactly_theta_s_as_a_connected_subgraph_with_the_seed(sggp):
    sc, res, doc = sggp
    part = doc["partition"]
    selected = part["selected"]
    assert len(selected) == sc.swarm.n // 2 == 60
    assert part["seed"] in selected
    # the snapshot graph the protocol ran on: positions at the appearance tick
    tick = res.extra["partition_events"]["1"]
    snap = run_batch(load_scenario("ch3_sggp", [f"sim.steps={tick}", "sim.record_every=100000"]), record_steps=False)
    q = snap.final_q
    r = sc.control.k * sc.control.d_m
    pairs = cKDTree(q).query_pairs(r, output_type="ndarray")
    nbrs = {i: [] for i in range(len(q))}
    for a, b in pairs.tolist():
        nbrs[a].append(b)
        nbrs[b].append(a)
    target = np.asarray(sc.targets[1].offset_m) + np.asarray(sc.targets[1].velocity_mps) * tick * sc.sim.dt_s \
        + np.asarray(sc.targets[1].amplitude_m) * np.sin(tick * sc.sim.dt_s)
    assert sggp_reference({i: q[i] for i in range(len(q))}, nbrs, target, 60) == set(selected)
    sub = np.array(selected)
    adj = np.zeros((60, 60))
    for a, b in pairs.tolist():
        if a in selected and b in selected:
            adj[selected.index(a), selected.index(b)] = 1
    assert connected_components(adj, directed=False)[0] == 1
    assert part["rounds"] > 0 and part["messages"] > 0
    _ = sub


def test_sggp_groups_keep_their_formation_and_track(sggp):
    _, _, doc = sggp
    groups = doc["groups"]
    assert [g["size"] for g in groups] == [60, 60]
    assert all(g["formation_time_s"] == 0.0 for g in groups)
    assert all(g["tracking_time_s"] is not None for g in groups)
    assert doc["summary"]["collisions"] == 0


def test_random_selection_needs_time_to_reform(sggp):
    rs = metrics_document(run_batch(load_scenario("ch3_sggp", ["partition.method='rs'"])))
    assert [g["size"] for g in rs["groups"]] == [60, 60]
    sggp_time = sum(max(g["tracking_time_s"], g["formation_time_s"]) for g in sggp[2]["groups"])
    for g in rs["groups"]:
        # not formed (None) or later than SGGP's whole split
        assert g["formation_time_s"] is None or g["formation_time_s"] > sggp_time


def test_merge_restores_one_group():
    doc = metrics_document(run_batch(load_scenario("ch3_sggp_merge")))
    final = [g["final_size"] for g in doc["groups"]]
    assert final == [120, 0]
    assert doc["summary"]["connectivity_final"] == 1.0
    assert doc["summary"]["com_error_final"] < 15.0


def test_sggp_with_multi_com_tracks_better_in_the_obstacle_space():
    def window_errors(law):
        res = run_batch(load_scenario("ch3_sggp_multi_com", [f"control.law={law!r}"]))
        rows = [r for r in res.recorder.rows if r["near_obstacle"] and "com_error_g0" in r]
        return np.nanmean([r["com_error_g0"] for r in rows]), np.nanmean([r["com_error_g1"] for r in rows])

    multi, no = window_errors("multi_com"), window_errors("no_com")
    assert multi[0] < 0.7 * no[0] and multi[1] < 0.7 * no[1]


def test_repeat_averages_random_selection(tmp_path, capsys):
    import json

    from world.cli.swarm import main

    code = main(["run", "ch3_sggp", "--repeat", "3", "--repeat-key", "partition.rs_seed", "--quiet", "--serial",
                 "--set", "partition.method='rs'", "--set", "swarm.n=20", "--set", "swarm.box_max_m=[30.0, 30.0]",
                 "--set", "sim.steps=300", "--set", "targets.1.appear_s=0.2", "--out", str(tmp_path)])
    assert code == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["repeat"] == 3 and doc["repeat_values"] == [0, 1, 2]
    assert doc["summary"]["collisions"]["n"] == 3
    assert [g["size"]["mean"] for g in doc["groups"]] == [10.0, 10.0]
    selections = {tuple(json.loads((tmp_path / f"run-00{i}" / "metrics.json").read_text())["partition"]["selected"])
                  for i in range(3)}
    assert len(selections) == 3  # a different random half each time
