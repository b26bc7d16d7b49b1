"""Crazyflies: cflib against the simulated firmware, and `swarm-bridge crazyflie` with its
failsafes and under fuzzed CRTP (world/emulators/crazyflie.py, bridges/crazyflie/bridge.py)."""

from __future__ import annotations

import asyncio
import json
import math
import random
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from agent import protocol as proto
from agent.core.clock import wall_tick
from agent.runtime.transport import Transport, make_config
from world.emulators.crazyflie import CrazyflieFleet, header
from world.emulators.crazyflie_mocap import CrazyflieMocap
from world.engines.spawn import free_port, free_udp_block, reap
from world.net.router import Router

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[2]
DT = 0.02


def _wait(pred, timeout_s: float, poll_s: float = 0.01) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(poll_s)
    return pred()


# --------------------------------------------------------------------------- cflib alone

def test_crazyflie_cflib_connects_logs_and_flies_the_simulator(tmp_path):
    import cflib.crtp
    from cflib.crazyflie import Crazyflie
    from cflib.crazyflie.log import LogConfig
    from cflib.crazyflie.syncCrazyflie import SyncCrazyflie

    cflib.crtp.init_drivers()
    fleet = CrazyflieFleet([[0.0, 0.0, 0.0]], free_udp_block(1)).start_thread()
    sim = fleet.sims[0]
    cache = tmp_path / "toc"
    try:
        with SyncCrazyflie(fleet.uri(0), cf=Crazyflie(rw_cache=str(cache))) as scf:
            cf = scf.cf
            assert cf.platform.get_protocol_version() == 12
            assert cf.log.toc.get_element_by_complete_name("stateEstimate.vz") is not None
            assert cf.param.get_value("stabilizer.controller") == "1"
            cf.param.set_value("stabilizer.controller", "2")
            assert _wait(lambda: sim.params["stabilizer.controller"] == 2, 10.0)
            # (receive time [monotonic s], firmware timestamp [ms], position)
            got: list[tuple[float, int, np.ndarray]] = []
            conf = LogConfig("s", 10)
            for v in ("x", "y", "z"):
                conf.add_variable(f"stateEstimate.{v}", "float")
            cf.log.add_config(conf)
            conf.data_received_cb.add_callback(lambda ts, d, c: got.append(
                (time.monotonic(), ts, np.array([d["stateEstimate.x"], d["stateEstimate.y"], d["stateEstimate.z"]]))))
            conf.start()
            assert not cf.supervisor.is_armed
            cf.supervisor.send_arming_request(True)
            assert _wait(lambda: sim.armed, 10.0)
            cf.high_level_commander.takeoff(0.5, 1.5)
            assert _wait(lambda: got and got[-1][2][2] > 0.45, 20.0)
            time.sleep(0.5)
            # an agent's commands for 10 s: a = -w^2 (p - c), a circle of radius 0.4 m, sent as
            # full-state setpoints with the acceleration as feed-forward
            w, r = 2 * math.pi / 5.0, 0.4
            p0 = got[-1][2].copy()
            center = p0 - np.array([r, 0.0, 0.0])
            ref = []
            t0 = time.monotonic()
            while (t := time.monotonic() - t0) < 10.0:
                pos = center + np.array([r * math.cos(w * t), r * math.sin(w * t), 0.0])
                pos[2] = 0.5
                vel = np.array([-r * w * math.sin(w * t), r * w * math.cos(w * t), 0.0])
                acc = -w * w * (pos - center) * np.array([1.0, 1.0, 0.0])
                cf.commander.send_full_state_setpoint(pos.tolist(), vel.tolist(), acc.tolist(), [0, 0, 0, 1], 0, 0, 0)
                ref.append((time.monotonic(), pos))
                time.sleep(0.02)
            cf.commander.send_notify_setpoint_stop()
            cf.high_level_commander.land(0.0, 1.5)
            assert _wait(lambda: not sim.motors, 20.0)
            conf.stop()
        # the logged position follows the commanded motion (after the first second). Each sample is
        # placed in time by its firmware timestamp, not by when this busy process got round to
        # receiving it: the offset between the two clocks is the least delay seen (a log packet
        # held up 0.4 s in a loaded machine's scheduler is late news, not a tracking error)
        offset = min(t - ts / 1000.0 for t, ts, _ in got)
        got = [(ts / 1000.0 + offset, p) for _t, ts, p in got]
        ref_t = np.array([t for t, _ in ref])
        ref_p = np.array([p for _, p in ref])
        errs = []
        for t, p in got:
            if ref_t[0] + 1.0 <= t <= ref_t[-1]:
                k = int(np.searchsorted(ref_t, t)) - 1
                errs.append(float(np.linalg.norm(p - ref_p[max(k, 0)])))
        assert len(errs) > 300  # ~100 Hz log for 9 s, even on a busy machine
        assert float(np.percentile(errs, 95)) < 0.1 and max(errs) < 0.2
        radius = [float(np.linalg.norm(p[:2] - center[:2])) for t, p in got if ref_t[0] + 1.0 <= t <= ref_t[-1]]
        assert abs(float(np.median(radius)) - r) < 0.05
        assert sim.p[2] < 0.05 and not sim.crashed and sim.landed_count == 1
        assert sorted(f.name for f in cache.glob("*.json")) and len(list(cache.glob("*.json"))) == 2
        # second connection: both TOCs from the cache, not one item requested
        items = sim.counts["toc_item_port5"] + sim.counts["toc_item_port2"]
        with SyncCrazyflie(fleet.uri(0), cf=Crazyflie(rw_cache=str(cache))) as scf:
            assert scf.cf.log.toc.get_element_by_complete_name("pm.vbat") is not None
        assert sim.counts["toc_item_port5"] + sim.counts["toc_item_port2"] == items
    finally:
        fleet.stop_thread()


# --------------------------------------------------------------------------- the bridge

def _bridge_cfg(tmp: Path, i: int, uri: str, **safety) -> Path:
    """cmd_timeout_s 1 s: on a machine busy with other work a command can come 0.3 s late; the
    kill -9 test goes through the agent's liveliness token, not through this timeout."""
    cfg = {"swarm": {"dt_s": DT, "dim": 2},
           "vehicle": {"uri": uri, "takeoff_alt_m": 0.5, "takeoff_s": 1.5, "cache_dir": str(tmp / "toc"),
                       "connect_timeout_s": 60.0, "takeoff_timeout_s": 60.0},
           "safety": {"cmd_timeout_s": 1.0, "hover_land_s": 1.5, "max_speed_mps": 1.0, "max_accel_mps2": 2.0,
                      "min_separation_m": 0.3, **safety}}
    path = tmp / f"cf-{i}.toml"
    path.write_text(tomli_w.dumps(cfg))
    return path


def _start_bridge(tmp: Path, i: int, uri: str, endpoint: str, run: str, **safety) -> subprocess.Popen:
    out = open(tmp / f"bridge-{i}.log", "wb")
    return subprocess.Popen([sys.executable, "-m", "bridges.cli", "crazyflie", "--id", str(i), "--connect", endpoint,
                             "--run", run, "--config", str(_bridge_cfg(tmp, i, uri, **safety)), "--log-level", "INFO"],
                            cwd=ROOT, stdin=subprocess.DEVNULL, stdout=out, stderr=out)


_AGENT = """
import sys, time, asyncio
from agent import protocol as proto
from agent.core.clock import wall_tick
from agent.runtime.transport import Transport, make_config
async def main():
    async with Transport(make_config("client", [sys.argv[1]])) as tr:
        tr.declare_token(proto.alive_key(sys.argv[2], int(sys.argv[3])))
        print("up", flush=True)
        while True:
            tr.put(proto.cmd_key(sys.argv[2], int(sys.argv[3])),
                   proto.encode(proto.Cmd(wall_tick(0.02, time.time()), int(sys.argv[3]), [0.0, 0.0])))
            await asyncio.sleep(0.02)
asyncio.run(main())
"""


class _World:
    """Router, fleet (own thread), mocap view, status collection for one bridge test."""

    def __init__(self, tmp: Path, n: int, run: str, **sim_kw) -> None:
        self.tmp, self.n, self.run = tmp, n, run
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.fleet = CrazyflieFleet([[1.0 * i, 0.0, 0.0] for i in range(n)], free_udp_block(n), **sim_kw)
        self.status: dict[int, proto.BridgeStatus] = {}
        self.log: list[str] = []

    def on_status(self, key: str, payload: bytes) -> None:
        st = proto.decode_bridge_status(payload)
        if st is not None:
            self.status[st.id] = st

    def state(self, i: int) -> str:
        return self.status[i].state if i in self.status else "silent"

    async def until(self, pred, timeout_s: float, procs=()) -> bool:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if pred():
                return True
            for pr in procs:
                if pr.poll() is not None:
                    raise AssertionError(f"a bridge exited ({pr.returncode}): {self.tails()}")
            await asyncio.sleep(0.02)
        return pred()

    def tails(self) -> str:
        return "\n".join(p.read_text(errors="replace")[-1500:] for p in sorted(self.tmp.glob("bridge-*.log")))


def test_crazyflie_bridge_failsafes(tmp_path):
    """Five simulated Crazyflies, one bridge each, mocap from the fleet: agent 0 is killed -9,
    body 1's markers are lost, Crazyflie 2's battery runs down, agent 3 pushes into the geofence,
    Crazyflie 4's radio link is cut."""
    w = _World(tmp_path, 5, "cf-safe")
    fleet = w.fleet.start_thread()
    sims = fleet.sims
    procs: list[subprocess.Popen] = []

    async def body() -> None:
        with Router([w.endpoint]):
            async with Transport(make_config("client", [w.endpoint])) as tr:
                tr.subscribe(proto.bridge_status_sub(w.run), w.on_status)
                mocap = CrazyflieMocap(tr, w.run, fleet, dt_s=DT, dim=2)
                stop = asyncio.Event()
                feed = asyncio.create_task(mocap.run(stop=stop))
                for i in range(5):
                    extra = {"fence_min_m": [2.0, -1.0], "fence_max_m": [3.5, 1.0]} if i == 3 else {}
                    procs.append(_start_bridge(tmp_path, i, fleet.uri(i), w.endpoint, w.run, **extra))
                agent0 = subprocess.Popen([sys.executable, "-c", _AGENT, w.endpoint, w.run, "0"], cwd=ROOT,
                                          stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
                procs.append(agent0)
                assert agent0.stdout.readline().strip() == b"up"
                assert await w.until(lambda: all(w.state(i) in ("hold", "flying") for i in range(5)), 120.0, procs[:5]), \
                    f"{[w.state(i) for i in range(5)]}\n{w.tails()}"
                tokens = [tr.declare_token(proto.alive_key(w.run, i)) for i in (1, 2, 3, 4)]
                t0 = time.monotonic()

                async def agents() -> None:  # 1 and 2 hover in place; 3 pushes +x into its fence
                    while not stop.is_set():
                        k = wall_tick(DT, time.time())
                        for i, u in ((1, [0.0, 0.0]), (2, [0.0, 0.0]), (3, [1.5, 0.0]), (4, [0.0, 0.0])):
                            tr.put(proto.cmd_key(w.run, i), proto.encode(proto.Cmd(k, i, u)))
                        await asyncio.sleep(DT)

                cmds = asyncio.create_task(agents())
                assert await w.until(lambda: all(w.state(i) == "flying" for i in range(5)), 20.0, procs[:5])
                await asyncio.sleep(1.0)
                # agent 0: kill -9 -> its Crazyflie hovers (high-level commander) within 0.5 s, then lands
                assert sims[0].mode == "ll"
                agent0.send_signal(signal.SIGKILL)
                killed = time.monotonic()
                assert await w.until(lambda: sims[0].mode == "hl", 5.0)
                hover_after = time.monotonic() - killed
                assert hover_after < 0.5, hover_after
                # body 1 out of the mocap frames -> hover, land
                mocap.hidden.add(1)
                # Crazyflie 2: the battery runs down (pm.vbat under load < 3.4 V)
                with fleet.lock:
                    sims[2].used_v = 0.6
                # Crazyflie 4: the radio link is cut -> reported lost (state gone) after link_timeout_s
                fleet.muted.add(4)
                cut = time.monotonic()
                assert await w.until(lambda: w.state(4) == "gone", 10.0), w.tails()
                gone_after = time.monotonic() - cut
                assert await w.until(lambda: not sims[0].motors and not sims[1].motors and not sims[2].motors, 30.0), \
                    f"{[s.mode for s in sims]}\n{w.tails()}"
                max_x3 = 0.0
                while time.monotonic() - t0 < 6.0:
                    max_x3 = max(max_x3, float(fleet.truth()[3][0]))
                    await asyncio.sleep(0.02)
                max_x3 = max(max_x3, float(fleet.truth()[3][0]))
                tr.put(proto.ctl_key(w.run), proto.encode(proto.Control("stop", -1)))
                assert await w.until(lambda: all(w.state(i) == "landed" for i in range(4)), 30.0), \
                    f"{[w.state(i) for i in range(5)]}\n{w.tails()}"
                stop.set()
                await cmds
                await feed
                for t in tokens:
                    t.close()
                for pr in procs[:5]:
                    assert pr.wait(30.0) == 0, w.tails()
                st = w.status
                assert st[0].counts.get("hover_agent_gone") == 1 and st[0].counts.get("land_agent_gone") == 1
                assert 0.0 <= st[0].failsafe_s < 0.5
                assert st[1].counts.get("hover_position_lost") == 1 and st[1].counts.get("land_position_lost") == 1
                # (a hover on a command that came late on the loaded machine is allowed, and counted)
                assert st[2].counts.get("land_low_battery") == 1
                assert st[3].limited.get("geofence", 0) > 10
                print(f"failsafes: hover {hover_after * 1000:.0f} ms after kill -9 (bridge {st[0].failsafe_s:.3f} s); "
                      f"link loss reported {gone_after:.2f} s after the cut; "
                      f"geofence: max x {max_x3:.3f} m (fence 3.5 m), {st[3].limited.get('geofence')} setpoints clipped")
                # clipped at the fence (x max 3.5 m): 0.09-0.12 m past it from the lag; up to 0.41 m seen when
                # the starved bridge sent nothing for a while (the last full-state setpoint, with its
                # velocity, is flown until the firmware's 0.5 s watchdog)
                assert max_x3 <= 3.5 + 0.5, max_x3
                assert all(st[i].counts.get("extpos", 0) > 100 for i in range(5))
                assert all(st[i].counts.get("separation", 0) == 0 for i in range(5))
                assert st[4].state == "gone" and st[4].counts.get("link_lost") == 1 and 1.0 <= gone_after < 3.0
                # the cut-off Crazyflie's own watchdog stopped its motors 2 s after its last setpoint
                assert not sims[4].motors and sims[4].counts["motors_off: setpoint watchdog"] == 1
                for s in sims[:4]:
                    assert not s.motors and s.p[2] < 0.05 and not s.crashed
                    assert s.extpos_err_m < 0.05  # extpos in the Crazyflie's own frame

    try:
        asyncio.run(body())
    finally:
        reap(procs, term_s=5.0)
        fleet.stop_thread()


def test_crazyflie_bridge_own_estimate_and_velocity_setpoints(tmp_path):
    """No mocap: ``position = "estimate"`` (the logged stateEstimate is the state and the bridge
    publishes the obs) and ``setpoint = "velocity"``; an agent in this test flies +x at 0.3 m/s^2
    for 1 s, then holds; the high-level commander is never talked to while low-level setpoints
    have priority (notify-setpoint-stop first)."""
    w = _World(tmp_path, 1, "cf-est")
    fleet = w.fleet.start_thread()
    sim = fleet.sims[0]
    procs: list[subprocess.Popen] = []
    obs: list[proto.Obs] = []

    async def body() -> None:
        with Router([w.endpoint]):
            async with Transport(make_config("client", [w.endpoint])) as tr:
                tr.subscribe(proto.bridge_status_sub(w.run), w.on_status)
                tr.subscribe(proto.obs_key(w.run, 0), lambda k, p: obs.append(proto.decode("obs", p)))
                cfg = _bridge_cfg(tmp_path, 0, fleet.uri(0))
                text = cfg.read_text().replace('[vehicle]', '[vehicle]\nposition = "estimate"\nsetpoint = "velocity"')
                cfg.write_text(text)
                out = open(tmp_path / "bridge-0.log", "wb")
                procs.append(subprocess.Popen([sys.executable, "-m", "bridges.cli", "crazyflie", "--id", "0",
                                               "--connect", w.endpoint, "--run", w.run, "--config", str(cfg)],
                                              cwd=ROOT, stdin=subprocess.DEVNULL, stdout=out, stderr=out))
                assert await w.until(lambda: w.state(0) == "hold", 120.0, procs), w.tails()
                tok = tr.declare_token(proto.alive_key(w.run, 0))
                x0 = float(fleet.truth()[0][0])
                trace = []
                t0 = time.monotonic()
                while (t := time.monotonic() - t0) < 4.0:
                    u = [0.3, 0.0] if t < 1.0 else [-0.3, 0.0] if t < 2.0 else [0.0, 0.0]
                    tr.put(proto.cmd_key(w.run, 0), proto.encode(proto.Cmd(wall_tick(DT, time.time()), 0, u)))
                    with fleet.lock:
                        trace.append((t, float(sim.ll_ref[1][0])))
                    await asyncio.sleep(DT)
                moved = float(fleet.truth()[0][0]) - x0
                tr.put(proto.ctl_key(w.run), proto.encode(proto.Control("stop", -1)))
                assert await w.until(lambda: w.state(0) == "landed", 30.0), w.tails()
                tok.close()
                assert procs[0].wait(30.0) == 0, w.tails()
                # v integrated from u: 0.3 m/s after 1 s, back to 0 after 2 s -> about 0.3 m. A bridge
                # starved for over 0.5 s (seen here at load 40) leaves the firmware levelled, drifting
                # at its last speed: the distance is bounded loosely, the commanded velocity tightly
                peak = max(v for _t, v in trace)
                late = [v for t, v in trace if t > 3.0]
                print(f"estimate/velocity: moved {moved:.3f} m, peak velocity setpoint {peak:.3f} m/s, "
                      f"last {late[-1]:.3f} m/s")
                assert 0.2 <= peak <= 0.5, peak  # 0.3 m/s; more when this loop stalls while u > 0
                assert 0.15 < moved < 1.0, moved
                assert -0.1 <= late[-1] <= 0.2 and late[-1] < peak - 0.1
                flying = [o for o in obs if o is not None]
                assert len(flying) > 100 and all(len(o.pos_m) == 2 for o in flying)
                st = w.status[0]
                assert st.counts.get("obs", 0) == len(flying)  # (a hover on a late command is allowed: load)
                assert sim.counts["setpoint_velocity"] > 100 and sim.counts["setpoint_position"] == 0
                assert sim.counts["notify_setpoint_stop"] >= 1 and sim.counts["hl_ignored_ll_active"] == 0
                assert not sim.motors and sim.p[2] < 0.05 and not sim.crashed and sim.extpos_count == 0

    try:
        asyncio.run(body())
    finally:
        reap(procs, term_s=5.0)
        fleet.stop_thread()


class _FuzzProxy:
    """UDP proxy client <-> simulated Crazyflie that corrupts copies of the TOC answers (sent
    ahead of the real ones) and, once ``junk`` is set, adds random CRTP packets to the client."""

    def __init__(self, sim_port: int, seed: int = 3) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.port = self.sock.getsockname()[1]
        self.sim = ("127.0.0.1", sim_port)
        self.client = None
        self.rng = random.Random(seed)
        self.junk = False
        self.sent = {"toc": 0, "junk": 0}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _bad_toc(self, data: bytes) -> bytes:
        if self.rng.random() < 0.5 or len(data) < 5:
            return data[:self.rng.randrange(1, 4)]  # truncated: cflib's unpack fails
        bad = bytearray(data)
        bad[4] = 0x0F if data[0] >> 4 == 2 else 0x0E  # an unknown type byte
        return bytes(bad)

    def _run(self) -> None:
        next_junk = time.monotonic()
        while not self._stop.is_set():
            try:
                data, addr = self.sock.recvfrom(64)
            except TimeoutError:
                data = None
            if data is not None:
                if addr == self.sim:
                    if self.client is not None:
                        if len(data) > 1 and data[0] in (header(5, 0), header(2, 0)) and data[1] in (2, 3):
                            self.sock.sendto(self._bad_toc(data), self.client)
                            self.sent["toc"] += 1
                        self.sock.sendto(data, self.client)
                else:
                    self.client = addr
                    self.sock.sendto(data, self.sim)
            if self.junk and self.client is not None and time.monotonic() >= next_junk:
                next_junk = time.monotonic() + 0.01
                port = self.rng.choice([0, 2, 3, 4, 5, 6, 7, 8, 9, 13, 15])
                ch = self.rng.randrange(4)
                if (port, ch) in ((13, 1), (15, 1)):
                    ch = 0  # a platform/link-source answer restarts cflib's connection setup (not fuzzed)
                pl = bytes(self.rng.randrange(256) for _ in range(self.rng.randrange(0, 31)))
                self.sock.sendto(bytes([header(port, ch)]) + pl, self.client)
                self.sent["junk"] += 1

    def close(self) -> None:
        self._stop.set()
        self._t.join(2.0)
        self.sock.close()


def test_crazyflie_bridge_survives_fuzzed_crtp_and_bad_zenoh_input(tmp_path):
    w = _World(tmp_path, 1, "cf-fuzz")
    fleet = w.fleet.start_thread()
    proxy = _FuzzProxy(fleet.base_port)
    procs: list[subprocess.Popen] = []

    async def body() -> None:
        with Router([w.endpoint]):
            async with Transport(make_config("client", [w.endpoint])) as tr:
                tr.subscribe(proto.bridge_status_sub(w.run), w.on_status)
                mocap = CrazyflieMocap(tr, w.run, fleet, dt_s=DT, dim=2)
                stop = asyncio.Event()
                feed = asyncio.create_task(mocap.run(stop=stop))
                procs.append(_start_bridge(tmp_path, 0, f"udp://127.0.0.1:{proxy.port}", w.endpoint, w.run))
                assert await w.until(lambda: w.state(0) == "hold", 120.0, procs), w.tails()
                assert proxy.sent["toc"] >= 20  # every TOC answer had a corrupt twin ahead of it
                proxy.junk = True
                tok = tr.declare_token(proto.alive_key(w.run, 0))
                rng = random.Random(5)
                t0 = time.monotonic()
                while time.monotonic() - t0 < 6.0:
                    k = wall_tick(DT, time.time())
                    tr.put(proto.cmd_key(w.run, 0), proto.encode(proto.Cmd(k, 0, [0.2, 0.0])))
                    junk = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 40)))
                    tr.put(proto.cmd_key(w.run, 0), junk)
                    tr.put(proto.pose_key(w.run, 0), junk)
                    await asyncio.sleep(DT)
                    assert procs[0].poll() is None, w.tails()
                proxy.junk = False
                tr.put(proto.ctl_key(w.run), proto.encode(proto.Control("stop", -1)))
                assert await w.until(lambda: w.state(0) in ("landed", "landing_timeout"), 30.0), w.tails()
                tok.close()
                stop.set()
                await feed
                assert procs[0].wait(30.0) == 0, w.tails()
                st = w.status[0]
                assert st.state == "landed", w.tails()
                assert sum(st.refused.values()) > 100 and st.counts.get("pose_refused", 0) > 100
                assert st.counts.get("cmd", 0) > 100
                assert proxy.sent["junk"] > 200
                assert not fleet.sims[0].motors and not fleet.sims[0].crashed

    try:
        asyncio.run(body())
    finally:
        reap(procs, term_s=5.0)
        proxy.close()
        fleet.stop_thread()


# --------------------------------------------------------------------------- the rehearsal

# d_m 1.5 (robots_lab: 1.2): more room between neighbours for the loop's latency on a loaded machine
CF_FLEET = ["sim.steps=400", "sim.realtime_hz=10.0", "radio.delay_ticks=0", "swarm.init=grid", "control.d_m=1.5",
            "vehicles.kind=crazyflie", "vehicles.mocap_hz=25"]


def test_crazyflie_fleet_of_ten_flocks_under_mocap_realtime(tmp_path):
    """`swarm run robots_lab --engine vehicles --set vehicles.kind=crazyflie`: 10 simulated
    Crazyflies under a mocap view (obs and poses through the mocap bridge's core), one bridge
    process flying all ten over cflib's udp://, 10 realtime agents (Multi-CoM, robot gains) at
    10 Hz tracking the circling target for 20 s: no collision, all land, none crashes. 10 Hz and
    d_m = 1.5: at 20 Hz (robots_lab's d_m 1.2) it failed in 4 of 8 runs on this 2-core machine at
    load average 17-43 and in 3 of 3 with two extra busy loops (late commands, hovering
    neighbours flown into)."""
    import csv

    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "world.cli.swarm", "run", "robots_lab", "--engine", "vehicles",
                        "--out", str(out), "--quiet", "--no-plots", *(w for o in CF_FLEET for w in ("--set", o))],
                       capture_output=True, text=True, timeout=280, stdin=subprocess.DEVNULL, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    doc = json.loads((out / "metrics.json").read_text())
    rows = list(csv.DictReader((out / "timeseries.csv").open()))
    first, last = float(rows[0]["com_error"]), float(rows[-1]["com_error"])
    s, b, cf = doc["summary"], doc["bridges"], doc["crazyflies"]
    print(f"crazyflies: CoM error {first:.2f} -> {last:.2f} m, min distance {s['min_inter_agent_distance']:.2f} m; "
          f"bridges {b}; fleet {cf}")
    assert doc["engine"] == "vehicles"
    assert s["collisions"] == 0  # no pair closer than the scenario's collision distance, 0.3 m
    assert last < 0.5 * first  # the flock reached the target
    assert set(b["states"].values()) == {"landed"} and len(b["states"]) == 10
    assert cf["landed"] == 10 and cf["crashes"] == 0
    assert cf["extpos"] > 10 * 20 * 5  # >= 5 Hz per Crazyflie over the flight (25 asked; a starved machine gives ~9)
    assert b["setpoints"] > 10 * 10 * 15 and not b["refused"].get("nonfinite")  # >= 10 Hz (the agents' rate)
