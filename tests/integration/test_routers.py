"""A swarm across chained routers (`pytest -k routers`): three sites, each a network namespace
with its own `swarm-router` that its agents connect to on the site's loopback, each site router
chained (``--connect``) to a core router in the hub namespace, the world on a host of its own
connected to the core. Every message between agents of two sites crosses three routers
(site, core, site), every obs and cmd two.

- Chained, the run gives the batch engine's bits (every recorded metric, exactly).
- One site's router killed (SIGKILL) mid-run and started again on the same endpoint: the world
  reports that site's agents lost, the other sites keep stepping without them, the site's
  agents reconnect on their own and are re-admitted, and nobody else is reported lost.

Needs root and `ip netns` (skipped otherwise), as test_netns.py."""

from __future__ import annotations

import asyncio
import csv
import json
import math
import re
import subprocess
import sys
import time
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zenoh

from agent.runtime.transport import make_config, tls_files
from tests.conftest import free_port
from tests.integration.netns import Hosts, netns_ok, stop_all
from world.engines.batch import run_batch
from world.engines.launch import run_processes
from world.engines.server import serve_world
from world.net.certs import make_certs
from world.net.router import Router
from world.scenario import load_scenario
from world.to_agent import agent_config

pytestmark = pytest.mark.integration

PY = sys.executable
SITES = 3
PER_SITE = 2
N = SITES * PER_SITE
LEASE = ["--lease-ms", "2000"]
RUN = "routers"


def _set(steps: int) -> list[str]:
    return [f"swarm.n={N}", "swarm.box_max_m=[12.0, 12.0]", f"sim.steps={steps}", "sim.record_every=10",
            "process.round_deadline_s=30"]


def _args(overrides: list[str]) -> list[str]:
    return [a for o in overrides for a in ("--set", o)]


@pytest.fixture
def hosts():
    why = netns_ok()
    if why:
        pytest.skip(why)
    h = Hosts(hub="c")
    try:
        yield h
    finally:
        h.down()


class Swarm:
    """Core router (hub), one router per site, the world on host ``w``, PER_SITE agents per site."""

    def __init__(self, hosts: Hosts, tmp: Path, steps: int) -> None:
        self.hosts, self.tmp, self.steps = hosts, tmp, steps
        self.sites = [f"s{k}" for k in range(SITES)]
        hosts.up(["w", *self.sites])
        self.procs: list[subprocess.Popen] = []
        self.logs: list = []
        self.site_router: dict[str, subprocess.Popen] = {}
        self.agents: dict[int, subprocess.Popen] = {}
        self.out = tmp / "out"

    def _log(self, name: str):
        f = open(self.tmp / f"{name}.log", "a+")
        self.logs.append(f)
        return f

    def _router(self, role: str, argv: list[str]) -> subprocess.Popen:
        pr = self.hosts.run(role, [PY, "-m", "world.net.router", *argv, *LEASE], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
        self.procs.append(pr)
        line = pr.stdout.readline()
        assert "listening" in line, line
        return pr

    def start_site_router(self, site: str) -> None:
        core_side = self.hosts.addr[site][0]
        self.site_router[site] = self._router(site, ["--listen", "tcp/127.0.0.1:7447",
                                                     "--connect", f"tcp/{core_side}:7447"])

    def start(self) -> subprocess.Popen:
        roles = ["w", *self.sites]
        self._router("c", [a for role in roles for a in ("--listen", f"tcp/{self.hosts.addr[role][0]}:7447")])
        for site in self.sites:
            self.start_site_router(site)
        over = _args(_set(self.steps))
        world = self.hosts.run("w", [PY, "-m", "world.cli.swarm_world", "--scenario", "ch2_sine", *over,
                                     "--run", RUN, "--connect", f"tcp/{self.hosts.addr['w'][0]}:7447",
                                     "--out", str(self.out), "--progress", *LEASE],
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.procs.append(world)
        for s, site in enumerate(self.sites):
            for j in range(PER_SITE):
                k = s * PER_SITE + j
                self.agents[k] = self.hosts.run(site, [PY, "-m", "agent.cli", "--id", str(k), "--scenario",
                                                       "ch2_sine", *over, "--run", RUN,
                                                       "--connect", "tcp/127.0.0.1:7447", *LEASE],
                                                stdout=self._log(f"agent-{k}"), stderr=subprocess.STDOUT)
                self.procs.append(self.agents[k])
        return world

    def close(self) -> None:
        stop_all(self.procs)
        for f in self.logs:
            f.close()

    def agents_exit_cleanly(self) -> None:
        for k, pr in self.agents.items():
            pr.wait(timeout=60)
            assert pr.returncode == 0, (self.tmp / f"agent-{k}.log").read_text()


def _tick(line: str) -> int | None:
    m = re.match(r"swarm-world: tick (\d+)/", line)
    return int(m.group(1)) if m else None


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_routers_three_chained_sites_give_the_batch_engines_bits(hosts, tmp_path):
    steps = 100
    sw = Swarm(hosts, tmp_path, steps)
    try:
        world = sw.start()
        _, err = world.communicate(timeout=300)
        assert world.returncode == 0, err
        sw.agents_exit_cleanly()
    finally:
        sw.close()
    doc = json.loads((sw.out / "metrics.json").read_text())
    assert doc["stats_from_agents"] == N and doc["deadline_drops"] == 0, doc
    assert "lost_agents" not in doc and doc["deaths"] == [], doc
    assert doc["messages"]["sent"]["state"] == N * steps
    # every recorded metric (CoM error, connectivity, distances, ...) equals the batch engine's
    # to the last digit of its repr: the same positions at every recorded step
    batch = run_batch(load_scenario("ch2_sine", _set(steps))).recorder.rows
    got = _rows(sw.out / "timeseries.csv")
    assert len(got) == len(batch) == steps // 10 + 1
    for mine, ref in zip(got, batch):
        for key, value in mine.items():
            a, b = float(value), float(ref[key])
            assert a == b or (math.isnan(a) and math.isnan(b)), (mine["step"], key, a, b)


def test_routers_a_site_router_killed_and_restarted(hosts, tmp_path):
    # Long enough for the victims to be reported lost (process.loss_confirm_s after the kill),
    # their router restarted, and their sessions back (Zenoh retries each second) before the end
    # of the run, on a quiet machine too (~100 ticks/s).
    steps = 900
    sw = Swarm(hosts, tmp_path, steps)
    victim = sw.sites[1]
    victims = [k for k in range(N) if k // PER_SITE == 1]
    err_lines: list[str] = []
    try:
        world = sw.start()
        killed_at = restarted_at = None
        ticks_while_down: list[int] = []
        deadline = time.monotonic() + 280
        for line in world.stderr:
            err_lines.append(line)
            tick = _tick(line)
            if killed_at is None and tick is not None and tick >= steps // 4:
                sw.site_router[victim].kill()  # SIGKILL: the site's agents lose their router at once
                sw.site_router[victim].wait(timeout=10)
                killed_at = tick
            if killed_at is not None and restarted_at is None:
                if tick is not None and tick > killed_at:
                    ticks_while_down.append(tick)
                # Restart once the other sites stepped on for 2 progress lines and the world has
                # reported every victim lost: a router back within process.loss_confirm_s would
                # make its agents' drop a blip, not a loss (the faster the run, the sooner).
                if len(ticks_while_down) >= 2 and all(f"agent {j} lost at tick" in "".join(err_lines) for j in victims):
                    sw.start_site_router(victim)
                    restarted_at = ticks_while_down[-1]
            assert time.monotonic() < deadline, "".join(err_lines)
        world.wait(timeout=60)
        err = "".join(err_lines)
        assert world.returncode == 0, err
        assert restarted_at is not None, err
        sw.agents_exit_cleanly()
    finally:
        sw.close()
    doc = json.loads((sw.out / "metrics.json").read_text())
    # exactly the victim site's agents were lost, at the kill, and re-admitted after the restart
    assert sorted(int(j) for j in doc.get("lost_agents", {})) == victims, (doc.get("lost_agents"), err)
    deaths = {d["id"]: d for d in doc["deaths"]}
    dt = 0.002
    for j in victims:
        assert killed_at <= round(deaths[j]["t_s"] / dt) <= killed_at + 2, deaths[j]
        assert "readmitted_t_s" in deaths[j], deaths[j]
        assert round(deaths[j]["readmitted_t_s"] / dt) >= restarted_at, (deaths[j], restarted_at)
        assert f"agent {j} lost at tick" in err and f"agent {j} is back at tick" in err
    assert f"swarm-world: tick {steps}/{steps}" in err
    # the other sites exchanged states every tick; the victims only while they were in
    others = N - len(victims)
    assert doc["messages"]["sent"]["state"] >= others * steps
    print(f"\nrouters: site {victim} router killed at tick {killed_at}, restarted at tick {restarted_at}; "
          f"deaths {doc['deaths']}; deadline drops {doc['deadline_drops']}; wall {doc['wall_s']} s")


# ---------------------------------------------------------------------- mTLS + ACL across a chain

def _tls_session(certs: Path, ep: str, identity: str):
    return zenoh.open(make_config("client", [ep], tls=tls_files(str(certs), identity)))


def _until(cond, timeout_s: float = 30.0) -> bool:
    end = time.monotonic() + timeout_s
    while not cond() and time.monotonic() < end:
        time.sleep(0.05)
    return cond()


def test_routers_chained_under_mtls_authenticate_each_other_and_keep_each_agents_rights(tmp_path):
    """A site router chained to a core router, both `--tls`: the link between them is mutual TLS
    (a router with another CA's certificate is never linked in), agents at the site keep only their
    own rights through the chain, and a full run over it gives the batch engine's positions."""
    certs, other = tmp_path / "certs", tmp_path / "other-ca"
    make_certs(certs, 6)
    make_certs(other, 1)
    core_ep, site_ep, rogue_ep = (f"tls/localhost:{free_port()}" for _ in range(3))
    with Router([core_ep], tls_dir=str(certs)) as core, \
            Router([site_ep], connect=[core_ep], tls_dir=str(certs)) as site, \
            Router([rogue_ep], connect=[core_ep], tls_dir=str(other)) as rogue:
        linked = lambda: {str(z) for z in core._session.info.routers_zid()}  # noqa: E731
        assert _until(lambda: site.zid in linked())
        time.sleep(1.0)  # the rogue's attempts (another CA) are refused: it is never linked
        assert rogue.zid not in linked() and linked() == {site.zid}

        run = "chainacl"
        world, a3, a4 = (_tls_session(certs, ep, who) for ep, who in
                         ((core_ep, "world"), (site_ep, "agent-3"), (site_ep, "agent-4")))
        try:
            got: dict[str, list[tuple[str, bytes]]] = {"w_cmd": [], "a3_obs4": [], "a4_obs": []}

            def inbox(name):
                return lambda s: got[name].append((str(s.key_expr), s.payload.to_bytes()))

            subs = [world.declare_subscriber(f"swarm/{run}/agent/*/cmd", inbox("w_cmd")),
                    a3.declare_subscriber(f"swarm/{run}/agent/4/obs", inbox("a3_obs4")),
                    a4.declare_subscriber(f"swarm/{run}/agent/4/obs", inbox("a4_obs"))]
            q4 = a4.declare_queryable(f"swarm/{run}/hist/4/**", lambda q: q.reply(q.key_expr, b"hist-of-4"))
            time.sleep(1.0)
            for _ in range(3):
                world.put(f"swarm/{run}/agent/4/obs", b"obs-4")
                a3.put(f"swarm/{run}/agent/4/cmd", b"forged-by-3")
                a3.put(f"swarm/{run}/agent/3/cmd", b"from-3")
                a4.put(f"swarm/{run}/agent/4/cmd", b"from-4")
            assert _until(lambda: len(got["w_cmd"]) >= 6 and len(got["a4_obs"]) >= 3)
            time.sleep(0.5)
            # the site router denies agent 3 agent 4's keys; the world (at the core) hears both own cmds
            assert sorted(set(got["w_cmd"])) == [(f"swarm/{run}/agent/3/cmd", b"from-3"),
                                                 (f"swarm/{run}/agent/4/cmd", b"from-4")]
            assert got["a3_obs4"] == [] and set(got["a4_obs"]) == {(f"swarm/{run}/agent/4/obs", b"obs-4")}
            replies = [r.ok.payload.to_bytes() for r in world.get(f"swarm/{run}/hist/4/cmd/7/0", timeout=5.0)
                       if r.ok is not None]
            assert replies == [b"hist-of-4"]  # the world's recovery query crosses the chain
            for e in [*subs, q4]:
                e.undeclare()
        finally:
            for s in (world, a3, a4):
                s.close()

        # A full run: the world at the core, 5 agent processes at the site.
        sc = load_scenario("ch2_sine", ["swarm.n=5", "swarm.box_max_m=[10.0, 10.0]", "sim.steps=60",
                                        "sim.record_every=5"])
        spec = tmp_path / "agent.msgpack"
        spec.write_bytes(msgspec.msgpack.encode(agent_config(sc)))
        procs = [subprocess.Popen([PY, "-m", "agent.cli", "--id", str(k), "--tls", str(certs), "--connect", site_ep,
                                   "--run", "chainrun", "--config", str(spec)],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                 for k in range(sc.swarm.n)]
        try:
            secured = asyncio.run(serve_world([core_ep], sc, "chainrun", config=make_config(
                "client", [core_ep], tls=tls_files(str(certs), "world"))))
            for p in procs:
                _, err = p.communicate(timeout=60)
                assert p.returncode == 0, err
        finally:
            stop_all(procs)
    batch = run_batch(sc)
    assert len(secured.positions) == len(batch.positions) == sc.sim.steps // 5 + 1
    for a, b in zip(secured.positions, batch.positions):
        assert np.array_equal(a, b)
    assert secured.extra["deadline_drops"] == 0 and secured.extra["dropped"] == {}
    assert secured.extra["deaths"] == []


def test_routers_the_launcher_chains_site_routers_and_keeps_the_bits():
    """``process.site_routers = 3``: the launcher's router is the core, three site routers (own
    processes) are chained to it and the agent processes spread over them: the batch engine's bits."""
    sc = load_scenario("ch2_sine", ["swarm.n=12", "swarm.box_max_m=[14.0, 14.0]", "sim.steps=60",
                                    "sim.record_every=10", "process.agents_per_process=4",
                                    "process.site_routers=3"])
    res = run_processes(sc)
    assert res.extra["site_routers"] == 3 and res.extra["processes"] == 3
    assert res.extra["deadline_drops"] == 0 and res.extra["deaths"] == []
    assert res.extra["messages"]["sent"]["state"] == 12 * 60
    batch = run_batch(sc)
    assert np.array_equal(batch.final_q, res.final_q) and np.array_equal(batch.final_p, res.final_p)
