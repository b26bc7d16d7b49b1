"""Lockstep rounds never hang: lost messages are recovered, dead nodes dropped, bad
payloads counted. World and nodes run in this process, each on its own Zenoh session,
talking through a real router on 127.0.0.1."""

from __future__ import annotations

import asyncio
import os
import re

import numpy as np
import pytest

from agent import protocol as proto
from agent.runtime.host import Host
from agent.config import node_settings
from agent.runtime.transport import Transport, make_config
from world.engines.batch import run_batch
from world.engines.launch import LaunchError, run_processes
from world.engines.spawn import free_port
from world.engines.server import WorldServer
from world.net.router import Router
from world.scenario import load_scenario
from world.to_agent import agent_config

pytestmark = pytest.mark.integration

BASE = ["swarm.n=8", "swarm.box_max_m=[16.0, 16.0]", "sim.record_every=20"]


async def _run_inproc(sc, *, host_filters=None, kill_host_at=None, garbage_at=None, run="t"):
    """World + two hosts (ids split in halves) in one loop; returns (result, world, hosts)."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    n = sc.swarm.n
    cfg = agent_config(sc)
    groups = [list(range(0, n // 2)), list(range(n // 2, n))]
    host_filters = host_filters or [None, None]
    with Router([ep]):
        async with Transport(make_config("client", [ep])) as wtr:
            world = WorldServer(wtr, sc, run)
            world.start()
            trs = [Transport(make_config("client", [ep]), drop_filter=f) for f in host_filters]
            hosts, tasks = [], []
            for tr, ids in zip(trs, groups):
                tr.open()
                h = Host(tr, run)
                hosts.append(h)
                tasks.append(asyncio.create_task(h.serve([node_settings(cfg, run, i) for i in ids])))

            def progress(k, _total):
                if kill_host_at is not None and k == kill_host_at:
                    tasks[1].cancel()  # a crash: the actors stop and their session goes away
                    trs[1].close()
                if garbage_at is not None and k == garbage_at:
                    cell = proto.cell_of(res_q[0], sc.radio_range_m)
                    wtr.put(proto.nbr_key(run, cell, 1, "state"), b"\x93garbage")
                    wtr.put(proto.nbr_key(run, cell, 1, "state"), proto.encode(
                        proto.State(k, 1, [float("nan"), 0.0], [0.0, 0.0], None)))
                    wtr.put(proto.obs_key(run, 0), b"not msgpack at all")
                    wtr.put(proto.nbr_key(run, cell, 1, "nope"), proto.encode(
                        proto.State(k, 1, [0.0, 0.0], [0.0, 0.0], None)))   # a channel no feature registered

            res_q = [[8.0, 8.0]]
            world.progress = progress
            await world.wait_for_agents(20.0)
            res = await world.run()
            await world.stop_agents(timeout_s=5.0)
            res.extra.update(world.message_counts())
            for t in tasks:
                if not t.done():
                    await asyncio.wait_for(t, 10.0)
                elif not t.cancelled() and t.exception() is not None:
                    raise t.exception()
            for tr in trs:
                tr.close()
    return res, world, hosts


def test_lost_state_is_recovered_and_run_stays_exact():
    sc = load_scenario("ch2_sine", BASE + ["sim.steps=60", "process.recovery_after_s=0.2"])
    dropped = []

    def drop_first_two_states_of_agent_5(key: str) -> bool:
        if key.endswith("/5/state") and len(dropped) < 2:
            dropped.append(key)
            return True
        return False

    res, world, hosts = asyncio.run(_run_inproc(sc, host_filters=[drop_first_two_states_of_agent_5, None]))
    assert len(dropped) == 2
    assert res.extra["recovered"] >= 1
    assert res.extra["deadline_drops"] == 0
    batch = run_batch(sc)
    assert np.abs(batch.final_q - res.final_q).max() < 1e-9


def test_dead_node_is_dropped_and_the_run_goes_on():
    sc = load_scenario("ch2_sine", BASE + ["sim.steps=80", "process.round_deadline_s=5.0"])
    res, world, hosts = asyncio.run(_run_inproc(sc, kill_host_at=30))
    assert len(res.t_s) > 0 and res.recorder.rows[-1]["step"] == 80
    assert len(world.alive) == 4  # the killed host's 4 nodes vanished from liveliness
    survivors = hosts[0].nodes
    assert sum(n.dead_drops for n in survivors) + sum(n.deadline_drops for n in survivors) > 0
    assert all(n.tick == 79 for n in survivors)


def test_bad_payloads_are_counted_not_fatal():
    sc = load_scenario("ch2_sine", BASE + ["sim.steps=40"])
    res, world, hosts = asyncio.run(_run_inproc(sc, garbage_at=10))
    dropped = res.extra["dropped"]
    assert any(k.startswith("state:undecodable") for k in dropped), dropped
    assert any(k.startswith("state:nonfinite") for k in dropped), dropped
    assert any(k.startswith("obs:undecodable") for k in dropped), dropped
    assert any(k.startswith("nope:unknown_channel") for k in dropped), dropped
    assert res.extra["deadline_drops"] == 0
    assert np.abs(run_batch(sc).final_q - res.final_q).max() < 1e-9


def test_a_node_that_fails_to_start_is_a_clear_error():
    sc = load_scenario("ch2_sine", BASE + ["sim.steps=10", "process.startup_timeout_s=20"])
    with pytest.raises(LaunchError, match="exited with status 2"):
        run_processes(sc, agents_per_process=4, extra_agent_args=["--no-such-flag"])


def test_a_node_that_crashes_mid_run_is_a_clear_error(tmp_path, monkeypatch):
    """Every node raising at its first tick ends the run with an error that shows why: the end of
    a crashed node's own log (its traceback), which otherwise is gone with the run's temporary
    folder. The crash is injected into the launched processes only (``sitecustomize``)."""
    (tmp_path / "sitecustomize.py").write_text(
        "import os\n"
        "if os.environ.get('SWARM_LAUNCHER_PID'):\n"
        "    from agent.runtime import node\n"
        "    def finish(self, *args, **kw):\n"
        "        raise ZeroDivisionError('injected: the law blew up')\n"
        "    node.Node.finish = finish\n")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(tmp_path), os.environ.get("PYTHONPATH")) if p))
    monkeypatch.setenv("SWARM_AGENT_START", "exec")  # new interpreters (the fork server predates the patch)
    sc = load_scenario("ch2_sine", BASE + ["sim.steps=20", "process.round_deadline_s=5.0", "process.lease_ms=1000"])
    with pytest.raises(LaunchError) as err:
        run_processes(sc, agents_per_process=4)
    text = str(err.value)
    assert "every agent is gone" in text
    assert re.search(r"the agent process for ids [0-9,-]+ exited with status 1; the end of its log:", text), text
    assert "ZeroDivisionError: injected: the law blew up" in text, text


def test_lost_round_messages_are_recovered_round_by_round():
    """Multi-round protocol under injected loss: every 13th consensus message a host receives is
    dropped; the receivers ask the sender's history for that (tick, round) and the run stays exact
    (a recovery of the wrong round would change the trajectory)."""
    import agent.laws as registry

    name, overrides = registry.get_law("consensus_rendezvous").example
    sc = load_scenario(name, [*overrides, "swarm.n=8", "sim.steps=12", "control.consensus_rounds=5",
                              "process.recovery_after_s=0.05"])
    seen, dropped = [0, 0], [0, 0]

    def every_13th(host: int):
        def drop(key: str) -> bool:
            if not key.endswith("/consensus"):
                return False
            seen[host] += 1
            if seen[host] % 13 == 0:
                dropped[host] += 1
                return True
            return False
        return drop

    res, world, hosts = asyncio.run(_run_inproc(sc, host_filters=[every_13th(0), every_13th(1)]))
    assert sum(dropped) >= 10
    assert res.extra["recovered"] >= sum(dropped) // 2
    assert res.extra["deadline_drops"] == 0
    assert np.abs(run_batch(sc).final_q - res.final_q).max() < 1e-9
