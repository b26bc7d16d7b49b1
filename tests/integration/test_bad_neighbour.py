"""A "neighbour" that sends NaN, inf and huge positions, the wrong dimension, ticks from the future
and another agent's id, over a real Zenoh session (router on 127.0.0.1): every such state is
rejected at the nodes' decode edge with its reason, the commands stay finite and the run is the
batch engine's run exactly."""

from __future__ import annotations

import asyncio
import math

import msgspec
import numpy as np
import pytest

from agent import protocol as proto
from agent.config import node_settings
from agent.runtime.host import Host
from agent.runtime.transport import Transport, make_config
from world.engines.batch import run_batch
from world.engines.spawn import free_port
from world.engines.server import WorldServer
from world.net.router import Router
from world.scenario import load_scenario
from world.to_agent import agent_config

pytestmark = pytest.mark.integration

RUN = "badnbr"
LIAR = 1


def _bad_states(tick: int) -> list[tuple[int, bytes]]:
    """(key id, payload) of what the liar sends for ``tick``: each one invalid in one way."""
    def raw(*fields) -> bytes:
        return msgspec.msgpack.encode(["State", *fields])

    return [
        (LIAR, raw(tick, LIAR, [math.nan, 1.0], [0.0, 0.0], None)),
        (LIAR, raw(tick, LIAR, [1.0, 1.0], [math.inf, 0.0], None)),
        (LIAR, raw(tick, LIAR, [1e300, 1.0], [0.0, 0.0], None)),
        (LIAR, raw(tick, LIAR, [1.0], [0.0, 0.0], None)),
        (LIAR, raw(tick + 10, LIAR, [1.0, 1.0], [0.0, 0.0], None)),
        (LIAR, raw(tick, LIAR + 1, [2.0, 2.0], [0.0, 0.0], None)),     # agent 2's id on agent 1's key
        (LIAR, raw(tick, LIAR, [1.0, 1.0], [0.0, 0.0], [0, [math.nan, 0.0], [0.0, 0.0], tick, LIAR])),
    ]


async def _run(sc, start_lying_at: int):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    cfg = agent_config(sc)
    n = sc.swarm.n
    side = sc.radio_range_m
    box_lo, box_hi = np.array(sc.swarm.box_min_m), np.array(sc.swarm.box_max_m)
    cells = proto.cells_covering(((box_lo + box_hi) / 2).tolist(), float((box_hi - box_lo).max()), side)
    with Router([ep]):
        async with Transport(make_config("client", [ep])) as wtr, Transport(make_config("client", [ep])) as atr:
            world = WorldServer(wtr, sc, RUN)
            world.start()
            host = Host(atr, RUN)
            task = asyncio.create_task(host.serve([node_settings(cfg, RUN, i) for i in range(n)]))
            sent = [0]

            def progress(k: int, _total: int) -> None:
                if k >= start_lying_at:   # obs k (tick k) goes out right after this
                    for cell in cells:
                        for key_id, payload in _bad_states(k):
                            wtr.put(proto.nbr_key(RUN, cell, key_id, "state"), payload)
                            sent[0] += 1

            world.progress = progress
            await world.wait_for_agents(20.0)
            res = await world.run()
            await world.stop_agents(timeout_s=5.0)
            res.extra.update(world.message_counts())
            await asyncio.wait_for(task, 10.0)
    return res, world, host, sent[0]


def test_nan_and_lying_neighbour_states_are_rejected_and_commands_stay_finite():
    sc = load_scenario("ch2_sine", ["swarm.n=6", "swarm.box_max_m=[12.0, 12.0]", "sim.steps=40",
                                    "sim.record_every=10"])
    res, world, host, sent = asyncio.run(_run(sc, start_lying_at=5))
    assert sent > 0
    reasons: dict[str, int] = {}
    for node in host.nodes:
        for r, v in node.drops.by_reason.get("state", {}).items():
            reasons[r] = reasons.get(r, 0) + v
        assert node.drops.by_reason.get("cmd", {}).get("invalid_output", 0) == 0
        assert node.tick == sc.sim.steps - 1
    for want in ("nonfinite", "out_of_bounds", "wrong_dim", "future_tick", "spoofed_id"):
        assert reasons.get(want, 0) > 0, reasons
    assert "cmd" not in world.drops.by_reason  # every command the world got was valid
    assert all(math.isfinite(a) for c in world._latest_cmd.values() for a in c.accel_mps2)
    assert len(world._latest_cmd) == sc.swarm.n
    assert np.isfinite(res.final_q).all()
    # nothing the liar sent was used: the run is the batch engine's run
    assert np.abs(run_batch(sc).final_q - res.final_q).max() < 1e-9
