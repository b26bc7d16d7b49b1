"""`swarm-bridge mocap` against the real `motioncapture` client library: its mock backend and
our emulated OptiTrack server (world/emulators/natnet.py), which libmotioncapture's own NatNet parser
reads. Bridge and agents run as the processes a lab runs; all traffic on 127.0.0.1."""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from tests.conftest import free_port
from world.emulators.mocap_fleet import MocapFleet, body_name
from world.emulators.natnet import NatNetServer
from world.net.router import Router

pytestmark = pytest.mark.integration

BRIDGE = [sys.executable, "-m", "bridges.cli", "mocap"]


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.setdefault("ZENOH_RUNTIME", "(app: (worker_threads: 1), tx: (worker_threads: 1), rx: (worker_threads: 1))")
    return env


def _bridge(args: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(BRIDGE + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env(), **kw)


def _reap(proc: subprocess.Popen) -> None:
    """Wait for a terminated process; kill it if a starved machine keeps it from exiting."""
    try:
        proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


@pytest.mark.parametrize("kind, extra", [("optitrack", ["--set", 'options.port_command="{port}"']),
                                         ("qualisys", ["--set", 'options.port="{port}"'])])
def test_mocap_unreachable_server_is_a_clear_error_and_exit(kind, extra):
    """optitrack waits for the server's answer forever and qualisys raises: both end the same way,
    within the deadline, with one line saying what could not be reached."""
    port = free_port()
    t0 = time.monotonic()
    p = _bridge(["--type", kind, "--host", "127.0.0.1", "--map", "cf1=0", "--set", "connect_timeout_s=1.5"]
                + [a.format(port=port) for a in extra])
    out, err = p.communicate(timeout=60)
    assert p.returncode == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm-bridge mocap: error: cannot "), err
    assert f"{kind} server at 127.0.0.1" in lines[0]
    assert "Traceback" not in err
    assert time.monotonic() - t0 < 45  # the deadline, not forever (generous: busy CI)


@pytest.mark.parametrize("args, says", [
    (["--type", "mock"], "map: no rigid body mapped"),
    (["--type", "mock", "--map", "cf1=0", "--map", "cf2=0"], "both agent 0"),
    (["--type", "mock", "--map", "cf1"], "expected BODY=ID"),
    (["--type", "mock", "--map", "cf1=0", "--set", "dt_s=-1"], "dt_s"),
    (["--type", "mock", "--map", "cf1=0", "--set", "frame.yawdeg=3"], "frame.yawdeg: unknown key"),
    (["--type", "mock", "--map", "cf1=0", "--target", "cf1"], "mapped to an agent too"),
    (["--type", "mock", "--map", "cf1=0", "--config", "/nonexistent/bridge.toml"], "--config"),
])
def test_mocap_bad_command_line_is_one_line_exit_2(args, says):
    p = _bridge(args)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 2
    assert err.count("\n") == 1 and says in err and "Traceback" not in err, err


async def _collect_obs(ep: str, run: str, ids: list[int], until) -> dict[int, list[proto.Obs]]:
    got: dict[int, list[proto.Obs]] = {i: [] for i in ids}
    drops = proto.DropCounter()
    async with Transport(make_config("client", [ep])) as tr:
        for i in ids:
            tr.subscribe(proto.obs_key(run, i), lambda k, b: (m := proto.decode("obs", b, drops)) is not None
                         and got[m.id].append(m))
        deadline = time.monotonic() + 60
        while not until(got) and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
    assert not drops.total
    return got


def test_mocap_mock_backend_many_bodies_one_tick_numbering(tmp_path):
    """libmotioncapture's mock backend (static bodies): the frame transform, zero velocity, a
    target body, and one tick for all bodies of a frame."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    stats = tmp_path / "stats.json"
    bodies = "cf1(1,2,0.5,1,0,0,0);cf2(3,-1,0.5,1,0,0,0);wand(0,0,1,1,0,0,0);other(9,9,9,1,0,0,0)"
    with Router([ep]):
        p = _bridge(["--type", "mock", "--map", "cf1=0", "--map", "cf2=3", "--target", "wand",
                     "--connect", ep, "--run", "m", "--stats-out", str(stats),
                     "--set", f'options.rigid_bodies="{bodies}"', "--set", 'options.frequency="100"',
                     "--set", "frame.yaw_deg=90.0", "--set", "frame.origin_m=[1.0, 0.0, 0.0]"])
        got = asyncio.run(_collect_obs(ep, "m", [0, 3], lambda g: min(len(v) for v in g.values()) >= 40))
        p.terminate()  # a stop (SIGTERM) is a normal end: exit 0, statistics written
        out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    a, b = got[0], got[3]
    assert len(a) >= 40 and len(b) >= 40
    # yaw 90: swarm x = mocap y, swarm y = -(mocap x - 1)
    assert np.allclose(a[-1].pos_m, [2.0, 0.0]) and np.allclose(b[-1].pos_m, [-1.0, -2.0])
    assert np.allclose(a[-1].vel_mps, [0.0, 0.0]) and a[-1].links == []
    assert [t.target for t in a[-1].targets] == [0] and np.allclose(a[-1].targets[0].pos_m, [0.0, 1.0])
    ticks_a = [o.tick for o in a]
    assert ticks_a == sorted(set(ticks_a))  # strictly increasing
    assert set(ticks_a) & {o.tick for o in b}  # the same ticks for both bodies
    s = json.loads(stats.read_text())
    assert s["frames"]["rate_hz"] > 20 and "other" in s["frames"]["unknown_bodies"]
    assert s["bodies"]["cf1"]["missing_frames"] == 0 and s["bodies"]["wand"]["accepted"] > 0


def test_mocap_natnet_velocity_dropouts_and_bad_samples(tmp_path):
    """Our emulated Motive server through libmotioncapture's NatNet parser: a body moving at
    1 m/s gets that velocity, a hidden body counts as dropout and no obs while lost, a NaN pose
    is refused and counted, and a server that stops streaming is an error, not a hang."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    stats = tmp_path / "stats.json"
    with Router([ep]), NatNetServer({"rb1": 1, "rb2": 2}, 100.0, version=(3, 1)) as srv:
        srv.set_pose("rb1", (0.0, 0.0, 0.0))
        srv.set_pose("rb2", (5.0, 5.0, 0.0))
        p = _bridge(["--type", "optitrack", "--map", "rb1=0", "--map", "rb2=1", "--connect", ep, "--run", "n",
                     "--set", f'options.port_command="{srv.command_port}"', "--set", "stall_timeout_s=3.0",
                     "--stats-out", str(stats)])

        async def drive() -> dict[int, list[proto.Obs]]:
            got: dict[int, list[proto.Obs]] = {0: [], 1: []}
            async with Transport(make_config("client", [ep])) as tr:
                for i in (0, 1):
                    tr.subscribe(proto.obs_key("n", i), lambda k, b: got[proto.decode("obs", b).id].append(
                        proto.decode("obs", b)))
                t0 = time.monotonic()
                while time.monotonic() - t0 < 60 and not (got[0] and got[1]):
                    await asyncio.sleep(0.02)
                t0 = time.monotonic()
                while (t := time.monotonic() - t0) < 3.0:   # rb1 moves at 1 m/s along x
                    srv.set_pose("rb1", (t, 0.0, 0.0))
                    if 1.0 < t < 1.5:
                        srv.hide("rb2")
                    elif 1.5 <= t < 1.6:
                        srv.set_pose("rb2", (float("nan"), 5.0, 0.0))
                    else:
                        srv.set_pose("rb2", (5.0, 5.0, 0.0))
                    await asyncio.sleep(0.005)
                srv.pause()  # the server stops: the bridge must give up after stall_timeout_s
                await asyncio.sleep(0.5)
            return got

        got = asyncio.run(drive())
        out, err = p.communicate(timeout=60)
    assert p.returncode == 1 and "sent no frame for 3 s" in err and "Traceback" not in err, err
    moving = got[0][len(got[0]) // 2:]
    vx = np.array([o.vel_mps[0] for o in moving])
    assert abs(np.median(vx) - 1.0) < 0.15, np.median(vx)
    s = json.loads(stats.read_text())
    rb2 = s["bodies"]["rb2"]
    assert rb2["missing_frames"] >= 10 and rb2["refused"].get("nonfinite", 0) >= 1
    assert rb2["longest_gap_s"] >= 0.4
    gaps = np.diff([o.t_s for o in got[1]])
    assert gaps.max() >= 0.4  # no obs while rb2 was lost
    assert all(np.isfinite(o.pos_m).all() for o in got[1])
    assert s["frames"]["rate_hz"] > 20


def test_mocap_realtime_agents_flock_to_a_tracked_target():
    """The deployment path on one machine: a simulated fleet streamed by the emulated OptiTrack
    server, one bridge for all bodies and the target body, six agents in realtime acting only on
    the bridge's obs; their commands drive the fleet. The flock closes on the target, no collision."""
    n, dt = 6, 0.02
    run = "rt"
    ep = f"tcp/127.0.0.1:{free_port()}"
    q0 = np.array([[x, y] for x in (0.0, 1.2, 2.4) for y in (0.0, 1.2)])
    goal = np.array([5.0, 4.0])
    agent_toml = Path(os.environ.get("TMPDIR", "/tmp")) / f"mocap-agent-{os.getpid()}.toml"
    agent_toml.write_text(AGENT_CONFIG.format(n=n, dt=dt))
    with Router([ep]):
        async def main() -> MocapFleet:
            async with Transport(make_config("client", [ep])) as tr:
                with MocapFleet(tr, run, q0, dt, rate_hz=100.0, target=lambda t: goal, accel_max_mps2=5.0) as fleet:
                    maps = [a for i in range(n) for a in ("--map", f"{body_name(i)}={i}")]
                    bridge = _bridge(maps + ["--type", "optitrack", "--target", "target", "--connect", ep, "--run", run,
                                             "--set", f'options.port_command="{fleet.command_port}"',
                                             "--set", f"dt_s={dt}", "--set", "n_agents=6"])
                    agents = subprocess.Popen([sys.executable, "-m", "agent.cli", "--ids", f"0-{n - 1}", "--config",
                                               str(agent_toml), "--connect", ep, "--run", run], env=_env(),
                                              stderr=subprocess.PIPE, text=True)
                    try:
                        await fleet.run(12.0)
                    finally:
                        for proc in (agents, bridge):
                            proc.terminate()
                        for proc in (agents, bridge):
                            _reap(proc)
                    return fleet

        fleet = asyncio.run(main())
    agent_toml.unlink()
    assert fleet.cmds_applied > 0
    d0, d_end = fleet.track[0][1], fleet.track[-1][1]
    assert d_end < 0.3 * d0, (d0, d_end)
    assert fleet.min_distance_m > 0.2


AGENT_CONFIG = """
n_agents = {n}
dt_s = {dt}
clock = "realtime"
comm_range_m = 3.0

[control]
law = "multi_com"
d_m = 1.0
c1_alpha = 100.0
c1_beta = 50.0
c1_mt = 0.5
c1_mc = 1.0
c1_sc = 1.0
"""


def test_mocap_server_streaming_no_mapped_body_is_an_error_naming_what_it_streams():
    """Like VRPN with no server (connect returns at once, frames stay empty) or a misspelt
    --map: the bridge says which bodies the system does stream, exit 1."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    with Router([ep]):
        p = _bridge(["--type", "mock", "--map", "rovio1=0", "--connect", ep, "--set", "connect_timeout_s=2.0",
                     "--set", 'options.rigid_bodies="Rovio1(0,0,0,1,0,0,0)"'])
        out, err = p.communicate(timeout=60)
    assert p.returncode == 1 and "Traceback" not in err, err
    assert "no mapped body (rovio1) seen from the mock mocap backend within 2 s; it streams Rovio1" in err
