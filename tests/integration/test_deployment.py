"""The deployment path: swarm-router, swarm-world and one `swarm-agent --id K` process per
node, each a separate program connected by explicit loopback endpoints."""

import json
import re
import subprocess
import sys

import pytest

from tests.conftest import free_port
from world.viz.viewer import rerun_cli

pytestmark = pytest.mark.integration

SET = ["--set", "swarm.n=3", "--set", "swarm.box_max_m=[10.0, 10.0]", "--set", "sim.steps=40",
       "--set", "sim.record_every=10"]


def _router_and_world(procs: list, ep: str, run: str, *world_args: str) -> subprocess.Popen:
    """Start swarm-router on ``ep`` and swarm-world (ch2_sine with SET) on it; both join ``procs``."""
    router = subprocess.Popen([sys.executable, "-m", "world.net.router", "--listen", ep],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    procs.append(router)
    assert "listening" in router.stdout.readline()
    world = subprocess.Popen([sys.executable, "-m", "world.cli.swarm_world", "--scenario", "ch2_sine", *SET,
                              "--connect", ep, "--run", run, *world_args],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs.append(world)
    return world


def test_router_world_and_single_node_agents(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    run = "deploytest"
    procs = []
    try:
        world = _router_and_world(procs, ep, run, "--out", str(tmp_path / "out"))
        # Agents 0 and 1 convert the scenario themselves; agent 2 runs from `swarm agent-config`'s
        # file alone: all three must run the same node.
        cfg = tmp_path / "agent.toml"
        subprocess.run([sys.executable, "-m", "world.cli.swarm", "agent-config", "ch2_sine", *SET, "--out", str(cfg)],
                       check=True, timeout=240)  # imports alone took over 60 s at load 30
        source = [["--scenario", "ch2_sine", *SET]] * 2 + [["--config", str(cfg)]]
        agents = [subprocess.Popen([sys.executable, "-m", "agent.cli", "--id", str(k), "--connect", ep,
                                    "--run", run, *source[k]],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k in range(3)]
        procs += agents
        _, err = world.communicate(timeout=90)
        assert world.returncode == 0, err
        assert re.search(r"^swarm-world: ch2_sine \[processes, multi_com\]: com_error_final [\d.]+ m, .*collisions \d+ "
                         r"pairs; 40 ticks in [\d.]+ s; results in ", err, re.M), err  # the run's line, at the end
        for k, a in enumerate(agents):
            _, aerr = a.communicate(timeout=20)
            assert a.returncode == 0
            # one line at the normal end, so a person at the robot knows it finished (issue 26)
            assert re.search(rf"^swarm-agent: agent {k} finished run 'deploytest': 40 ticks, [\d,]+ messages sent, "
                             r"[\d,]+ received, 0 dropped$", aerr, re.M), aerr
        doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
        assert doc["engine"] == "processes" and doc["agents"] == 3
        assert doc["provenance"]["overrides"] == SET[1::2]  # swarm-world --set, as swarm run records them
        assert doc["messages"]["sent"]["state"] == 3 * 40
        assert doc["stats_from_agents"] == 3
        rrd = tmp_path / "out" / "recording.rrd"  # swarm-world --out writes one, as every run does
        check = subprocess.run([*rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
        assert check.returncode == 0, check.stdout + check.stderr
        assert rrd.stat().st_size > 1000
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)


def test_agent_rejects_an_id_outside_the_swarm():
    out = subprocess.run([sys.executable, "-m", "agent.cli", "--id", "7", "--scenario", "ch2_sine", *SET],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "outside 0..2" in out.stderr and "Traceback" not in out.stderr


def test_handshake_refuses_an_agent_with_another_config(tmp_path):
    """Consistency across machines: agent 1 runs the scenario with another dt; both the world and
    that agent stop with one clear line naming the mismatch (no traceback, no silent wrong run)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    run = "mismatch"
    procs = []
    try:
        world = _router_and_world(procs, ep, run)
        extra = [[], ["--set", "sim.dt_s=0.05"], []]
        agents = [subprocess.Popen([sys.executable, "-m", "agent.cli", "--id", str(k), "--connect", ep, "--run", run,
                                    "--scenario", "ch2_sine", *SET, *extra[k]],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k in range(3)]
        procs += agents
        _, err = world.communicate(timeout=90)
        assert world.returncode == 1, err
        assert "Traceback" not in err
        line = [ln for ln in err.splitlines() if "error" in ln]
        assert len(line) == 1 and "agents [1] do not run what this world runs" in line[0] \
            and "agent config hash" in line[0], err
        assert "(dt_s = 0.002 here, 0.05 at agent 1)" in line[0], err  # the key that differs, both values
        _, aerr = agents[1].communicate(timeout=30)
        assert agents[1].returncode == 3, aerr
        assert "swarm-agent: error: agent 1: agent config hash" in aerr and "Traceback" not in aerr
        assert "(dt_s = 0.05 here, 0.002 at the world)" in aerr, aerr
        assert aerr.count("agent config hash") == 1, aerr  # once, not a log line and an error line
        for k in (0, 2):  # the others were told to stop
            agents[k].wait(timeout=30)
            assert agents[k].returncode == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
