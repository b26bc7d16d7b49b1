"""Realtime clock: the world integrates at a fixed wall-clock rate, nodes act on each obs
with the freshest neighbour states heard within range, nobody waits for anybody."""

import pytest

from world.engines.launch import run_processes
from world.scenario import load_scenario

pytestmark = pytest.mark.integration


# Realtime acts on commands computed from slightly older states (one or more ticks of latency).
# With the dissertation's stiff lattice gains (c1_alpha = 1500) that delay destabilises the
# flock at dt = 0.01 s (measured: CoM error ratios 0.15 .. 2.9 over six runs), so the test runs
# the physics at dt = 0.002 s, where it is stable. The clock runs at 50 Hz: at 100 Hz, with
# both cores busy (the busy_cores fixture, as on CI), 12 nodes in two processes cannot keep up
# (measured: 918 and 204 of 4800 obs skipped, a collision, CoM error ratio 0.95 and 0.80);
# at 50 Hz under the same load every obs got its command (0 skipped, ratios 0.65 and 0.55).
RT = ["swarm.n=12", "swarm.box_max_m=[20.0, 20.0]", "sim.clock='realtime'", "sim.realtime_hz=50.0",
      "sim.steps=400", "sim.dt_s=0.002", "sim.record_every=10", "control.law='multi_com'",
      "targets.0.offset_m=[40.0, 40.0]", "targets.0.velocity_mps=[0.0, 0.0]", "targets.0.amplitude_m=[0.0, 0.0]"]


def test_realtime_swarm_flocks_toward_the_target(busy_cores):
    sc = load_scenario("ch2_sine", RT)
    res = run_processes(sc, agents_per_process=6)
    rows = res.recorder.rows
    msgs = res.extra["messages"]
    # nobody waits for anybody: a node that falls behind acts on the newest obs (counted as
    # obs:overflow) instead of stalling the world, so most ticks still get a command
    assert msgs["sent"]["cmd"] > 0.5 * 12 * 400
    assert msgs["sent"]["cmd"] + res.extra["dropped"].get("obs:overflow", 0) <= 12 * 400 + 12
    assert msgs["received"]["state"] > 0
    # measured 0.56 .. 0.66 (lockstep batch engine, same scenario: 0.53)
    assert rows[-1]["com_error"] < 0.8 * rows[0]["com_error"]
    assert res.recorder.summary()["collisions"] == 0


def test_realtime_nodes_apply_the_radio_loss_to_inbound_messages(busy_cores):
    """The same radio.loss works on a real network: in realtime the node drops inbound
    neighbour messages itself (lockstep shapes the world's link set instead)."""
    sc = load_scenario("ch2_sine", ["swarm.n=8", "swarm.box_max_m=[15.0, 15.0]", "sim.clock='realtime'",
                                    "sim.realtime_hz=100.0", "sim.steps=200", "sim.dt_s=0.01",
                                    "sim.record_every=20", "radio.loss=0.5"])
    res = run_processes(sc, agents_per_process=4)
    lost = res.extra["dropped"].get("state:radio_loss", 0)
    kept = res.extra["messages"]["received"].get("state", 0)
    total = lost + kept
    # How many states arrive depends on how fast the nodes run (a starved node acts on fewer
    # obs): ~3000 on a quiet 2-core machine, 268 measured while both cores were busy. The
    # check is statistical in whatever total arrived.
    assert total > 150
    # binomial(total, 0.5): 5 standard deviations
    assert abs(lost / total - 0.5) < 5 * (0.25 / total) ** 0.5
