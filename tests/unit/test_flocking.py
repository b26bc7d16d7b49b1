"""Chapter 2 flocking laws (2.22), (2.30), (2.38), (2.42)-(2.47) over the rows + edges view."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.control.flocking import LAWS, FlockingParams, LawInputs, alpha_term, beta_term, local_com
from agent.core.graph import Edges
from agent.control.primitives import sigma_norm_scalar
from world.sim.radio import link_edges, neighbour_lists

PRM = FlockingParams(d_m=7.5)


def _inputs(q, p, edges, n_out, tq, tp, known, centers=None, radii=None, com=None) -> LawInputs:
    dim = q.shape[1]
    return LawInputs(
        q=q, p=p, edges=edges, n_out=n_out, target_q=tq, target_p=tp, target_known=known,
        obstacle_centers=np.zeros((0, dim)) if centers is None else centers,
        obstacle_radii=np.zeros(0) if radii is None else radii, global_com=com,
    )


def _random_swarm(seed: int, n: int, dim: int, side: float, speed: float = 3.0):
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, side, (n, dim)), rng.uniform(-speed, speed, (n, dim)), rng


# --- alpha term (2.22) -----------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_symmetric_pair_forces_cancel_exactly(dim):
    rng = np.random.default_rng(dim)
    for _ in range(20):
        q = rng.uniform(0, 6, (2, dim))
        p = rng.normal(size=(2, dim))
        e = link_edges(q, PRM.r_m)
        f = alpha_term(q, p, e, 2, PRM)
        # z_ji = -z_ij and p_i - p_j = -(p_j - p_i) are exact in IEEE arithmetic, so f_ij = -f_ji exactly
        np.testing.assert_array_equal(f[0], -f[1])
        # the consensus part alone (c1_alpha = 0) cancels as well
        cons_only = FlockingParams(d_m=7.5, c1_alpha=0.0, c2_alpha=7.0)
        g = alpha_term(q, p, e, 2, cons_only)
        np.testing.assert_array_equal(g[0], -g[1])
        if len(e.i):
            assert np.any(g != 0.0)


def test_alpha_pair_at_lattice_distance_is_in_equilibrium():
    q = np.array([[0.0, 0.0], [7.5, 0.0]])
    p = np.zeros_like(q)
    f = alpha_term(q, p, link_edges(q, PRM.r_m), 2, PRM)
    np.testing.assert_allclose(f, 0.0, atol=1e-9)
    # closer: repulsion pushes row 0 to -x; farther (still within r): attraction pulls it to +x
    for x, sign in ((5.0, -1.0), (8.5, 1.0)):
        q = np.array([[0.0, 0.0], [x, 0.0]])
        f = alpha_term(q, p, link_edges(q, PRM.r_m), 2, PRM)
        assert np.sign(f[0, 0]) == sign and f[0, 1] == 0.0


def test_alpha_ignores_radio_edges_beyond_r():
    q = np.array([[0.0, 0.0], [PRM.r_m * 1.05, 0.0]])
    p = np.array([[0.0, 0.0], [5.0, 1.0]])
    e = link_edges(q, 2.0 * PRM.r_m)
    assert len(e.i) == 2
    assert np.all(alpha_term(q, p, e, 2, PRM) == 0.0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(2, 40), dim=st.sampled_from([2, 3]), side=st.floats(5.0, 40.0))
def test_alpha_forces_sum_to_zero(seed, n, dim, side):
    q, p, _ = _random_swarm(seed, n, dim, side)
    e = link_edges(q, PRM.r_m)
    f = alpha_term(q, p, e, n, PRM)
    scale = np.abs(f).sum() + 1.0
    assert np.linalg.norm(f.sum(axis=0)) <= 1e-12 * scale


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(2, 40), dim=st.sampled_from([2, 3]))
def test_com_dynamics_of_single_com_and_no_com(seed, n, dim):
    """Without obstacles and with everyone knowing the target, the alpha terms cancel in the
    mean, so q_bar'' = -(c1_mt + c1_sc)(q_bar - q_t) - (c2_mt + c2_sc)(p_bar - p_t) (2.47)."""
    q, p, rng = _random_swarm(seed, n, dim, 25.0)
    prm = FlockingParams(d_m=7.5, c1_mt=rng.uniform(0.5, 5), c1_sc=rng.uniform(0.5, 5)).resolved
    e = link_edges(q, prm.r_m)
    q_t, p_t = rng.uniform(-50, 50, dim), rng.uniform(-10, 10, dim)
    tq, tp = np.tile(q_t, (n, 1)), np.tile(p_t, (n, 1))
    known = np.ones(n, dtype=bool)
    q_bar, p_bar = q.mean(axis=0), p.mean(axis=0)
    scale = np.abs(alpha_term(q, p, e, n, prm)).sum() / n + 1.0

    u = LAWS["single_com"](_inputs(q, p, e, n, tq, tp, known, com=(q_bar, p_bar)), prm)
    expected = -(prm.c1_mt + prm.c1_sc) * (q_bar - q_t) - (prm.c2_mt + prm.c2_sc) * (p_bar - p_t)
    np.testing.assert_allclose(u.mean(axis=0), expected, rtol=1e-9, atol=1e-11 * scale)

    u = LAWS["no_com"](_inputs(q, p, e, n, tq, tp, known), prm)
    expected = -prm.c1_mt * (q_bar - q_t) - prm.c2_mt * (p_bar - p_t)
    np.testing.assert_allclose(u.mean(axis=0), expected, rtol=1e-9, atol=1e-11 * scale)


def test_single_com_without_global_com_raises():
    q = np.zeros((1, 2))
    x = _inputs(q, q, Edges.star(0), 1, q, q, np.ones(1, bool))
    with pytest.raises(ValueError, match="global CoM"):
        LAWS["single_com"](x, PRM)


# --- local CoM (2.44) ------------------------------------------------------------------------


def test_local_com_includes_self_and_only_neighbours_within_r():
    r = PRM.r_m
    q = np.array([[0.0, 0.0], [0.4 * r, 0.0], [1.6 * r, 0.0]])
    p = np.array([[1.0, 0.0], [3.0, 2.0], [-4.0, 5.0]])
    e = link_edges(q, 2.0 * r)  # the radio hears everyone; (2.44) must still use only ||q_ij|| <= r
    assert len(e.i) == 6
    q_c, p_c = local_com(q, p, e, 3, PRM)
    np.testing.assert_allclose(q_c, [q[:2].mean(0), q[:2].mean(0), q[2]])
    np.testing.assert_allclose(p_c, [p[:2].mean(0), p[:2].mean(0), p[2]])


def test_local_com_of_isolated_agent_is_itself():
    q, p = np.array([[3.0, 4.0, 5.0]]), np.array([[1.0, 2.0, 3.0]])
    q_c, p_c = local_com(q, p, Edges.star(0), 1, PRM)
    np.testing.assert_array_equal(q_c, q)
    np.testing.assert_array_equal(p_c, p)


def test_multi_com_tracks_the_local_com():
    r = PRM.r_m
    q = np.array([[0.0, 0.0], [1.6 * r, 0.0]])  # out of each other's range: alpha terms vanish
    p = np.array([[1.0, 0.0], [0.0, -1.0]])
    q_t, p_t = np.array([10.0, 20.0]), np.array([2.0, 2.0])
    x = _inputs(q, p, link_edges(q, 2 * r), 2, np.tile(q_t, (2, 1)), np.tile(p_t, (2, 1)), np.ones(2, bool))
    u = LAWS["multi_com"](x, PRM)
    c1, c2 = PRM.c1_mt + PRM.c1_mc, PRM.resolved.c2_mt + PRM.resolved.c2_mc
    np.testing.assert_allclose(u, -c1 * (q - q_t) - c2 * (p - p_t))


# --- node view == batch view (the engines' equivalence) --------------------------------------


def _node_view(i: int, q, p, nbrs: list[int]):
    rows = [i, *nbrs]
    return q[rows], p[rows], Edges.star(len(nbrs))


@pytest.mark.parametrize("law", sorted(LAWS))
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(4))
def test_node_view_is_bit_identical_to_batch_view(law, dim, seed):
    n = 40
    q, p, rng = _random_swarm(seed, n, dim, 30.0)
    centers = rng.uniform(0.0, 30.0, (3, dim))
    radii = rng.uniform(1.0, 4.0, 3)
    # agents inside an obstacle make no sense; push them out to just beyond the boundary ring
    for c, rad in zip(centers, radii):
        d = q - c
        dist = np.linalg.norm(d, axis=1)
        inside = dist < rad + 0.5
        q[inside] = c + d[inside] / dist[inside, None] * (rad + 0.5 + rng.uniform(0, 3, inside.sum()))[:, None]
    tq = rng.uniform(-50, 50, (n, dim))
    tp = rng.uniform(-5, 5, (n, dim))
    known = rng.random(n) < 0.7
    com = (q.mean(axis=0), p.mean(axis=0))
    prm = FlockingParams(d_m=7.5)
    e = link_edges(q, prm.r_m * 1.3)  # radio range beyond r: the r-mask must act the same in both views
    assert len(e.i) > 0
    batch = LAWS[law](_inputs(q, p, e, n, tq, tp, known, centers, radii, com), prm)
    near_obstacle = 0
    for i, nbrs in enumerate(neighbour_lists(e, n)):
        qi, pi, ei = _node_view(i, q, p, nbrs)
        node = LAWS[law](_inputs(qi, pi, ei, 1, tq[i : i + 1], tp[i : i + 1], known[i : i + 1], centers, radii, com), prm)
        assert node.shape == (1, dim)
        assert np.array_equal(node[0], batch[i]), f"row {i}: {node[0]} != {batch[i]}"
        near_obstacle += bool(np.any(np.linalg.norm(q[i] - centers, axis=1) - radii <= prm.r_prime_m))
    assert near_obstacle > 0  # the beta term was exercised


# --- beta term (2.30) ------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_beta_term_zero_beyond_r_prime_and_repulsive_inside(dim):
    rng = np.random.default_rng(10 + dim)
    y, radius = rng.uniform(-5, 5, dim), 6.0
    dirs = rng.normal(size=(200, dim))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    rp = PRM.r_prime_m
    gap_far = rng.uniform(rp * 1.001, 5 * rp, 200)
    q_far = y + dirs * (radius + gap_far)[:, None]
    p_any = rng.normal(scale=5.0, size=(200, dim))
    assert np.all(beta_term(q_far, p_any, y[None], np.array([radius]), PRM) == 0.0)

    gap_near = rng.uniform(0.02 * rp, 0.95 * rp, 200)
    q_near = y + dirs * (radius + gap_near)[:, None]
    # at rest, and moving tangentially: the radial component points away from the obstacle
    tangential = p_any - dirs * np.einsum("ik,ik->i", p_any, dirs)[:, None]
    for p in (np.zeros_like(q_near), tangential):
        f = beta_term(q_near, p, y[None], np.array([radius]), PRM)
        assert np.all(np.einsum("ik,ik->i", f, dirs) > 0.0)
    # at rest the force is purely radial
    f = beta_term(q_near, np.zeros_like(q_near), y[None], np.array([radius]), PRM)
    radial = np.einsum("ik,ik->i", f, dirs)[:, None] * dirs
    np.testing.assert_allclose(f, radial, atol=1e-9 * np.abs(f).max())


def test_beta_term_sums_over_obstacles():
    q = np.array([[0.0, 0.0]])
    p = np.array([[1.0, 2.0]])
    centers = np.array([[-7.0, 0.0], [0.0, 8.0]])
    radii = np.array([3.0, 4.0])
    both = beta_term(q, p, centers, radii, PRM)
    one = beta_term(q, p, centers[:1], radii[:1], PRM) + beta_term(q, p, centers[1:], radii[1:], PRM)
    np.testing.assert_array_equal(both, one)
    assert np.all(beta_term(q, p, np.zeros((0, 2)), np.zeros(0), PRM) == 0.0)


# --- FlockingParams ------------------------------------------------------------------------


def test_params_derived_quantities():
    raw = FlockingParams(d_m=7.5, k=1.2, c1_alpha=100.0, c1_beta=400.0, c1_mt=4.0, c2_mt=0.5)
    assert raw.c2_alpha is None and raw.c_ve is None  # the fields hold what was given
    prm = raw.resolved
    assert prm.r_m == pytest.approx(9.0)
    assert prm.r_prime_m == pytest.approx(0.6 * 9.0)
    assert prm.c2_alpha == pytest.approx(20.0)
    assert prm.c2_beta == pytest.approx(40.0)
    assert prm.c2_mt == 0.5  # an explicit c2 is kept
    for name in ("sc", "mc"):
        assert getattr(prm, f"c2_{name}") == pytest.approx(2.0 * math.sqrt(getattr(prm, f"c1_{name}")))
    assert prm.c_a == prm.d_alpha and prm.c1_alpha_weak == 50.0 and prm.c1_mt_weak == 8.0
    assert prm.c_ve == pytest.approx(2.0 * math.sqrt(30.0))
    assert prm.resolved is prm and hash(raw) != hash(prm)
    assert prm.r_alpha == pytest.approx(sigma_norm_scalar(9.0, prm.eps))
    assert prm.d_alpha == pytest.approx(sigma_norm_scalar(7.5, prm.eps))
    assert prm.d_beta == pytest.approx(sigma_norm_scalar(5.4, prm.eps))


@pytest.mark.parametrize("kwargs", [{"d_m": 0.0}, {"d_m": -1.0}, {"d_m": 7.5, "k": 1.0}, {"d_m": 7.5, "k": 0.5}])
def test_params_reject_invalid_geometry(kwargs):
    with pytest.raises(ValueError, match="d_m"):
        FlockingParams(**kwargs)


def test_params_are_one_declaration_with_the_scenario():
    """[control] is a FlockingParams subclass: same keys, same defaults, same ranges."""
    import msgspec

    from world.scenario import Control, ScenarioError, load_scenario

    assert set(FlockingParams.__struct_fields__) <= set(Control.__struct_fields__)
    assert Control().params == FlockingParams()
    with pytest.raises(ScenarioError, match=r"^control\.k: Expected `float` > 1\.0$"):
        load_scenario("ch2_sine", ["control.k=1.0"])
    with pytest.raises(msgspec.ValidationError, match="h_alpha"):
        msgspec.convert({"h_alpha": 1.5}, FlockingParams)
    assert msgspec.structs.replace(PRM, d_m=5.0).r_m == pytest.approx(6.0)  # no stale derived values
