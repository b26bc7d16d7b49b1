"""No false deaths under load: with both cores kept busy by other processes, a run whose agents are
all healthy reports nobody lost, and a kill -9 is still reported, at the tick it happened, by a
world whose loss confirmation (``process.loss_confirm_s``) is shorter than the lease."""

import pytest

from world.engines.launch import run_processes
from world.runs.output import metrics_document
from world.scenario import load_scenario

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]

LEASE_MS = 2000
BASE = ["swarm.n=6", "swarm.box_max_m=[12.0, 12.0]", "sim.record_every=10", "process.agents_per_process=1",
        f"process.lease_ms={LEASE_MS}", "process.round_deadline_s=30"]


def test_loss_under_load_a_healthy_run_loses_nobody_and_a_kill_is_reported(busy_cores):
    assert busy_cores == 2
    healthy = metrics_document(run_processes(load_scenario("ch2_sine", [*BASE, "sim.steps=300"])))
    assert healthy["complete"] is True and healthy["deaths"] == [], healthy["deaths"]
    assert "lost_agents" not in healthy and healthy["deadline_drops"] == 0
    assert healthy["stats_from_agents"] == 6 and healthy["messages"]["sent"]["state"] == 6 * 300

    sc = load_scenario("ch2_sine", [*BASE, "sim.steps=300", 'faults=[{kind = "kill", at_s = 0.2, ids = [4]}]'])
    assert sc.process.loss_confirm_s < LEASE_MS / 1000
    killed = metrics_document(run_processes(sc))
    assert killed["complete"] is True
    assert [(d["id"], d["t_s"]) for d in killed["deaths"]] == [(4, pytest.approx(0.2))], killed["deaths"]
    assert "SIGKILL" in killed["deaths"][0]["cause"] and "readmitted_t_s" not in killed["deaths"][0]
    assert killed["lost_agents"] == {"4": 100}
    print(f"\nloss under load: healthy {healthy['wall_s']} s, blips {healthy.get('liveliness_blips', {})}; "
          f"killed run {killed['wall_s']} s, deaths {killed['deaths']}, blips {killed.get('liveliness_blips', {})}")
