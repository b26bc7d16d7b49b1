"""Flocking primitives of Chapter 2 (2.24)-(2.35): sigma-norm, bump, action functions, beta-agents."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from agent.control.primitives import (
    beta_agents,
    bump,
    phi,
    phi_alpha,
    phi_beta,
    sigma_grad,
    sigma_norm,
    sigma_norm_scalar,
)

gain = st.floats(0.01, 100.0, allow_nan=False, allow_infinity=False)
h_param = st.floats(0.01, 0.99)
eps_param = st.floats(0.01, 1.0)
coord = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


def vectors(dim: int):
    return arrays(np.float64, (dim,), elements=coord)


# --- phi and phi_alpha (2.25)-(2.26) ------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(a=gain, ratio=st.floats(1.0, 50.0))
def test_phi_vanishes_at_zero_for_a_le_b(a, ratio):
    """c = |a - b| / sqrt(4ab) makes phi(0) = 0 whenever 0 < a <= b (Olfati-Saber's condition)."""
    b = a * ratio
    assert phi(np.array([0.0]), a, b)[0] == pytest.approx(0.0, abs=1e-12 * (a + b))


@settings(max_examples=200, deadline=None)
@given(d=st.floats(0.5, 20.0), k=st.floats(1.05, 3.0), eps=eps_param, h=h_param, a=gain, ratio=st.floats(1.0, 10.0))
def test_phi_alpha_zero_at_lattice_distance_and_beyond_range(d, k, eps, h, a, ratio):
    b = a * ratio
    r_alpha, d_alpha = sigma_norm_scalar(k * d, eps), sigma_norm_scalar(d, eps)
    assert phi_alpha(np.array([d_alpha]), r_alpha, d_alpha, h, a, b)[0] == pytest.approx(0.0, abs=1e-12 * (a + b))
    beyond = r_alpha * np.array([1.0, 1.0 + 1e-9, 1.5, 10.0])
    assert np.all(phi_alpha(beyond, r_alpha, d_alpha, h, a, b) == 0.0)


def test_phi_alpha_attracts_beyond_and_repels_inside_the_lattice_distance():
    r_alpha, d_alpha = sigma_norm_scalar(9.0, 0.1), sigma_norm_scalar(7.5, 0.1)
    z = np.linspace(0.0, r_alpha, 401)
    f = phi_alpha(z, r_alpha, d_alpha, 0.2, 5.0, 5.0)
    assert np.all(f[z < d_alpha * 0.999] < 0.0)
    assert np.all(f[(z > d_alpha * 1.001) & (z < r_alpha * 0.999)] > 0.0)


# --- bump (2.27) -----------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(h=h_param)
def test_bump_shape(h):
    inside = np.linspace(0.0, h, 50, endpoint=False)
    assert np.all(bump(inside, h) == 1.0)
    assert np.all(bump(np.array([1.0 + 1e-12, 1.5, 10.0]), h) == 0.0)
    assert np.all(bump(np.array([-1e-12, -1.0]), h) == 0.0)
    # continuity at h and at 1 (left and right limits agree with the value)
    t = 1e-9
    assert bump(np.array([h - t, h, h + t]), h) == pytest.approx([1.0, 1.0, 1.0], abs=1e-6)
    assert bump(np.array([1.0 - t, 1.0, 1.0 + t]), h) == pytest.approx([0.0, 0.0, 0.0], abs=1e-6)
    # monotone non-increasing on [0, 1]
    z = np.linspace(0.0, 1.0, 2001)
    assert np.all(np.diff(bump(z, h)) <= 0.0)


# --- sigma-norm (2.24) and its gradient (2.28) -----------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("eps", [0.01, 0.1, 1.0])
def test_sigma_norm_is_differentiable_at_zero(dim, eps):
    """Unlike ||z||, the one-sided slopes at 0 vanish along every direction: the gradient is 0."""
    rng = np.random.default_rng(dim)
    zero = np.zeros(dim)
    assert sigma_norm(zero, eps) == 0.0
    assert np.all(sigma_grad(zero, eps) == 0.0)
    for _ in range(10):
        e = rng.normal(size=dim)
        e /= np.linalg.norm(e)
        for t in (1e-4, 1e-6):
            right = (sigma_norm(t * e, eps) - sigma_norm(zero, eps)) / t
            left = (sigma_norm(zero, eps) - sigma_norm(-t * e, eps)) / t
            assert abs(right) < 10 * t and abs(left) < 10 * t
            # the Euclidean norm, for contrast, has slope 1 from the right and -1 from the left
            assert np.linalg.norm(t * e) / t == pytest.approx(1.0)


@settings(max_examples=200, deadline=None)
@given(z=st.one_of(vectors(2), vectors(3)), eps=eps_param)
def test_sigma_grad_is_the_gradient_of_sigma_norm(z, eps):
    h = 1e-6
    num = np.array(
        [(sigma_norm(z + h * e, eps) - sigma_norm(z - h * e, eps)) / (2 * h) for e in np.eye(len(z))]
    )
    np.testing.assert_allclose(sigma_grad(z, eps), num, rtol=1e-5, atol=1e-6)


def test_sigma_norm_is_vectorised_over_a_batch_axis():
    z = np.array([[3.0, 4.0], [0.0, 0.0], [1.0, 0.0]])
    eps = 0.1
    expected = (np.sqrt(1.0 + eps * np.array([25.0, 0.0, 1.0])) - 1.0) / eps
    np.testing.assert_allclose(sigma_norm(z, eps), expected)
    assert sigma_norm_scalar(5.0, eps) == pytest.approx(expected[0])


# --- beta-agents (2.35) and phi_beta (2.34) --------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(dim=st.sampled_from([2, 3]), data=st.data(), radius=st.floats(0.1, 30.0))
def test_beta_agent_lies_on_boundary_with_tangential_velocity(dim, data, radius):
    y = data.draw(vectors(dim), label="center")
    q = data.draw(vectors(dim), label="q")
    p = data.draw(vectors(dim), label="p")
    dist = np.linalg.norm(q - y)
    assume(dist > radius * (1.0 + 1e-6))
    q_hat, p_hat = beta_agents(q[None], p[None], y, radius)
    assert np.linalg.norm(q_hat[0] - y) == pytest.approx(radius, rel=1e-9)
    # q_hat is the closest boundary point: on the segment from y to q
    np.testing.assert_allclose(q_hat[0], y + (q - y) * (radius / dist), rtol=1e-9, atol=1e-9)
    # p_hat is tangential: orthogonal to q - y (relative to the magnitudes involved)
    assert abs(np.dot(p_hat[0], q - y)) <= 1e-9 * (1.0 + np.linalg.norm(p) * dist)
    assert np.linalg.norm(p_hat[0]) <= np.linalg.norm(p) * (radius / dist) * (1 + 1e-12) + 1e-12


def test_beta_agents_vectorised_rows_match_single_rows():
    rng = np.random.default_rng(0)
    q = rng.uniform(20, 40, (7, 3))
    p = rng.normal(size=(7, 3))
    y, radius = np.array([0.0, 1.0, -2.0]), 5.0
    q_hat, p_hat = beta_agents(q, p, y, radius)
    for i in range(7):
        qi, pi = beta_agents(q[i : i + 1], p[i : i + 1], y, radius)
        np.testing.assert_array_equal(q_hat[i], qi[0])
        np.testing.assert_array_equal(p_hat[i], pi[0])


@settings(max_examples=200, deadline=None)
@given(z=st.floats(0.0, 1e4), d_beta=st.floats(0.05, 50.0), h=h_param)
def test_phi_beta_is_pure_repulsion(z, d_beta, h):
    assert phi_beta(np.array([z]), d_beta, h)[0] <= 0.0


def test_phi_beta_vanishes_beyond_d_beta_and_is_strictly_negative_inside():
    d_beta = sigma_norm_scalar(0.6 * 9.0, 0.1)
    z = np.linspace(0.0, 2.0 * d_beta, 401)
    f = phi_beta(z, d_beta, 0.9)
    assert np.all(f[z >= d_beta] == 0.0)
    assert np.all(f[z < d_beta * 0.999] < 0.0)
