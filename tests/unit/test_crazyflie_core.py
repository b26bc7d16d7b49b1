"""The pure parts of the Crazyflie bridge and the simulated Crazyflie's packet handling."""

from __future__ import annotations

import random
import struct

import numpy as np
import pytest

from agent.config import ConfigError
from bridges.crazyflie.cli import parse_vehicles
from bridges.crazyflie.config import parse_crazyflie_config
from bridges.crazyflie.core import CfFrame, Failsafe, FailsafeRules, SeparationMonitor, SetpointCore
from world.emulators.crazyflie import LOG_VARS, PARAMS, SimCrazyflie, header
from world.engines.vehicles import vehicle_options


def test_crazyflie_frame_round_trip_and_yaw():
    f = CfFrame((1.0, 2.0, 0.0), 90.0)
    # the Crazyflie's +x is the swarm's +y
    assert np.allclose(f.pos_to_world([1.0, 0.0, 0.5]), [1.0, 3.0, 0.5])
    assert np.allclose(f.pos_to_cf(f.pos_to_world([0.3, -0.7, 1.1])), [0.3, -0.7, 1.1])
    assert np.allclose(f.vec_to_cf([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0])


def test_crazyflie_setpoint_full_state_integrates_and_holds_height():
    core = SetpointCore("full_state", 2, 0.5, max_speed_mps=1.0)
    pos, vel = np.array([0.0, 0.0, 0.48]), np.zeros(3)
    sp = None
    for _ in range(10):
        sp = core.step(np.array([1.0, 0.0, 3.0]), pos, vel, 0.02)
    assert sp.kind == "full_state"
    assert sp.acc_mps2[0] == 1.0 and sp.acc_mps2[2] == 0.0  # feed-forward horizontal only in dim 2
    assert sp.vel_mps[0] == pytest.approx(0.2)
    assert sp.pos_m[2] == 0.5 and sp.vel_mps[2] == 0.0
    # the vehicle does not move: the reference stays within the lead bounds
    for _ in range(200):
        sp = core.step(np.array([2.0, 0.0, 0.0]), pos, vel, 0.02)
    assert sp.vel_mps[0] == pytest.approx(0.5) and sp.pos_m[0] == pytest.approx(0.25)


def test_crazyflie_setpoint_velocity_caps_speed():
    core = SetpointCore("velocity", 2, 0.5, max_speed_mps=0.4, max_lead_mps=10.0)
    sp = None
    for _ in range(100):
        sp = core.step(np.array([2.0, 2.0, 0.0]), np.array([0.0, 0.0, 0.3]), np.array([0.3, 0.3, 0.0]), 0.02)
    assert np.linalg.norm(sp.vel_mps[:2]) == pytest.approx(0.4)
    assert sp.vel_mps[2] == pytest.approx(2.0 * 0.2)


def test_crazyflie_failsafe_hover_then_land_and_resume():
    fs = Failsafe(FailsafeRules(cmd_timeout_s=0.3, hover_land_s=2.0, battery_land_v=3.4, position_timeout_s=0.3))
    ok = dict(agent_alive=True, pose_age_s=0.01, vbat_v=3.9)
    assert fs.decide(0.0, cmd_age_s=0.0, **ok) == ("fly", "")
    assert fs.decide(1.0, cmd_age_s=0.5, **ok) == ("hover", "cmd_timeout")
    assert fs.decide(1.5, cmd_age_s=0.0, **ok) == ("fly", "")  # fresh commands resume
    assert fs.decide(2.0, cmd_age_s=0.0, agent_alive=False, pose_age_s=0.0, vbat_v=3.9) == ("hover", "agent_gone")
    assert fs.decide(3.9, cmd_age_s=0.0, agent_alive=False, pose_age_s=0.0, vbat_v=3.9) == ("hover", "agent_gone")
    assert fs.decide(4.0, cmd_age_s=0.0, agent_alive=False, pose_age_s=0.0, vbat_v=3.9) == ("land", "agent_gone")
    assert fs.decide(5.0, cmd_age_s=0.0, **ok) == ("land", "agent_gone")  # latched
    fs2 = Failsafe(FailsafeRules())
    assert fs2.decide(0.0, cmd_age_s=0.0, agent_alive=True, pose_age_s=0.5, vbat_v=3.9) == ("hover", "position_lost")
    assert fs2.decide(0.1, cmd_age_s=0.0, agent_alive=True, pose_age_s=0.0, vbat_v=3.3) == ("land", "low_battery")


def test_crazyflie_separation_one_report_per_violation():
    mon = SeparationMonitor(0.3)
    far = {0: np.array([0.0, 0.0]), 1: np.array([1.0, 0.0]), 2: np.array([0.0, 1.0])}
    assert mon.check(far) == []
    near = {**far, 1: np.array([0.2, 0.0])}
    assert [(i, j) for i, j, _d in mon.check(near)] == [(0, 1)]
    assert mon.check(near) == []  # the same violation is not reported again
    mon.check({**far, 1: np.array([0.32, 0.0])})  # within the 10 % hysteresis: still one violation
    assert mon.check(near) == []
    mon.check(far)
    assert len(mon.check(near)) == 1 and mon.violations == 2
    assert mon.check(near, only=2) == []


def test_crazyflie_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="vehicle.setpoint"):
        parse_crazyflie_config('[vehicle]\nsetpoint = "rpyt"\n')
    with pytest.raises(ConfigError, match="vehicle.uri"):
        parse_crazyflie_config('[vehicle]\nuri = "http://x"\n')
    with pytest.raises(ConfigError, match="safety.fence_min_m"):
        parse_crazyflie_config('[safety]\nfence_min_m = [0.0, 0.0]\n')
    with pytest.raises(ConfigError, match="speling"):
        parse_crazyflie_config('[safety]\nspeling = 1\n')
    cfg = parse_crazyflie_config('[vehicle]\nuri = "radio://0/80/2M/E7E7E7E7E7"\nsetpoint = "velocity"\n')
    assert cfg.vehicle.setpoint == "velocity" and cfg.rules.battery_land_v == 3.4


def test_crazyflie_sim_answers_tocs_and_survives_fuzz():
    sim = SimCrazyflie()
    info = sim.handle(bytes([header(5, 0), 3]), 0.0)[0]
    assert info[1] == 3 and struct.unpack("<H", info[2:4])[0] == len(LOG_VARS)
    item = sim.handle(bytes([header(2, 0), 2, 1, 0]), 0.0)[0]
    assert item[5:].split(b"\0")[:2] == [PARAMS[1][0].encode(), PARAMS[1][1].encode()]
    rng = random.Random(7)
    before = sim.p.copy()
    for _ in range(20000):
        n = rng.randrange(0, 32)
        data = bytes(rng.randrange(256) for _ in range(n))
        out = sim.handle(data, 0.0)  # never raises
        assert all(1 <= len(o) <= 31 for o in out)
        sim.step(0.0, 0.001)
    assert sum(sim.bad.values()) > 1000
    assert np.isfinite(sim.p).all() and np.isfinite(sim.v).all()
    assert before.shape == sim.p.shape


def test_crazyflie_vehicles_engine_options_are_strict_with_per_kind_defaults():
    cf = vehicle_options(["vehicles.kind='crazyflie'", "vehicles.mocap_hz=50"])
    assert (cf.kind, cf.mocap_hz, cf.takeoff_alt_m, cf.max_speed_mps, cf.max_accel_mps2) == \
        ("crazyflie", 50.0, 0.5, 1.0, 2.0)
    mav = vehicle_options([])
    assert (mav.kind, mav.takeoff_alt_m, mav.max_speed_mps) == ("mavlink", 2.5, 5.0)
    with pytest.raises(ConfigError, match="vehicles.kind"):
        vehicle_options(["vehicles.kind='drone'"])
    with pytest.raises(ConfigError, match="vehicles.speling"):
        vehicle_options(["vehicles.speling=1"])


def test_crazyflie_cli_vehicle_list():
    assert parse_vehicles(["0=radio://0/80/2M/E7E7E7E700", " 7 = udp://127.0.0.1:19850"]) == \
        {0: "radio://0/80/2M/E7E7E7E700", 7: "udp://127.0.0.1:19850"}
    with pytest.raises(ValueError, match="ID=URI"):
        parse_vehicles(["radio://0/80/2M/E7E7E7E700"])
    with pytest.raises(ValueError, match="twice"):
        parse_vehicles(["1=usb://0", "1=usb://1"])
