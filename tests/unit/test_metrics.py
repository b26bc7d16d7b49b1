"""Run metrics (world/sim/metrics.py, docs/metrics.md) on hand-built configurations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from world.sim.metrics import (
    Recorder,
    close_pairs,
    com_error,
    connectivity,
    deviation_energy,
    min_pair_distance,
    obstacle_clearance,
    past_gate,
    velocity_mismatch,
)

R = 9.0


def _clusters(sizes: list[int], dim: int = 2, gap: float = 100.0) -> np.ndarray:
    """Chains of agents 5 m apart (connected at r = 9), clusters ``gap`` apart."""
    blocks = []
    for c, size in enumerate(sizes):
        blk = np.zeros((size, dim))
        blk[:, 0] = c * gap + 5.0 * np.arange(size)
        blocks.append(blk)
    return np.concatenate(blocks)


# --- connectivity ----------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_connectivity_of_a_connected_graph_is_one(dim):
    assert connectivity(_clusters([6], dim), R) == 1.0


@settings(max_examples=50, deadline=None)
@given(sizes=st.lists(st.integers(1, 6), min_size=1, max_size=6))
def test_connectivity_counts_components(sizes):
    n, c = sum(sizes), len(sizes)
    expected = 1.0 if n == 1 else (n - c) / (n - 1)
    assert connectivity(_clusters(sizes), R) == pytest.approx(expected)


def test_connectivity_of_a_single_agent_is_one():
    assert connectivity(np.array([[3.0, 4.0]]), R) == 1.0


def test_connectivity_of_isolated_agents_is_zero():
    assert connectivity(_clusters([1, 1, 1, 1]), R) == 0.0


# --- com error, velocity mismatch, deviation energy ------------------------------------------


def test_com_error():
    q = np.array([[0.0, 0.0], [4.0, 0.0], [2.0, 6.0]])  # CoM (2, 2)
    assert com_error(q, np.array([5.0, 6.0])) == pytest.approx(5.0)
    assert com_error(q, np.array([2.0, 2.0])) == pytest.approx(0.0)


def test_velocity_mismatch():
    p = np.tile([3.0, -1.5, 2.0], (7, 1))
    assert velocity_mismatch(p) == pytest.approx(0.0, abs=1e-24)
    p = np.array([[1.0, 0.0], [-1.0, 0.0]])
    assert velocity_mismatch(p) == pytest.approx(1.0)


def test_deviation_energy():
    d = 7.5
    assert deviation_energy(np.array([[0.0, 0.0], [d, 0.0]]), R, d) == pytest.approx(0.0)
    # one pair at distance 6: (6 - 7.5)^2 / (|E| + 1) = 2.25 / 2
    assert deviation_energy(np.array([[0.0, 0.0], [6.0, 0.0]]), R, d) == pytest.approx(1.125)
    # no pair within r: no lattice to deviate from
    assert deviation_energy(np.array([[0.0, 0.0], [20.0, 0.0]]), R, d) == 0.0


def test_distances_and_clearance():
    q = np.array([[0.0, 0.0], [3.0, 4.0], [10.0, 0.0], [10.2, 0.0]])
    assert min_pair_distance(q) == pytest.approx(0.2)
    assert min_pair_distance(q[:1]) == math.inf
    assert close_pairs(q, 0.5) == {(2, 3)}
    centers, radii = np.array([[0.0, 10.0]]), np.array([4.0])
    np.testing.assert_allclose(obstacle_clearance(q, centers, radii), np.linalg.norm(q - centers[0], axis=1) - 4.0)
    assert np.all(obstacle_clearance(q, np.zeros((0, 2)), np.zeros(0)) == math.inf)


def test_past_gate_counts_agents_beyond_the_line_through_the_centres():
    a, b = np.array([0.0, -10.0]), np.array([0.0, 10.0])
    q = np.array([[-5.0, 0.0], [-1.0, 30.0], [2.0, 0.0], [7.0, -40.0], [3.0, 3.0]])
    start_side = float((b - a)[0] * (q[0] - a)[1] - (b - a)[1] * (q[0] - a)[0])
    assert start_side > 0
    assert past_gate(q, a, b, start_side) == 3
    assert past_gate(q, a, b, -start_side) == 2
    # 3-D positions: only x, y matter
    q3 = np.concatenate([q, np.full((5, 1), 50.0)], axis=1)
    assert past_gate(q3, np.append(a, 0.0), np.append(b, -3.0), start_side) == 3


# --- Recorder --------------------------------------------------------------------------------


def _recorder(**kw) -> Recorder:
    args = dict(r_m=R, d_m=7.5, r_prime_m=5.4, collision_m=0.5, centers=np.zeros((0, 2)), radii=np.zeros(0))
    args.update(kw)
    return Recorder(**args)


def test_collisions_exclude_the_initial_placement():
    rec = _recorder()
    p = np.zeros((3, 2))
    target = np.zeros(2)
    rec.observe(0, 0.0, np.array([[0.0, 0.0], [0.1, 0.0], [20.0, 0.0]]), p, target)  # random start: overlap
    rec.observe(1, 0.1, np.array([[0.0, 0.0], [3.0, 0.0], [20.0, 0.0]]), p, target)
    s = rec.summary()
    assert s["collisions"] == 0
    assert s["initial_min_distance"] == pytest.approx(0.1)
    assert s["min_inter_agent_distance"] == pytest.approx(3.0)
    rec.observe(2, 0.2, np.array([[0.0, 0.0], [3.0, 0.0], [3.2, 0.0]]), p, target)
    rec.observe(3, 0.3, np.array([[0.0, 0.0], [3.0, 0.0], [3.3, 0.0]]), p, target)  # the same pair again
    s = rec.summary()
    assert s["collisions"] == 1
    assert s["min_inter_agent_distance"] == pytest.approx(0.2)


def test_obstacle_window_mean_uses_only_near_obstacle_rows():
    centers, radii = np.array([[100.0, 0.0]]), np.array([10.0])
    rec = _recorder(centers=centers, radii=radii)
    p = np.zeros((2, 2))
    target = np.zeros(2)
    # (x of the pair, CoM error): far, near, near, far
    for step, (x, err) in enumerate([(0.0, 1.0), (87.0, 4.0), (86.0, 6.0), (40.0, 100.0)]):
        q = np.array([[x, -1.0], [x, 1.0]])  # CoM (x, 0); clearance 90 - x
        rec.observe(step, 0.1 * step, q, p, np.array([x - err, 0.0]))
    s = rec.summary()
    assert [r["near_obstacle"] for r in rec.rows] == [0.0, 1.0, 1.0, 0.0]
    assert s["obstacle_window_steps"] == 2
    assert s["com_error_obstacle_mean"] == pytest.approx(5.0)
    assert s["com_error_mean"] == pytest.approx((1.0 + 4.0 + 6.0 + 100.0) / 4)
    assert s["com_error_final"] == pytest.approx(100.0)
    assert s["min_obstacle_clearance"] == pytest.approx(math.hypot(13.0, 1.0) - 10.0)


def test_summary_without_target_or_obstacles():
    rec = _recorder()
    q = np.array([[0.0, 0.0], [5.0, 0.0], [50.0, 0.0]])
    rec.observe(0, 0.0, q, np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]]), None)
    s = rec.summary()
    assert s["com_error_mean"] is None and s["com_error_obstacle_mean"] is None
    assert s["com_error_final"] is None  # NaN is reported as null
    assert s["connectivity_min"] == pytest.approx(0.5) and s["connected_fraction"] == 0.0
    assert s["min_obstacle_clearance"] is None  # inf is reported as null
    assert s["velocity_mismatch_final"] == pytest.approx(0.0)


def test_gate_past_counts_in_recorder():
    centers, radii = np.array([[0.0, -7.0], [0.0, 7.0]]), np.array([3.0, 3.0])
    rec = _recorder(centers=centers, radii=radii, gate=(0, 1))
    p = np.zeros((4, 2))
    xs = [[-20.0, -18.0, -16.0, -14.0], [-4.0, -2.0, 1.0, 30.0], [2.0, 4.0, 6.0, 8.0]]
    for step, row in enumerate(xs):
        q = np.stack([row, np.zeros(4)], axis=1)
        rec.observe(step, float(step), q, p, np.zeros(2))
    assert [r["past_gap"] for r in rec.rows] == [0, 2, 4]
    s = rec.summary()
    assert s["past_gap_final"] == 4
    assert [r["near_obstacle"] for r in rec.rows] == [0.0, 1.0, 1.0]
    assert s["past_gap_obstacle_mean"] == pytest.approx(3.0)
