"""Chapter 2 claims C2.2 and C2.3 on the batch engine, full dissertation configurations.

C2.2 (120 agents, sine and circle targets through a 28 m gap): the CoM-to-target error of
Single-CoM (2.42) and Multi-CoM (2.43) in the obstacle window is clearly below No-CoM's
(2.38); no collisions; all three form an alpha-lattice. Measured on seed 1 (three seeds in
the issue note): sine 45.3 / 23.5 / 36.4 m, circle 68.8 / 39.4 / 46.6 m.
C2.3 (Theorem 2): in free space the Single-CoM CoM error follows the linear system (2.48).
"""

import numpy as np
import pytest
from scipy.linalg import expm

from world.engines.batch import run_batch
from world.scenario import load_scenario


def _summary(name, law, *extra):
    return run_batch(load_scenario(name, [f"control.law={law!r}", *extra])).recorder.summary()


@pytest.mark.parametrize("name", ["ch2_sine", "ch2_circle"])
def test_com_laws_track_better_in_the_obstacle_window(name):
    s = {law: _summary(name, law) for law in ("no_com", "single_com", "multi_com")}
    no = s["no_com"]["com_error_obstacle_mean"]
    assert no is not None and s["no_com"]["obstacle_window_steps"] > 20
    assert s["single_com"]["com_error_obstacle_mean"] < 0.7 * no
    assert s["multi_com"]["com_error_obstacle_mean"] < 0.85 * no
    for law, summ in s.items():
        assert summ["collisions"] == 0, law
        # alpha-lattice at the end: neighbour distances within ~0.1 d of d = 7.5 m
        assert summ["deviation_energy_final"] < 0.01 * 7.5**2, law
        assert summ["connectivity_final"] >= 0.95, law
    # more agents through the gap at the same time (1 s after the target crossed it);
    # seed 1: sine 19 / 48 / 28, circle 92 / 108 / 115 agents (No / Single / Multi)
    assert s["single_com"]["past_gap_after_target"] > s["no_com"]["past_gap_after_target"]
    assert s["multi_com"]["past_gap_after_target"] > s["no_com"]["past_gap_after_target"]


def test_gain_matched_no_com_closes_most_of_multi_coms_gap_on_the_sine():
    """CLAIMS 'Checked here': with c1_mt = 6 (the CoM laws' total gain) No-CoM tracks as well
    as Multi-CoM on the sine, while Single-CoM keeps its advantage. A finding, not a failure."""
    matched = _summary("ch2_sine", "no_com", "control.c1_mt=6.0")["com_error_obstacle_mean"]
    multi = _summary("ch2_sine", "multi_com")["com_error_obstacle_mean"]
    single = _summary("ch2_sine", "single_com")["com_error_obstacle_mean"]
    assert matched < 1.0 * multi
    assert single < 0.8 * matched


def test_single_com_com_converges_as_theorem_2_predicts():
    sc = load_scenario("ch2_free_space", ["sim.record_every=25"])
    res = run_batch(sc)
    c = sc.control
    c1 = c.c1_mt + c.c1_sc
    c2 = 2 * np.sqrt(c.c1_mt) + 2 * np.sqrt(c.c1_sc)
    a = np.array([[0.0, 1.0], [-c1, -c2]])
    q0 = np.asarray(res.positions[0]).mean(axis=0)
    tgt = sc.targets[0]
    e0 = q0 - np.asarray(tgt.start_m)
    de0 = -np.asarray(tgt.velocity_mps)  # agents start at rest
    worst = 0.0
    for t, q, target in zip(res.t_s, res.positions, res.targets):
        pred = np.array([(expm(a * t) @ np.array([e0[k], de0[k]]))[0] for k in range(2)])
        actual = q.mean(axis=0) - np.asarray(target[0])
        worst = max(worst, float(np.linalg.norm(actual - pred)))
    assert worst < 0.01 * np.linalg.norm(e0)
    # and it is exponential: the error after 6 s is a tiny fraction of the initial one
    assert res.recorder.rows[-1]["com_error"] < 0.02 * np.linalg.norm(e0)
