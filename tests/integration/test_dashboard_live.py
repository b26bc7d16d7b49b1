"""`swarm dashboard --connect`: a separate Zenoh client logs a live run's truth and beliefs."""

import asyncio

import pytest

from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from world.viz.dashboard import open_dashboard, watch_live
from world.scenario import load_scenario


@pytest.mark.integration
async def test_live_dashboard_logs_truth_and_beliefs_until_the_world_stops(router, tmp_path):
    sc = load_scenario("ch2_sine", ["swarm.n=3"])
    dash = open_dashboard(sc, tmp_path / "recording.rrd")
    watcher = asyncio.create_task(watch_live([router], "live1", sc, dash, duration_s=20.0))
    async with Transport(make_config("client", [router])) as tr:
        await asyncio.sleep(1.0)  # the watcher's subscriptions reach the router
        for k in range(5):
            q = [[float(i * 7 + k), 1.0] for i in range(3)]
            tr.put(proto.truth_key("live1"), proto.encode(proto.Truth(k, 0.002 * k, [0, 1, 2], q, [[0.0, 0.0]] * 3,
                                                                      [[50.0, 295.0, 35.0, 0.0]],
                                                                      [[80.0 - k, 0.0, -40.0, 0.0]])))
            tr.put(proto.belief_key("live1", 1), proto.encode(proto.Belief(k, 1, [7.0, 1.0], 2, None, 0, {"d_i": 7.5})))
            await asyncio.sleep(0.05)
        tr.put(proto.ctl_key("live1"), proto.encode(proto.Control("stop", -1)))
        frames = await asyncio.wait_for(watcher, timeout=20.0)
    dash.close()
    assert frames == 5
    assert (tmp_path / "recording.rrd").stat().st_size > 1000

