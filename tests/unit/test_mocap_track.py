"""The mocap bridge's pure part: frame transform, filtered finite-difference velocity,
refusals, dropout statistics, one tick for all bodies; its config; the NatNet encoder."""

from __future__ import annotations

import math
import struct

import msgspec
import numpy as np
import pytest

from agent.core.clock import wall_tick
from bridges.mocap_config import ConfigError, FrameConfig, MocapConfig, load_mocap_config, parse_map
from bridges.mocap_track import FrameTransform, MocapCore
from world.emulators.natnet import NAT_FRAMEOFDATA, NAT_SERVERINFO, frame_of_data, server_info

T0 = 1_800_000_000.0  # a wall time [Unix s]


def _cfg(**kw) -> MocapConfig:
    base = dict(type="mock", map={"a": 0, "b": 1}, dt_s=0.02)
    base.update(kw)
    return msgspec.convert(base, MocapConfig)


def _body(name, x, y=0.0, z=0.0, q=(1.0, 0.0, 0.0, 0.0)):
    return (name, x, y, z, *q)


def test_frame_transform_up_axis_origin_and_yaw():
    assert np.allclose(FrameTransform.of(FrameConfig()).apply([1, 2, 3]), [1, 2, 3])
    y_up = FrameTransform.of(FrameConfig(up="y"))
    assert np.allclose(y_up.apply([1.0, 3.0, 2.0]), [1.0, -2.0, 3.0])  # Motive: height on y
    yawed = FrameTransform.of(FrameConfig(origin_m=[1.0, 1.0, 0.0], yaw_deg=90.0))
    assert np.allclose(yawed.apply([1.0, 2.0, 0.5]), [1.0, 0.0, 0.5])  # mocap +y is swarm +x
    assert np.allclose(yawed.matrix @ yawed.matrix.T, np.eye(3))


def test_velocity_is_a_filtered_finite_difference_and_tracks_a_ramp_through_noise():
    core = MocapCore(_cfg(velocity={"tau_s": 0.05}))
    rng = np.random.default_rng(3)
    v_true = np.array([0.8, -0.3])
    last = None
    for k in range(300):  # 100 Hz with 2 ms receive jitter and 1 mm position noise
        t = T0 + 0.01 * k + rng.uniform(0, 0.002)
        p = v_true * (t - T0) + rng.normal(0, 0.001, 2)
        out = core.frame(t, [_body("a", *p), _body("b", 0.0)])
        last = next((o for o in out if o.id == 0), last)
    assert np.allclose(last.vel_mps, v_true, atol=0.1)
    assert np.allclose(core.tracks["b"].vel_mps, 0.0)


def test_first_difference_seeds_the_filter_so_there_is_no_lag_from_zero():
    core = MocapCore(_cfg(velocity={"tau_s": 10.0}))
    core.frame(T0, [_body("a", 0.0)])
    core.frame(T0 + 0.02, [_body("a", 0.02)])
    assert np.allclose(core.tracks["a"].vel_mps[:2], [1.0, 0.0])


def test_one_tick_for_all_bodies_at_most_one_obs_per_tick():
    core = MocapCore(_cfg(dt_s=0.02))
    ticks = []
    for k in range(20):  # 200 Hz frames, 50 Hz ticks
        out = core.frame(T0 + 0.005 * k + 1e-4, [_body("a", 0.0), _body("b", 1.0)])
        if out:
            assert {o.id for o in out} == {0, 1} and len({o.tick for o in out}) == 1
            ticks.append(out[0].tick)
            assert out[0].tick == wall_tick(0.02, out[0].t_s)
    assert ticks == sorted(set(ticks)) and len(ticks) == 5
    assert core.stats.frames_same_tick == 15


def test_bad_samples_are_refused_and_counted_never_raised():
    core = MocapCore(_cfg(limits={"max_speed_mps": 5.0, "relock_after": 3}))
    core.frame(T0, [_body("a", 0.0), _body("b", 0.0)])
    bad = [_body("a", math.nan), _body("b", 0.0, q=(2.0, 0.0, 0.0, 0.0))]
    core.frame(T0 + 0.01, bad)
    core.frame(T0 + 0.02, [("a", "x", None, 1.0, 1, 0, 0, 0), ("b",)])
    assert core.tracks["a"].refused == {"nonfinite": 2}
    assert core.tracks["b"].refused == {"bad_rotation": 1, "nonfinite": 1}
    # a mislabel: 10 m away in 10 ms is refused ... until it persists (re-identified)
    for k in range(3):
        core.frame(T0 + 0.03 + 0.01 * k, [_body("a", 10.0), _body("b", 0.0)])
    assert core.tracks["a"].refused["jump"] == 2 and core.tracks["a"].relocks == 1
    assert core.tracks["a"].pos_m[0] == 10.0
    assert core.frame(math.inf, []) == []


def test_dropouts_gaps_and_lost_bodies_get_no_obs():
    core = MocapCore(_cfg(limits={"max_age_s": 0.05}))
    for k in range(10):
        core.frame(T0 + 0.02 * k, [_body("a", 0.0), _body("b", 0.0)])
    out = []
    for k in range(10, 20):  # b is occluded for 0.2 s
        out = core.frame(T0 + 0.02 * k, [_body("a", 0.0)])
    assert [o.id for o in out] == [0]
    core.frame(T0 + 0.02 * 20, [_body("a", 0.0), _body("b", 0.0)])
    b = core.tracks["b"]
    assert b.missing == 10 and b.longest_gap_s == pytest.approx(0.22)
    # frames the system missed: one interval of 3 periods = 2 frames missed
    core.frame(T0 + 0.02 * 23, [_body("a", 0.0), _body("b", 0.0)])
    s = core.summary()["frames"]
    assert s["frames_missed_est"] == 2 and s["rate_hz"] == pytest.approx(21 / 0.46, abs=0.01)


def test_target_body_reaches_agents_within_range_only():
    cfg = _cfg(targets=[{"body": "w", "index": 0, "range_m": 2.0}], obstacles=[{"center_m": [5.0, 1.5], "radius_m": 1.0}],
               obstacle_range_m=1.5)
    core = MocapCore(cfg)
    out = {o.id: o for o in core.frame(T0, [_body("a", 0.0), _body("b", 5.0), _body("w", 1.0)])}
    assert [t.target for t in out[0].targets] == [0] and out[1].targets == []
    assert out[0].obstacles == [] and len(out[1].obstacles) == 1


def test_config_is_strict_and_merges_the_command_line(tmp_path):
    path = tmp_path / "b.toml"
    path.write_text('type = "vicon"\nhost = "127.0.0.1"\n[map]\nr1 = 0\n[frame]\nyaw_deg = 30.0\n')
    cfg = load_mocap_config(path, ["dt_s=0.01"], {"map": {"r2": 1}, "targets": [{"body": "w", "index": 0}]})
    assert cfg.map == {"r1": 0, "r2": 1} and cfg.dt_s == 0.01 and cfg.frame.yaw_deg == 30.0 and cfg.targets[0].body == "w"
    with pytest.raises(ConfigError, match="frame.roll_deg: unknown key"):
        load_mocap_config(path, ["frame.roll_deg=3"])
    with pytest.raises(ConfigError, match="map.r1: agent id 5 outside 0..0"):
        load_mocap_config(path, ["n_agents=1"], {"map": {"r1": 5}})
    with pytest.raises(ConfigError, match="origin_m"):
        load_mocap_config(None, ["frame.origin_m=[1.0]"])
    assert parse_map(["a=1", " b =2"]) == {"a": 1, "b": 2}
    for bad in (["a"], ["a=-1"], ["=1"], ["a=1", "a=2"]):
        with pytest.raises(ConfigError):
            parse_map(bad)


def test_natnet_packets_have_the_layout_the_client_reads():
    info = server_info(5555)
    assert len(info) == 284 and struct.unpack_from("<H", info)[0] == NAT_SERVERINFO
    assert info[264:268] == bytes([4, 1, 0, 0]) and struct.unpack_from("<H", info, 276)[0] == 5555
    from world.emulators.natnet import BodyPose
    pkt = frame_of_data(7, [BodyPose(3, (1.0, 2.0, 3.0))], (3, 1))
    msg, nbytes, frame, n_sets, n_other, n_rb, rb_id = struct.unpack_from("<HHiiiii", pkt)
    assert (msg, nbytes, frame, n_sets, n_other, n_rb, rb_id) == (NAT_FRAMEOFDATA, len(pkt) - 4, 7, 0, 0, 1, 3)
    assert struct.unpack_from("<3f", pkt, 24) == (1.0, 2.0, 3.0)
