"""The flocking kernels (agent/control/kernel.py) and the radio's cell list (world/sim/radio.py).

* compiled == interpreted, bit for bit: the batch engine runs the kernels compiled, a node
  interpreted, and the engines must agree to the last bit;
* the kernels compute the numpy formulation of agent/control/primitives.py: exactly in 2-D,
  to the last bits in 3-D (numpy's einsum sums a 3-vector's squares in another order);
* the cell list finds exactly the pairs a brute-force search finds, rows in id order.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.control import kernel
from agent.control.decide import Sensed, pre_exchange
from agent.control.flocking import LAWS, FlockingParams, LawInputs, alpha_term, beta_term, local_com
from agent.core.graph import Edges
from agent.control.primitives import beta_agents, bump, phi_alpha, phi_beta, sigma_grad, sigma_norm
from agent.control.target_info import TargetBeliefs, relay_update
from world.sim.radio import link_edges

PRM = FlockingParams(d_m=7.5)


def _swarm(seed: int, n: int, dim: int, side: float = 30.0) -> LawInputs:
    rng = np.random.default_rng(seed)
    q, p = rng.uniform(0.0, side, (n, dim)), rng.uniform(-3.0, 3.0, (n, dim))
    centers, radii = rng.uniform(0.0, side, (3, dim)), rng.uniform(1.0, 4.0, 3)
    return LawInputs(q=q, p=p, edges=link_edges(q, PRM.r_m * 1.3), n_out=n, target_q=rng.uniform(-50, 50, (n, dim)),
                     target_p=rng.uniform(-5, 5, (n, dim)), target_known=rng.random(n) < 0.7, obstacle_centers=centers,
                     obstacle_radii=radii, global_com=(q.mean(axis=0), p.mean(axis=0)))


def _everything(x: LawInputs) -> list[np.ndarray]:
    """Every kernel entry point on one swarm."""
    out = [LAWS[name](x, PRM) for name in sorted(LAWS)]
    out += [alpha_term(x.q, x.p, x.edges, x.n_out, PRM), beta_term(x.q, x.p, x.obstacle_centers, x.obstacle_radii, PRM)]
    out += list(local_com(x.q, x.p, x.edges, x.n_out, PRM))
    rng = np.random.default_rng(x.n_out)
    n, dim = x.q.shape
    sent = TargetBeliefs(rng.normal(size=(n, dim)), rng.normal(size=(n, dim)), rng.integers(-1, 5, n),
                         rng.integers(-1, n, n), rng.integers(0, 2, n))
    out.append(relay_update(sent, x.edges, n, want=rng.integers(0, 2, n)).pos_m)
    mask = rng.random((n, 2)) < 0.5
    beliefs, group = pre_exchange(7, np.arange(n), sent, rng.integers(0, 2, n), rng.random(n) < 0.3,
                                  Sensed(mask, rng.normal(size=(n, 2, dim)), rng.normal(size=(n, 2, dim))))
    out += [beliefs.pos_m, beliefs.stamp.astype(float), group.astype(float)]
    return out


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(1, 40), dim=st.sampled_from([2, 3]))
def test_compiled_kernels_give_the_interpreted_bits(seed, n, dim):
    x = _swarm(seed, n, dim)
    kernel.compile()
    compiled = _everything(x)
    with kernel.interpreted():
        assert not kernel.is_compiled()
        interp = _everything(x)
    assert kernel.is_compiled()
    for a, b in zip(compiled, interp):
        assert a.shape == b.shape
        np.testing.assert_array_equal(a, b)


def _numpy_law(x: LawInputs, name: str) -> np.ndarray:
    """The laws in the numpy formulation of agent/control/primitives.py (what the kernels replaced)."""
    prm = PRM.resolved
    e, n = x.edges, x.n_out
    z = x.q[e.j] - x.q[e.i]
    within = np.sqrt(np.einsum("ek,ek->e", z, z)) <= prm.r_m
    sn = sigma_norm(z, prm.eps)
    grad = phi_alpha(sn, prm.r_alpha, prm.d_alpha, prm.h_alpha, prm.a, prm.b)[:, None] * sigma_grad(z, prm.eps)
    cons = bump(sn / prm.r_alpha, prm.h_alpha)[:, None] * (x.p[e.j] - x.p[e.i])
    per_edge = prm.c1_alpha * grad + prm.c2_alpha * cons
    per_edge[~within] = 0.0

    def row_sum(values):
        return np.stack([np.bincount(e.i, weights=values[:, k], minlength=n) for k in range(values.shape[1])], axis=1)

    u = row_sum(per_edge)
    beta = np.zeros_like(x.q)
    for y, radius in zip(x.obstacle_centers, x.obstacle_radii):
        q_hat, p_hat = beta_agents(x.q, x.p, y, float(radius))
        zb = q_hat - x.q
        snb = sigma_norm(zb, prm.eps)
        rep = phi_beta(snb, prm.d_beta, prm.h_beta)[:, None] * sigma_grad(zb, prm.eps)
        term = prm.c1_beta * rep + prm.c2_beta * bump(snb / prm.d_beta, prm.h_beta)[:, None] * (p_hat - x.p)
        term[np.sqrt(np.einsum("ik,ik->i", zb, zb)) > prm.r_prime_m] = 0.0
        beta = beta + term

    def track(q, p, c1, c2):
        out = -c1 * (q - x.target_q) - c2 * (p - x.target_p)
        out[~x.target_known] = 0.0
        return out

    u = u + beta
    u = u + track(x.q, x.p, prm.c1_mt, prm.c2_mt)
    if name == "multi_com":
        w = within.astype(float)[:, None]
        count = 1.0 + np.bincount(e.i, weights=within.astype(float), minlength=n)
        q_c = (x.q + row_sum(x.q[e.j] * w)) / count[:, None]
        p_c = (x.p + row_sum(x.p[e.j] * w)) / count[:, None]
        u = u + track(q_c, p_c, prm.c1_mc, prm.c2_mc)
    if name == "single_com":
        q_bar, p_bar = x.global_com
        u = u + track(np.broadcast_to(q_bar, x.q.shape), np.broadcast_to(p_bar, x.p.shape), prm.c1_sc, prm.c2_sc)
    return u


@pytest.mark.parametrize("name", sorted(LAWS))
@pytest.mark.parametrize("dim", [2, 3])
def test_kernels_compute_the_numpy_formulation(name, dim):
    kernel.compile()
    for seed in range(8):
        x = _swarm(seed, 40, dim)
        got, want = LAWS[name](x, PRM), _numpy_law(x, name)
        if dim == 2:
            np.testing.assert_array_equal(got, want)
        else:
            np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13 * np.abs(want).max())


def _brute_force(q: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    z = q[None, :, :] - q[:, None, :]
    d2 = z[..., 0] * z[..., 0]
    for k in range(1, q.shape[1]):
        d2 = d2 + z[..., k] * z[..., k]
    hit = d2 <= r * r
    np.fill_diagonal(hit, False)
    i, j = np.nonzero(hit)  # row-major: sorted by (i, j)
    return i, j


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31), n=st.integers(0, 120), dim=st.sampled_from([2, 3]),
       side=st.floats(0.5, 300.0), r=st.floats(0.3, 40.0))
def test_cell_list_finds_exactly_the_brute_force_pairs_in_id_order(seed, n, dim, side, r):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-side, side, (n, dim))
    if n > 4:
        q[1] = q[0]          # coincident agents
        q[2, 0] = 1e9        # one far out (clipped cells)
    e = link_edges(q, r)
    i, j = _brute_force(q, r) if n else (np.zeros(0, int), np.zeros(0, int))
    np.testing.assert_array_equal(e.i, i)
    np.testing.assert_array_equal(e.j, j)
    assert e.i.dtype == e.j.dtype == np.intp


def test_cell_list_ignores_non_finite_agents():
    q = np.array([[0.0, 0.0], [np.nan, 0.0], [0.5, 0.0], [np.inf, 1.0]])
    e = link_edges(q, 1.0)
    assert e.i.tolist() == [0, 2] and e.j.tolist() == [2, 0]


def test_a_node_view_gets_the_batch_rows_bits_interpreted():
    """A node decides its row interpreted over [self, neighbours by id]; the batch engine all rows compiled."""
    kernel.compile()
    x = _swarm(5, 40, 2)
    batch = LAWS["multi_com"](x, PRM)
    bounds = np.searchsorted(x.edges.i, np.arange(41))
    with kernel.interpreted():
        for i in range(40):
            nbrs = x.edges.j[bounds[i]:bounds[i + 1]]
            rows = np.concatenate([[i], nbrs])
            view = LawInputs(q=x.q[rows], p=x.p[rows], edges=Edges.star(len(nbrs)), n_out=1,
                             target_q=x.target_q[i:i + 1], target_p=x.target_p[i:i + 1],
                             target_known=x.target_known[i:i + 1], obstacle_centers=x.obstacle_centers,
                             obstacle_radii=x.obstacle_radii)
            assert np.array_equal(LAWS["multi_com"](view, PRM)[0], batch[i])
