"""`swarm-bridge mavlink` as a process against the simulated fleet (world/emulators/mavsim.py), through a
real Zenoh router on 127.0.0.1: the failsafe when the agent is killed, bad input of every kind
counted and survived, clear errors for a vehicle that cannot be flown, and a 10-vehicle Chapter 2
flight through the whole deployment path (`--engine vehicles`)."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from bridges.link import MASK_ACCEL, MASK_POSITION, MASK_VELOCITY
from tests.conftest import free_port, free_udp_port
from world.emulators.mavsim import Fleet
from world.net.router import Router

pytestmark = pytest.mark.integration

AGENT_TOML = """
n_agents = 1
dt_s = 0.02
clock = "realtime"
[control]
law = "multi_com"
c1_alpha = 20.0
"""


def _bridge(tmp: Path, port: int, ep: str, run: str, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "bridges.cli", "mavlink", "--id", "0", "--vehicle", f"udpin:127.0.0.1:{port}",
           "--connect", ep, "--run", run, "--log-level", "INFO",
           "--set", "safety.max_speed_mps=3.0", "--set", "vehicle.takeoff_alt_m=2.0", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=open(tmp / "bridge.log", "wb"), stdin=subprocess.DEVNULL)


class _Watch:
    """Bridge status messages seen by the test."""

    def __init__(self, tr: Transport, run: str) -> None:
        self.last: proto.BridgeStatus | None = None
        tr.subscribe(proto.bridge_status_key(run, 0), self._on)

    def _on(self, key: str, payload: bytes) -> None:
        self.last = proto.BRIDGE_STATUS_DECODER.decode(payload)

    @property
    def state(self) -> str:
        return self.last.state if self.last is not None else "silent"


async def _until(pred, timeout_s: float, what: str, proc: subprocess.Popen | None = None, log: Path | None = None):
    end = time.monotonic() + timeout_s
    while not pred():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"bridge exited ({proc.returncode}) while waiting for {what}:\n"
                                 f"{log.read_text()[-1500:] if log else ''}")
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}" + (f":\n{log.read_text()[-1500:]}" if log else ""))
        await asyncio.sleep(0.05)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


async def _failsafe(tmp: Path) -> None:
    from bridges.target import TargetPublisher
    from world.sim.physics import TargetPath
    from world.scenario import Target

    port, ep, run = free_udp_port(), f"tcp/127.0.0.1:{free_port()}", "fs"
    (tmp / "agent.toml").write_text(AGENT_TOML)
    with Router([ep]):
        async with Transport(make_config("client", [ep])) as tr, Fleet(np.zeros((1, 3)), gcs_port=port) as fleet:
            v = fleet.vehicles[0]
            watch = _Watch(tr, run)
            bridge = _bridge(tmp, port, ep, run)
            agent = subprocess.Popen([sys.executable, "-m", "agent.cli", "--id", "0", "--connect", ep, "--run", run,
                                      "--config", str(tmp / "agent.toml")], stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=open(tmp / "agent.log", "wb"))
            try:
                far = TargetPath(Target(kind="static", pos_m=[0.0, 40.0]), 2, 0.02)
                target = TargetPublisher(tr, run, [far], time.time(), 0.02)
                pub = asyncio.create_task(target.run())
                await _until(lambda: watch.state == "flying" and np.hypot(*v.v[:2]) > 1.5, 60.0,
                             "the vehicle flying towards the target", bridge, tmp / "bridge.log")
                assert v.setpoint[0] == MASK_ACCEL
                os.kill(agent.pid, signal.SIGKILL)
                killed = time.monotonic()
                agent.wait()
                await _until(lambda: any(t > killed and what == f"setpoint {MASK_VELOCITY}" for t, what in v.events),
                             10.0, "a brake setpoint", bridge, tmp / "bridge.log")
                brake = min(t for t, what in v.events if t > killed and what == f"setpoint {MASK_VELOCITY}")
                assert brake - killed < 0.5, f"brake {brake - killed:.3f} s after the kill"
                print(f"failsafe: first brake setpoint {1000 * (brake - killed):.0f} ms after kill -9")
                await _until(lambda: v.setpoint[0] == MASK_POSITION, 10.0, "the hold after the brake", bridge)
                assert np.hypot(*v.v[:2]) < 0.5
                assert abs(-v.q[2] - 2.0) < 0.3  # still at its flight height
                await _until(lambda: watch.state == "failsafe" and watch.last.counts.get("failsafes", 0) >= 1, 5.0,
                             "the failsafe reported")
                pub.cancel()
                tr.put(proto.ctl_key(run), proto.encode(proto.Control("stop", -1)))
                assert await asyncio.to_thread(bridge.wait, 60) == 0
                await _until(lambda: not v.armed, 10.0, "landed and disarmed")
            finally:
                for p in (agent, bridge):
                    _stop(p)


def test_failsafe_brakes_within_half_a_second_of_the_agent_being_killed(tmp_path):
    asyncio.run(asyncio.wait_for(_failsafe(tmp_path), 240.0))


async def _bad_input(tmp: Path) -> None:
    port, ep, run = free_udp_port(), f"tcp/127.0.0.1:{free_port()}", "bad"
    with Router([ep]):
        async with Transport(make_config("client", [ep])) as tr, \
                Fleet(np.zeros((1, 3)), gcs_port=port) as fleet, Fleet(np.zeros((1, 3)), gcs_port=port) as other:
            other.vehicles[0].sysid = 7  # a second vehicle, wrong system id, on the same link
            other.vehicles[0].mav.srcSystem = 7
            v = fleet.vehicles[0]
            watch = _Watch(tr, run)
            tr.declare_token(proto.alive_key(run, 0))  # the test plays agent 0
            bridge = _bridge(tmp, port, ep, run)
            try:
                await _until(lambda: watch.state == "hold", 60.0, "the vehicle airborne", bridge, tmp / "bridge.log")
                junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                dt = 0.02
                for k in range(20):
                    junk.sendto(os.urandom(40) + b"\xfd\x09\x00\x00", ("127.0.0.1", port))  # malformed MAVLink
                    tick = math.floor(time.time() / dt)
                    key = proto.cmd_key(run, 0)
                    tr.put(key, proto.encode(proto.Cmd(tick, 0, [math.nan, 0.0])))
                    tr.put(key, proto.encode(proto.Cmd(tick, 0, [1.0, 0.0, 0.0])))
                    tr.put(key, proto.encode(proto.Cmd(tick - 50, 0, [1.0, 0.0])))
                    tr.put(key, proto.encode(proto.Cmd(tick, 1, [1.0, 0.0])))
                    tr.put(key, b"\x93not a command")
                    await asyncio.sleep(0.02)
                junk.close()
                await asyncio.sleep(0.3)
                assert watch.state == "hold"  # nothing of that flew the vehicle
                for _ in range(60):  # then good commands fly it: 1 m/s^2 east (world x)
                    tr.put(proto.cmd_key(run, 0), proto.encode(proto.Cmd(math.floor(time.time() / dt), 0, [1.0, 0.0])))
                    await asyncio.sleep(dt)
                assert watch.state == "flying" and v.setpoint[0] == MASK_ACCEL
                assert v.v[1] > 0.3, f"east velocity {v.v[1]:.2f} m/s"  # NED y is east
                await asyncio.sleep(1.2)
                st = watch.last
                assert st.refused.get("nonfinite", 0) >= 20 and st.refused.get("wrong_dim", 0) >= 20
                assert st.refused.get("stale", 0) >= 20 and st.refused.get("wrong_id", 0) >= 20
                assert st.refused.get("undecodable", 0) >= 20
                assert st.counts["malformed"] > 0 and st.counts["wrong_sysid"] > 0
                assert not other.vehicles[0].armed
                tr.put(proto.ctl_key(run), proto.encode(proto.Control("stop", -1)))
                assert await asyncio.to_thread(bridge.wait, 60) == 0
                assert "Traceback" not in (tmp / "bridge.log").read_text()
            finally:
                _stop(bridge)


def test_mavlink_bridge_counts_bad_input_and_keeps_flying(tmp_path):
    asyncio.run(asyncio.wait_for(_bad_input(tmp_path), 240.0))


def _run_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "bridges.cli", "mavlink", "--id", "0", *args],
                          capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def test_mavlink_bridge_gives_clear_errors_for_vehicles_it_cannot_fly(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    with Router([ep]):
        port = free_udp_port()
        r = _run_cli("--vehicle", f"udpin:127.0.0.1:{port}", "--connect", ep, "--set", "vehicle.connect_timeout_s=2")
        assert r.returncode == 1 and "no heartbeat from a vehicle within 2 s" in r.stderr, r.stderr
        r = _run_cli("--vehicle", "not-a-link", "--connect", ep)
        assert r.returncode == 2 and "not a pymavlink connection string" in r.stderr, r.stderr
        r = _run_cli("--vehicle", f"udpin:127.0.0.1:{port}", "--connect", ep, "--set", "safety.max_sped=3")
        assert r.returncode == 2 and "safety.max_sped: unknown key" in r.stderr, r.stderr
        r = _run_cli("--vehicle", f"tcp:127.0.0.1:{free_port()}", "--connect", ep)
        assert r.returncode == 1 and "cannot open" in r.stderr, r.stderr

        async def wrong_id():
            async with Fleet(np.zeros((1, 3)), gcs_port=port):
                return await asyncio.to_thread(_run_cli, "--vehicle", f"udpin:127.0.0.1:{port}", "--connect", ep,
                                               "--set", "vehicle.system_id=5", "--set", "vehicle.connect_timeout_s=3")

        r = asyncio.run(wrong_id())
        assert r.returncode == 1 and "heartbeats from system id [1]" in r.stderr, r.stderr
        for line in r.stderr, :
            assert "Traceback" not in line
    r = _run_cli("--vehicle", f"udpin:127.0.0.1:{free_udp_port()}", "--connect", f"tcp/127.0.0.1:{free_port()}")
    assert r.returncode == 1 and "cannot reach the Zenoh router" in r.stderr, r.stderr


# A Chapter 2 flock (ch2_sine's law and geometry, 10 agents, a slow sine target) on the wall
# clock at 25 Hz (light enough for a busy 2-core machine: 10 bridges, 10 agents and the fleet):
# gains softened for the loop's latency (c1_alpha 20; 1500 is unstable in realtime,
# docs/protocol.md), the bridges' limits 5 m/s and 5 m/s^2.
FLEET = ["swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.dt_s=0.04", "sim.steps=300", "sim.record_every=3",
         "sim.realtime_hz=25.0", "targets.0.offset_m=[30.0, 30.0]", "targets.0.velocity_mps=[1.5, 0.0]",
         "targets.0.amplitude_m=[0.0, -3.0]", "control.c1_alpha=20.0"]


def test_mavlink_fleet_flies_a_chapter2_scenario_realtime(tmp_path):
    """`swarm run --engine vehicles`: the world as 10 MAVLink vehicles (each with its own EKF
    origin), one bridge process per vehicle, 10 realtime agents: the whole deployment path. Run as
    a process of its own, as a user would, so nothing of this test process can starve the fleet."""
    import csv
    import json

    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "world.cli.swarm", "run", "ch2_sine", "--engine", "vehicles", "--out", str(out),
                        "--quiet", "--no-plots", *(w for o in FLEET for w in ("--set", o))],
                       capture_output=True, text=True, timeout=280, stdin=subprocess.DEVNULL)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads((out / "metrics.json").read_text())
    rows = list(csv.DictReader((out / "timeseries.csv").open()))
    first, last = float(rows[0]["com_error"]), float(rows[-1]["com_error"])
    summary, b = doc["summary"], doc["bridges"]
    print(f"fleet: CoM error {first:.2f} -> {last:.2f} m, collisions {summary['collisions']}, min distance "
          f"{summary['min_inter_agent_distance']:.2f} m; bridges {b}")
    assert doc["engine"] == "vehicles"
    assert summary["collisions"] == 0
    assert last < 0.3 * first
    assert set(b["states"].values()) == {"landed"} and len(b["states"]) == 10
    assert b["obs"] > 10 * 150 and b["setpoints"] > 0.3 * b["obs"]
    assert not b["refused"].get("nonfinite")


def test_mavlink_bridge_flies_ardupilot_guided():
    """The ArduPilot copter path: GUIDED, arm, takeoff to the height, setpoints, LAND, disarmed."""

    async def go():
        port, ep = free_udp_port(), f"tcp/127.0.0.1:{free_port()}"
        with Router([ep]):
            async with Fleet(np.zeros((1, 3)), gcs_port=port, autopilot="ardupilot") as fleet:
                v = fleet.vehicles[0]
                p = await asyncio.create_subprocess_exec(
                    sys.executable, "-m", "bridges.cli", "mavlink", "--id", "0", "--vehicle", f"udpin:127.0.0.1:{port}",
                    "--connect", ep, "--run", "ap", "--duration", "2", "--set", "vehicle.autopilot='ardupilot'",
                    stderr=subprocess.PIPE)
                _, err = await asyncio.wait_for(p.communicate(), 120.0)
                return p.returncode, err.decode(), [what for _, what in v.events], v

    code, err, events, v = asyncio.run(go())
    assert code == 0, err
    assert '"state": "landed"' in err
    assert events[:3] == ["mode 4", "armed", "takeoff"]  # GUIDED before arming, as ArduPilot copter wants
    assert f"setpoint {MASK_POSITION}" in events and "land" in events and events[-1] == "disarmed"
    assert not v.armed and v.q[2] == 0.0
