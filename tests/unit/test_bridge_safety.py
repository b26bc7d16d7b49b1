"""The MAVLink bridge's pure parts: the NED <-> world frame map, the command checks and the
acceleration limits, the strict bridge.toml."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from agent.config import ConfigError
from bridges.config import parse_bridge_config
from bridges.frames import Frame
from bridges.safety import Limits, check_cmd, limit_accel

finite = st.floats(-1e3, 1e3, allow_nan=False)


def test_default_frame_is_enu_about_the_origin():
    f = Frame((10.0, -5.0, -2.0), 90.0)
    # 1 m north, 2 m east, 3 m down of the origin -> x (east) 2, y (north) 1, z (up) -3
    assert np.allclose(f.pos_to_world([11.0, -3.0, 1.0]), [2.0, 1.0, -3.0])
    assert np.allclose(f.vec_to_world([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0])  # north is +y


def test_heading_zero_points_world_x_north():
    f = Frame((0.0, 0.0, 0.0), 0.0)
    assert np.allclose(f.vec_to_world([1.0, 0.0, 0.0]), [1.0, 0.0, 0.0])
    assert np.allclose(f.vec_to_world([0.0, 1.0, 0.0]), [0.0, -1.0, 0.0])  # east is -y: y is 90 deg CCW of x


@given(st.tuples(finite, finite, finite), st.tuples(finite, finite, finite), st.floats(-360, 360))
def test_frame_round_trips(p, origin, heading):
    f = Frame(origin, heading)
    assert np.allclose(f.pos_to_ned(f.pos_to_world(p)), p, atol=1e-6)
    assert np.allclose(np.linalg.norm(f.vec_to_world(p)), np.linalg.norm(p))


def _check(accel, **kw):
    args = dict(cmd_id=3, cmd_tick=100, own_id=3, dim=2, now_tick=101, last_tick=99, limits=Limits())
    args.update(kw)
    return check_cmd(accel, **args)


def test_commands_are_refused_by_reason():
    assert _check([0.1, 0.2]) is None
    assert _check([math.nan, 0.0]) == "nonfinite"
    assert _check([math.inf, 0.0]) == "nonfinite"
    assert _check([0.0]) == "wrong_dim"
    assert _check([0.0, 0.0], cmd_id=4) == "wrong_id"
    assert _check([0.0, 0.0], now_tick=106) == "stale"
    assert _check([0.0, 0.0], now_tick=105) is None
    assert _check([0.0, 0.0], last_tick=101) == "out_of_order"


def test_acceleration_is_clipped():
    a, acted = limit_accel(np.array([30.0, 40.0]), np.zeros(2), np.zeros(2), Limits(max_accel_mps2=5.0))
    assert np.allclose(a, [3.0, 4.0]) and acted == ["accel_limit"]


def test_at_the_speed_limit_the_push_along_the_velocity_becomes_a_brake():
    lim = Limits(max_speed_mps=5.0, max_accel_mps2=3.0)
    a, acted = limit_accel(np.array([2.0, 1.0]), np.zeros(2), np.array([6.0, 0.0]), lim)
    assert "speed_limit" in acted
    assert a[0] < 0 and a[1] == pytest.approx(1.0)  # sideways is still allowed


def test_geofence_brakes_before_the_wall_and_pushes_back_in():
    lim = Limits(max_accel_mps2=2.0, fence_min_m=(0.0, 0.0), fence_max_m=(10.0, 10.0))
    # 4 m/s towards x = 10 from x = 6.5: stopping takes 4 m, so brake now
    a, acted = limit_accel(np.array([1.0, 0.0]), np.array([6.5, 5.0]), np.array([4.0, 0.0]), lim)
    assert acted == ["geofence"] and a[0] == -2.0
    # far from the walls nothing changes
    a, acted = limit_accel(np.array([1.0, 0.0]), np.array([5.0, 5.0]), np.array([1.0, 0.0]), lim)
    assert acted == [] and np.allclose(a, [1.0, 0.0])
    # outside: pushed back in whatever is asked
    a, acted = limit_accel(np.array([0.0, -2.0]), np.array([5.0, -1.0]), np.array([0.0, 0.0]), lim)
    assert a[1] == 2.0


def test_bridge_config_is_strict_and_names_the_key():
    cfg = parse_bridge_config("[safety]\nfence_min_m = [0.0, 0.0]\nfence_max_m = [5.0, 5.0]\n")
    assert cfg.limits.fence_max_m == (5.0, 5.0)
    with pytest.raises(ConfigError, match="safety.speed: unknown key"):
        parse_bridge_config("[safety]\nspeed = 3.0\n")
    with pytest.raises(ConfigError, match="vehicle.setpoint"):
        parse_bridge_config("[vehicle]\nsetpoint = 'position'\n")
    with pytest.raises(ConfigError, match="fence_min_m"):
        parse_bridge_config("[safety]\nfence_min_m = [0.0, 0.0, 0.0]\nfence_max_m = [5.0, 5.0, 5.0]\n")
    with pytest.raises(ConfigError, match="max_speed_mps"):
        parse_bridge_config("[safety]\nmax_speed_mps = -1.0\n")
