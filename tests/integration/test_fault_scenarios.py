"""``[[faults]]`` on the processes engine (real agent processes, a real router on loopback):
kill -9 of 10% of a 50-agent swarm, a frozen agent, a radio cut, a world and a router restart.
Node actors are packed several per process (``process.agents_per_process``) to keep it cheap."""

from __future__ import annotations

import numpy as np
import pytest

from world.engines.batch import run_batch
from world.engines.launch import run_processes
from world.sim.metrics import connectivity
from world.runs.output import metrics_document
from world.scenario import flocking_params, load_scenario

pytestmark = [pytest.mark.integration, pytest.mark.timeout(300)]

SMALL = ["swarm.n=8", "swarm.box_max_m=[16.0, 16.0]", "sim.record_every=10", "process.agents_per_process=4"]


def _faults(*entries: str) -> str:
    return f"faults=[{', '.join(entries)}]"


def test_kill9_of_a_tenth_of_50_agents_survivors_reconnect_and_deaths_are_reported():
    # A square lattice d = 7.5 m apart (r = 9 m): connected from the start (cheap: no forming phase).
    sc = load_scenario("ch2_sine", ["swarm.n=50", "swarm.init='grid'", "swarm.box_max_m=[52.5, 52.5]",
                                    "sim.steps=200", "sim.record_every=10", "process.agents_per_process=10",
                                    _faults('{kind = "kill", at_s = 0.1, fraction = 0.1}')])
    res = run_processes(sc)
    doc = metrics_document(res)
    assert doc["complete"] is True and res.recorder.rows[-1]["step"] == 200  # the run went on to the end
    deaths = doc["deaths"]
    killed = doc["faults"]["injected"][0]["ids"]
    assert len(killed) == 5
    assert [d["id"] for d in deaths] == killed
    assert all(d["t_s"] == pytest.approx(0.1) and "SIGKILL" in d["cause"] for d in deaths)
    f = doc["faults"]
    assert f["survivors"] == 45 and f["after_t_s"] == pytest.approx(0.1)
    assert f["reconnect_s"] is not None and f["reconnect_s"] <= 2.0
    # Recomputed from the recorded positions: C = 1 among the survivors at reconnect time.
    alive = np.array([i for i in range(50) if i not in killed])
    k = next(k for k, t in enumerate(res.t_s) if t >= 0.1 + f["reconnect_s"] - 1e-9)
    assert connectivity(res.positions[k][alive], flocking_params(sc).r_m) == 1.0
    err = [np.linalg.norm(res.positions[k][alive].mean(axis=0) - np.asarray(res.targets[k][0]))
           for k, t in enumerate(res.t_s) if t >= 0.1 - 1e-9]
    assert f["survivors_com_error_mean"] == pytest.approx(np.mean(err), rel=1e-6)
    assert f["messages_lost"]["total"] >= 0
    assert len(res.extra["lost_agents"]) == 5


def test_a_frozen_agent_is_dropped_then_readmitted_or_reported():
    sc = load_scenario("ch2_sine", [*SMALL, "sim.steps=400", "process.lease_ms=1000",
                                    _faults('{kind = "freeze", at_s = 0.1, duration_s = 0.2, ids = [6, 7]}')])
    res = run_processes(sc)
    doc = metrics_document(res)
    assert res.recorder.rows[-1]["step"] == 400
    frozen = [d for d in doc["deaths"] if d["id"] in (6, 7)]
    assert [d["id"] for d in frozen] == [6, 7], doc["deaths"]  # dropped: their lease ran out while frozen
    for d in frozen:
        assert "frozen (SIGSTOP)" in d["cause"]
        assert d["t_s"] >= 0.1 - 1e-9
        if "readmitted_t_s" in d:  # back after SIGCONT (at t = 0.3 s)
            assert d["readmitted_t_s"] >= 0.3 - 1e-9
    assert [e["action"] for e in doc["faults"]["injected"]] == ["start", "end"]


def test_a_radio_cut_equals_the_batch_engine_with_the_same_partition():
    """The cut edits the world's link sets as [[radio.partitions]] does: the same trajectory."""
    base = [*SMALL, "sim.steps=120"]
    cut = load_scenario("ch2_sine", [*base, _faults('{kind = "radio_cut", at_s = 0.04, duration_s = 0.1, '
                                                    'groups = [[0, 1, 2, 3]]}')])
    part = load_scenario("ch2_sine", [*base, "radio.partitions=[{start_s = 0.04, end_s = 0.14, ids = [0, 1, 2, 3]}]"])
    res = run_processes(cut)
    ref = run_batch(part)
    assert np.abs(ref.final_q - res.final_q).max() < 1e-9
    assert np.abs(run_batch(load_scenario("ch2_sine", base)).final_q - res.final_q).max() > 1e-6  # it did cut
    assert metrics_document(res)["deaths"] == []


@pytest.mark.parametrize("kind", ["restart_router", "restart_world"])
def test_a_restart_mid_run_reconnects_and_the_run_completes(kind):
    sc = load_scenario("ch2_sine", [*SMALL, "sim.steps=150", _faults(f'{{kind = "{kind}", at_s = 0.1}}')])
    res = run_processes(sc)
    doc = metrics_document(res)
    assert res.recorder.rows[-1]["step"] == 150
    assert doc["deaths"] == [] and doc["faults"]["injected"][0]["kind"] == kind
    assert doc["faults"]["survivors"] == 8
    # Nothing was lost for good: the exact batch trajectory (messages in flight are recovered).
    assert np.abs(run_batch(load_scenario("ch2_sine", [*SMALL, "sim.steps=150"])).final_q - res.final_q).max() < 1e-9
