"""World physics: double integrator (2.18), target trajectories, initial state, 3-D runs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from world.engines.batch import run_batch
from world.sim.sensors import target_truth
from world.sim.physics import TargetPath, agent_rng, initial_state, integrate, obstacle_arrays
from world.scenario import Target, load_scenario

# --- integrate -------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_integrate_is_exact_for_constant_input(dim):
    rng = np.random.default_rng(dim)
    q0, p0, u = rng.normal(size=(5, dim)), rng.normal(size=(5, dim)), rng.normal(scale=10, size=(5, dim))
    dt, steps = 0.002, 5000
    q, p = q0, p0
    for _ in range(steps):
        q, p = integrate(q, p, u, dt)
    t = steps * dt
    np.testing.assert_allclose(p, p0 + u * t, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(q, q0 + p0 * t + 0.5 * u * t * t, rtol=1e-9, atol=1e-8)


def test_integrate_single_step_closed_form():
    q, p = integrate(np.array([[1.0, 2.0]]), np.array([[3.0, -1.0]]), np.array([[2.0, 4.0]]), 0.5)
    np.testing.assert_allclose(q, [[1.0 + 1.5 + 0.25, 2.0 - 0.5 + 0.5]])
    np.testing.assert_allclose(p, [[4.0, 1.0]])


# --- targets ---------------------------------------------------------------------------------

DT = 1e-4


def _path(dim: int = 2, **spec) -> TargetPath:
    return TargetPath(Target(**spec), dim, DT)


def _check_velocity(tp: TargetPath, t: float, expected, tol: float) -> None:
    np.testing.assert_allclose(tp.velocity(t), expected, atol=tol)


@pytest.mark.parametrize("t", [0.0, 0.7, 3.3, 8.5])
def test_sine_target(t):
    tp = _path(kind="sine", offset_m=[50.0, 295.0], velocity_mps=[35.0, 0.0], amplitude_m=[0.0, -35.0],
               omega_rps=1.3, phase_rad=0.4)
    np.testing.assert_allclose(tp.position(t), [50.0 + 35.0 * t, 295.0 - 35.0 * math.sin(1.3 * t + 0.4)])
    # backward difference: error ~ |amplitude| omega^2 dt / 2
    _check_velocity(tp, t, [35.0, -35.0 * 1.3 * math.cos(1.3 * t + 0.4)], 35.0 * 1.3**2 * DT)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("t", [0.0, 1.1, 4.0])
def test_circle_target(dim, t):
    center = [10.0, -5.0, 7.0][:dim]
    tp = _path(dim, kind="circle", center_m=center, radius_m=20.0, omega_rps=0.5, phase_rad=0.2)
    ang = 0.5 * t + 0.2
    expected = [10.0 - 20.0 * math.cos(ang), -5.0 + 20.0 * math.sin(ang), 7.0][:dim]
    np.testing.assert_allclose(tp.position(t), expected)
    assert np.linalg.norm(tp.position(t)[:2] - center[:2]) == pytest.approx(20.0)
    vel = [20.0 * 0.5 * math.sin(ang), 20.0 * 0.5 * math.cos(ang), 0.0][:dim]
    _check_velocity(tp, t, vel, 20.0 * 0.25 * DT)


def test_circle_target_in_3d_with_a_planar_centre_stays_at_z_zero():
    tp = _path(3, kind="circle", center_m=[0.0, 0.0], radius_m=5.0)
    assert tp.position(1.0).shape == (3,) and tp.position(1.0)[2] == 0.0


@pytest.mark.parametrize("dim", [2, 3])
def test_line_and_static_targets(dim):
    start, vel = np.array([1.0, 2.0, 3.0][:dim]), np.array([4.0, -5.0, 0.5][:dim])
    line = _path(dim, kind="line", start_m=start.tolist(), velocity_mps=vel.tolist())
    static = _path(dim, kind="static", pos_m=start.tolist())
    for t in (0.0, 2.5, 10.0):
        np.testing.assert_allclose(line.position(t), start + vel * t)
        _check_velocity(line, t, vel, 1e-9 / DT)
        np.testing.assert_array_equal(static.position(t), start)
        np.testing.assert_array_equal(static.velocity(t), np.zeros(dim))


def test_path_target_interpolates_and_holds_at_both_ends():
    tp = _path(kind="path", waypoints_m=[[0.0, 0.0], [10.0, 0.0], [10.0, 20.0]], times_s=[1.0, 2.0, 4.0])
    np.testing.assert_allclose(tp.position(0.0), [0.0, 0.0])
    np.testing.assert_allclose(tp.position(1.5), [5.0, 0.0])
    np.testing.assert_allclose(tp.position(3.0), [10.0, 10.0])
    np.testing.assert_allclose(tp.position(9.0), [10.0, 20.0])
    _check_velocity(tp, 0.5, [0.0, 0.0], 1e-9)
    _check_velocity(tp, 1.5, [10.0, 0.0], 1e-6)
    _check_velocity(tp, 3.0, [0.0, 10.0], 1e-6)
    _check_velocity(tp, 6.0, [0.0, 0.0], 1e-9)


def test_target_appears_and_disappears():
    tp = _path(kind="static", pos_m=[1.0, 1.0], appear_s=1.0, disappear_s=3.0)
    assert [tp.active(t) for t in (0.0, 0.999, 1.0, 2.0, 2.999, 3.0, 10.0)] == [False, False, True, True, True, False, False]
    always = _path(kind="static", pos_m=[1.0, 1.0])
    assert always.active(0.0) and always.active(1e9)
    truth = target_truth([tp, always], 0.5)
    assert truth[0] is None and truth[1] is not None
    q, p = target_truth([tp, always], 2.0)[0]
    np.testing.assert_array_equal(q, [1.0, 1.0])
    np.testing.assert_array_equal(p, [0.0, 0.0])


# --- initial state and randomness ------------------------------------------------------------


def test_initial_state_reproducible_from_seed():
    a = initial_state(load_scenario("ch2_sine", ["swarm.init_speed_mps=2.0"]))
    b = initial_state(load_scenario("ch2_sine", ["swarm.init_speed_mps=2.0"]))
    c = initial_state(load_scenario("ch2_sine", ["swarm.init_speed_mps=2.0"], seed=2))
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])


def test_initial_state_box_and_speed():
    box = ['swarm.init="uniform_box"', "swarm.box_min_m=[0.0, 0.0]", "swarm.box_max_m=[90.0, 90.0]"]
    sc = load_scenario("ch2_sine", [*box, "swarm.init_speed_mps=2.0"])
    q, p = initial_state(sc)
    assert q.shape == (sc.swarm.n, 2) and p.shape == q.shape
    assert np.all(q >= 0.0) and np.all(q <= 90.0)
    assert np.all(np.abs(p) <= 2.0) and np.any(p != 0.0)
    _, p_rest = initial_state(load_scenario("ch2_sine", [*box, "swarm.init_speed_mps=0.0"]))
    assert np.all(p_rest == 0.0)


def test_initial_grid():
    sc = load_scenario("ch2_sine", ["swarm.n=9", 'swarm.init="grid"', "swarm.box_max_m=[20.0, 20.0]"])
    q, _ = initial_state(sc)
    assert sorted(set(q[:, 0].tolist())) == [0.0, 10.0, 20.0]
    assert len({tuple(r) for r in q.tolist()}) == 9


def test_agent_rng_streams_are_independent_and_reproducible():
    a = agent_rng(1, 3).random(4)
    np.testing.assert_array_equal(a, agent_rng(1, 3).random(4))
    assert not np.array_equal(a, agent_rng(1, 4).random(4))
    assert not np.array_equal(a, agent_rng(2, 3).random(4))
    assert not np.array_equal(a, agent_rng(1, 3, "loss").random(4))


# --- a 3-D run -------------------------------------------------------------------------------

_3D = [
    "sim.dim=3", "swarm.n=20", "sim.steps=1000",
    "swarm.box_min_m=[0.0, 0.0, 0.0]", "swarm.box_max_m=[20.0, 20.0, 20.0]",
    # the target sits at the centre of a sphere: the tracking terms pull everyone into it
    'targets.0.kind="static"', "targets.0.pos_m=[40.0, 10.0, 10.0]",
    "targets.0.offset_m=[0.0, 0.0, 0.0]", "targets.0.velocity_mps=[0.0, 0.0, 0.0]", "targets.0.amplitude_m=[0.0, 0.0, 0.0]",
    "obstacles.0.center_m=[40.0, 10.0, 10.0]", "obstacles.0.radius_m=6.0",
    "obstacles.1.center_m=[40.0, 60.0, 10.0]",
    # pinned so that edits of the shipped file's gains cannot change what is tested
    "control.d_m=7.5", "control.k=1.2", "control.r_prime_ratio=0.6", "control.c1_alpha=1500.0",
    "control.c1_beta=10000.0", "control.c1_mt=3.0", "control.c1_sc=3.0", "control.c1_mc=3.0",
]


@pytest.mark.parametrize("law", ["multi_com", "single_com"])
def test_3d_run_stays_finite_and_out_of_the_sphere(law):
    sc = load_scenario("ch2_sine", [*_3D, f"control.law={law}"])
    res = run_batch(sc)
    assert res.final_q.shape == (20, 3)
    assert np.isfinite(res.final_q).all() and np.isfinite(res.final_p).all()
    s = res.recorder.summary()
    centers, radii = obstacle_arrays(sc)
    clear = np.linalg.norm(np.stack(res.positions)[:, :, None, :] - centers, axis=3) - radii
    assert clear.min() > 0.0
    assert s["min_obstacle_clearance"] == pytest.approx(clear.min())
    assert clear.min() < sc.control.r_prime_ratio * sc.r_m  # they did come within the beta range
    assert s["collisions"] == 0
    assert s["com_error_final"] < 10.0  # gathered around the sphere holding the target


def test_3d_run_without_beta_gains_enters_the_sphere():
    """Contrast: the clearance above is the beta term's doing, not the geometry's."""
    sc = load_scenario("ch2_sine", [*_3D, "control.c1_beta=0.0", "control.c2_beta=0.0"])
    assert run_batch(sc).recorder.summary()["min_obstacle_clearance"] < 0.0
