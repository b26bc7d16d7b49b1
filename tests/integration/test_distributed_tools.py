"""`swarm-agent` and `swarm-world` as a user starts them by hand (real processes, loopback):
no router yet, a world that is not there yet, an agent killed mid-run, a swarm of another size."""

from __future__ import annotations

import json
import signal
import sys
import time

import pytest

from tests.conftest import ChildProc, free_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

SMALL = ["--set", "swarm.box_max_m=[16.0, 16.0]", "--set", "sim.record_every=20"]


def _agent(*args: str) -> ChildProc:
    return ChildProc(sys.executable, "-m", "agent.cli", *args)


def _world(*args: str) -> ChildProc:
    return ChildProc(sys.executable, "-m", "world.cli.swarm_world", *args)


@pytest.mark.parametrize("tool", ["agent", "world"])
def test_no_router_is_one_line_then_a_clear_error_after_the_timeout(tool):
    ep = f"tcp/127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    p = (_agent("--id", "0", "--scenario", "ch2_sine", "--connect", ep, "--connect-timeout", "2") if tool == "agent"
         else _world("--scenario", "ch2_sine", "--connect", ep, "--connect-timeout", "2"))
    rc = p.finish()
    took = time.monotonic() - t0
    assert rc == 1, p.text
    assert "Traceback" not in p.text
    lines = [ln for ln in p.text.splitlines() if ln.strip()]
    retry = [ln for ln in lines if "retrying for up to 2 s" in ln]
    errors = [ln for ln in lines if ": error:" in ln]
    assert len(retry) == 1 and len(errors) == 1, p.text
    assert f"no Zenoh router accepted this session on {ep} within 2 s" in errors[0]
    assert "swarm-router" in errors[0]  # says what to do
    assert took >= 2.0


def test_agent_waits_for_the_router_then_says_what_it_waits_for():
    from world.net.router import Router

    ep = f"tcp/127.0.0.1:{free_port()}"
    p = _agent("--ids", "0-1", "--scenario", "ch2_sine", "--set", "swarm.n=2", "--connect", ep, "--run", "lab",
               "--connect-timeout", "60")
    p.wait_for("no router on")
    time.sleep(1.0)
    with Router([ep]):
        p.wait_for("waiting for the world on run 'lab'")
        assert "connected to " + ep in p.text
        assert "its first observation on swarm/lab/agent/0/obs" in p.text  # what exactly it waits for
        p.pr.send_signal(signal.SIGTERM)
        assert p.finish() == 0, p.text
    assert "Traceback" not in p.text


def test_world_names_an_agent_killed_mid_run_and_reports_it(router, tmp_path):
    run, out = "kill9", tmp_path / "out"
    sc = ["--scenario", "ch2_sine", "--set", "swarm.n=8", *SMALL, "--set", "sim.steps=20000"]
    world = _world(*sc, "--connect", router, "--run", run, "--out", str(out), "--progress")
    keep = _agent("--ids", "0-3", *sc[:2], *sc[2:], "--connect", router, "--run", run)
    doomed = _agent("--ids", "4-7", *sc[:2], *sc[2:], "--connect", router, "--run", run)
    try:
        world.wait_for("swarm-world: tick 1000/20000", timeout_s=150)
        doomed.pr.send_signal(signal.SIGKILL)
        world.wait_for("agent 7 lost at tick", timeout_s=20)  # as soon as it happens, naming it
        # The world goes on without them; stop it (SIGINT) and keep what was done.
        world.pr.send_signal(signal.SIGINT)
        assert world.finish() == 130, world.text
    finally:
        for p in (world, keep, doomed):
            if p.pr.poll() is None:
                p.pr.kill()
        keep.finish()
        doomed.finish()
    for j in range(4, 8):
        assert f"agent {j} lost at tick" in world.text
    assert "4 of 8 agents died during the run: agent 4 at t = " in world.text
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["complete"] is False and doc["reason"] == "interrupted (SIGINT)"


def test_agents_of_another_swarm_size_are_refused(router):
    run = "mismatch"
    stranger = _agent("--ids", "4-4", "--scenario", "ch2_sine", "--set", "swarm.n=30", *SMALL, "--connect", router,
                      "--run", run)
    stranger.wait_for("waiting for the world on run 'mismatch'")
    world = _world("--scenario", "ch2_sine", "--set", "swarm.n=4", *SMALL, "--set", "sim.steps=50",
                   "--connect", router, "--run", run)
    agents = _agent("--ids", "0-3", "--scenario", "ch2_sine", "--set", "swarm.n=30", *SMALL, "--connect", router,
                    "--run", run)
    try:
        assert world.finish(120) == 1, world.text
        assert agents.finish(30) == 3, agents.text
    finally:
        stranger.pr.send_signal(signal.SIGTERM)
        stranger.finish(30)
    assert "do not run what this world runs: agent config hash" in world.text
    assert "same scenario with the same --set overrides" in world.text
    assert "an agent with id 4 joined run 'mismatch', but this world's swarm has n = 4" in world.text
    assert "swarm-agent: error: agent 0: agent config hash" in agents.text
    assert "Traceback" not in world.text + agents.text


def test_a_router_that_refuses_the_session_is_an_error_at_once_not_after_the_timeout(tmp_path):
    # Plain TCP to a TLS router: the port answers, the session is refused; no waiting helps.
    from world.net.certs import make_certs
    from world.net.router import Router

    make_certs(tmp_path, 1)
    port = free_port()
    with Router([f"tls/localhost:{port}"], tls_dir=str(tmp_path)):
        ep = f"tcp/127.0.0.1:{port}"
        t0 = time.monotonic()
        p = _agent("--id", "0", "--scenario", "ch2_sine", "--connect", ep, "--connect-timeout", "120")
        rc = p.finish()
        took = time.monotonic() - t0
    assert rc == 1 and "Traceback" not in p.text, p.text
    errors = [ln for ln in p.text.splitlines() if ": error:" in ln]
    assert len(errors) == 1 and f"a router listens on {ep} but refused this session" in errors[0], p.text
    assert "tls/ vs tcp/" in errors[0]  # says what to check
    assert took < 60  # three quick refusals, not the 120 s connect timeout
