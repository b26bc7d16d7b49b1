"""Realtime clock: the world integrates at a fixed wall-clock rate, nodes act on each obs
with the freshest neighbour states heard within range, nobody waits for anybody."""

import pytest

from world.launch import run_processes
from world.scenario import load_scenario

pytestmark = pytest.mark.integration


def test_realtime_swarm_flocks_toward_the_target():
    sc = load_scenario("ch2_sine", ["swarm.n=12", "swarm.box_max_m=[20.0, 20.0]", "sim.clock='realtime'",
                                    "sim.realtime_hz=100.0", "sim.steps=300", "sim.dt_s=0.01",
                                    "sim.record_every=10", "control.law='multi_com'"])
    res = run_processes(sc, agents_per_process=6)
    rows = res.recorder.rows
    msgs = res.extra["messages"]
    # nobody waits for anybody: a node that falls behind acts on the newest obs (counted as
    # obs:overflow) instead of stalling the world, so most ticks still get a command
    assert msgs["sent"]["cmd"] > 0.5 * 12 * 300
    assert msgs["sent"]["cmd"] + res.extra["dropped"].get("obs:overflow", 0) <= 12 * 300 + 12
    assert msgs["received"]["state"] > 0
    assert rows[-1]["com_error"] < 0.6 * rows[0]["com_error"]
    assert res.recorder.summary()["collisions"] == 0
