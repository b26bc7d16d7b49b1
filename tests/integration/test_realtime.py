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
    # 300 ticks at 100 Hz: about 3 s of wall time, never stalled by a lockstep barrier
    assert res.wall_s < 3.0 * 2.5
    msgs = res.extra["messages"]
    assert msgs["sent"]["cmd"] > 0.8 * 12 * 300   # nodes kept up with the obs rate
    assert msgs["received"]["state"] > 0
    assert rows[-1]["com_error"] < 0.6 * rows[0]["com_error"]
    assert res.recorder.summary()["collisions"] == 0
