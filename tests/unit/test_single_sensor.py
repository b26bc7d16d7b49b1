"""C2.1: the single-sensor potential-field tracker (Section 2.1, (2.6)-(2.11), (2.16)).

What the dissertation claims: "after 33 iterations the mobile sensor tracks a moving target
very well with very small error". It gives no time step. What holds here (numbers measured
with the batch engine, recorded in world/scenarios/ch2_single_sensor.toml):

* with the speed cap ||p_mt^max|| = ||[55, 55]|| = 77.8 m/s and the target's real speed
  70 m/s, the sensor needs a *physical* time of ~4 s to catch up (error < 10 m for good
  from t = 3.93 / 4.00 / 4.10 s at dt = 0.002 / 0.05 / 0.1 s): iteration 41 of 50 at the
  shipped dt = 0.1 s; "33 iterations" matches only dt ~ 0.12 s. After catch-up the error
  stays small (<= 7.0 m at dt = 0.1 s, the discretisation floor of lambda1 dt = 0.9);
* while the cap does not bind the error decays like (2.16), ||q_rt|| ~ exp(-lambda1 t);
* the "literal" reading (|p_mt| = |[3, 3]|) leaves a steady lag (|p_mt| - 3 sqrt 2) / lambda1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.control.potential_field import potential_field_velocity
from world.engines.batch import run_batch
from world.sim.physics import TargetPath
from world.scenario import load_scenario

LAMBDA1 = 9.0
P_MAX = math.hypot(55.0, 55.0)


def _error(overrides: list[str] = (), q0: np.ndarray | None = None, p0: np.ndarray | None = None):
    sc = load_scenario("ch2_single_sensor", ["sim.record_every=1", *overrides])
    res = run_batch(sc, q0=q0, p0=p0)
    rows = res.recorder.rows
    return np.array([r["t"] for r in rows]), np.array([r["com_error"] for r in rows]), sc


def _dt_overrides(dt: float) -> list[str]:
    return [f"sim.dt_s={dt}", f"sim.steps={round(5.0 / dt)}"]


def _settle_time(t: np.ndarray, e: np.ndarray, bound: float) -> float:
    """First time after which the error stays below ``bound``."""
    bad = np.flatnonzero(e >= bound)
    return float(t[bad[-1] + 1]) if len(bad) and bad[-1] + 1 < len(t) else (0.0 if not len(bad) else math.inf)


# --- the law itself -----------------------------------------------------------------------

finite = st.floats(-200.0, 200.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(qx=finite, qy=finite, heading=st.floats(-math.pi, math.pi), speed=st.floats(0.1, 77.0))
def test_on_target_with_matched_velocity_commands_the_target_velocity(qx, qy, heading, speed):
    """q_rt = 0: p_r = p_mt for every heading (also the left half-plane, where (2.10)'s
    principal arcsin alone would mirror the velocity). Assumption 2: ||p_mt|| <= ||p_mt^max||."""
    q = np.array([[qx, qy]])
    p_mt = speed * np.array([[math.cos(heading), math.sin(heading)]])
    p_r = potential_field_velocity(q, q.copy(), p_mt, LAMBDA1, P_MAX)
    np.testing.assert_allclose(p_r, p_mt, atol=1e-9 * (1 + speed))


@settings(max_examples=300, deadline=None)
@given(dx=finite, dy=finite, heading=st.floats(-math.pi, math.pi), speed=st.floats(0.0, 100.0))
def test_uncapped_output_is_2_6_and_satisfies_2_7(dx, dy, heading, speed):
    q_r = np.array([[3.0, -4.0]])
    q_rt = np.array([[dx, dy]])
    p_mt = speed * np.array([[math.cos(heading), math.sin(heading)]])
    p_r = potential_field_velocity(q_r, q_r + q_rt, p_mt, LAMBDA1, None)
    np.testing.assert_allclose(p_r, p_mt + LAMBDA1 * q_rt, atol=1e-7 * (1 + speed + LAMBDA1 * math.hypot(dx, dy)))
    dist = math.hypot(dx, dy)
    if dist > 1e-6:
        perp = np.array([-dy, dx]) / dist  # unit normal to q_rt
        assert p_r[0] @ perp == pytest.approx(p_mt[0] @ perp, abs=1e-7 * (1 + speed + LAMBDA1 * dist))  # (2.7)


@settings(max_examples=200, deadline=None)
@given(dx=finite, dy=finite, heading=st.floats(-math.pi, math.pi), speed=st.floats(0.0, 70.0))
def test_capped_speed_is_2_9_and_keeps_2_7(dx, dy, heading, speed):
    q_rt = np.array([[dx, dy]])
    p_mt = speed * np.array([[math.cos(heading), math.sin(heading)]])
    p_r = potential_field_velocity(np.zeros((1, 2)), q_rt, p_mt, LAMBDA1, P_MAX)
    want = min(P_MAX, float(np.linalg.norm(p_mt + LAMBDA1 * q_rt)))  # (2.8)-(2.9)
    assert float(np.linalg.norm(p_r)) == pytest.approx(want, rel=1e-9, abs=1e-9)
    dist = math.hypot(dx, dy)
    if dist > 1e-6:  # |perp(p_mt)| <= 70 < P_MAX, so (2.10) is always solvable
        perp = np.array([-dy, dx]) / dist
        assert p_r[0] @ perp == pytest.approx(p_mt[0] @ perp, abs=1e-6 * (1 + speed))


def test_literal_mode_uses_printed_speed_with_true_heading():
    p_mt = np.array([[0.0, 70.0]])
    p_r = potential_field_velocity(np.zeros((1, 2)), np.zeros((1, 2)), p_mt, LAMBDA1, P_MAX,
                                   target_speed=np.array([math.hypot(3.0, 3.0)]))
    np.testing.assert_allclose(p_r, [[0.0, math.hypot(3.0, 3.0)]], atol=1e-12)


# --- the closed loop ----------------------------------------------------------------------


def test_sensor_started_on_the_target_stays_on_it():
    for dt, bound in ((0.002, 0.05), (0.1, 2.0)):  # measured 0.023 m / 1.52 m: the discretisation floor
        sc = load_scenario("ch2_single_sensor", _dt_overrides(dt))
        path = TargetPath(sc.targets[0], 2, dt)
        _, e, _ = _error(_dt_overrides(dt), q0=path.position(0.0)[None], p0=path.velocity(0.0)[None])
        assert e.max() < bound, (dt, e.max())


def test_uncapped_error_decays_as_2_16():
    """Without the cap: ||q_rt|| ~ ||q_rt(0)|| exp(-lambda1 t) (V_a ~ exp(-2 lambda1 t))."""
    t, e, _ = _error([*_dt_overrides(0.002), "control.p_max_mps=1e9"])
    window = (t > 0.05) & (t < 0.4)
    rate = -np.polyfit(t[window], np.log(e[window]), 1)[0]
    assert rate == pytest.approx(LAMBDA1, rel=0.05)  # measured 9.16
    assert e[np.searchsorted(t, 0.5)] < 2.0  # 161 m -> 1.68 m (161 exp(-4.5) = 1.79)


def test_start_near_target_decays_as_2_16_with_the_cap():
    """3.5 m off the target, across its heading: |p_mt + lambda1 q_rt| < p_max, the cap never binds."""
    dt = 0.002
    sc = load_scenario("ch2_single_sensor", _dt_overrides(dt))
    path = TargetPath(sc.targets[0], 2, dt)
    q0 = path.position(0.0)[None] + np.array([[3.5, 0.0]])  # target heading at t = 0 is +y
    t, e, _ = _error(_dt_overrides(dt), q0=q0, p0=path.velocity(0.0)[None])
    early = t <= 0.6
    np.testing.assert_allclose(e[early], 3.5 * np.exp(-LAMBDA1 * t[early]), atol=0.06)


@pytest.mark.parametrize(("dt", "measured"), [(0.002, 3.93), (0.05, 4.00), (0.1, 4.10)])
def test_capped_catch_up_is_a_physical_time_of_about_4_s(dt, measured):
    t, e, _ = _error(_dt_overrides(dt))
    assert _settle_time(t, e, 10.0) == pytest.approx(measured, abs=0.1)


def test_shipped_scenario_catches_up_at_iteration_41_and_stays_close():
    t, e, sc = _error()
    assert sc.sim.dt_s == 0.1 and sc.sim.steps == 50
    assert e[33] > 50.0  # 97.8 m: "small after 33 iterations" does not hold at dt = 0.1 s
    assert e[40] > 10.0 and e[41] < 5.0  # 17.3 m -> 3.2 m
    assert e[41:].max() < 8.0  # measured 7.0 m (iteration 43), then decaying
    assert e[-1] < 5.0  # 4.6 m at iteration 50


def test_dt_0_12_puts_the_catch_up_near_iteration_33():
    """The only reading of "33 iterations" consistent with the ~4 s catch-up: dt ~ 0.12 s."""
    t, e, _ = _error(["sim.dt_s=0.12", "sim.steps=42"])
    assert e[35:].max() < 10.0  # 4.8 m at iteration 35, then <= 9.5 m
    assert e[33] > 20.0


def test_literal_speed_leaves_a_steady_lag():
    """|p_mt| = |[3, 3]| under-estimates the 70 m/s target: lag (70 - 3 sqrt 2) / lambda1 = 7.31 m."""
    t, e, _ = _error([*_dt_overrides(0.002), "control.p_max_mps=1e9", 'control.target_speed_mode="literal"'])
    lag = (70.0 - math.hypot(3.0, 3.0)) / LAMBDA1
    assert e[t > 1.0] == pytest.approx(np.full((t > 1.0).sum(), lag), abs=0.1)  # measured 7.26-7.28 m
    _, e_capped, _ = _error(['control.target_speed_mode="literal"'])
    assert e_capped.min() > 10.0  # with the cap it never gets within 10 m in 5 s (17.2 m at the end)
