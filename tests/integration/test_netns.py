"""Many hosts without Docker: a router host, a world host and 3 agent hosts, each a Linux network
namespace with its own address on a private test link (198.18.0.0/15, the benchmarking range,
only inside the namespaces), then one agent host's link cut mid-run.

Star of veth pairs, all created inside the namespaces (the host's own interfaces and routes are
never touched): link i joins the router namespace (198.18.i.1) to host i (198.18.i.2). Needs
root and `ip netns`; skipped otherwise."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from tests.integration.netns import Hosts, netns_ok, stop_all

pytestmark = pytest.mark.integration

PY = sys.executable
N_HOSTS = 3
PER_HOST = 2
STEPS = 300
SET = ["--set", f"swarm.n={N_HOSTS * PER_HOST}", "--set", "swarm.box_max_m=[12.0, 12.0]",
       "--set", f"sim.steps={STEPS}", "--set", "sim.record_every=10", "--set", "process.round_deadline_s=30"]
LEASE = ["--lease-ms", "2000"]


@pytest.fixture
def hosts():
    why = netns_ok()
    if why:
        pytest.skip(why)
    h = Hosts()
    try:
        yield h
    finally:
        h.down()


def _wait_for(pred, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return False


def test_netns_hosts_run_and_survive_a_cut_link(hosts, tmp_path):
    agents_hosts = [f"a{k}" for k in range(N_HOSTS)]
    hosts.up(["w", *agents_hosts])
    listen = [a for role in ["w", *agents_hosts] for a in ("--listen", f"tcp/{hosts.addr[role][0]}:7447")]
    procs: list[subprocess.Popen] = []
    logs = {}

    def log(name):
        logs[name] = open(tmp_path / f"{name}.log", "w+")
        return logs[name]

    try:
        # The router's output goes to a file, never to a pipe nobody reads after its first line
        # (a full pipe would stall the router's logging, and with it the router).
        router = hosts.run("r", [PY, "-m", "world.net.router", *listen, *LEASE], stdout=log("router"),
                           stderr=subprocess.STDOUT)
        procs.append(router)
        assert _wait_for(lambda: "listening" in (tmp_path / "router.log").read_text(), 60), \
            (tmp_path / "router.log").read_text()
        out = tmp_path / "out"
        world = hosts.run("w", [PY, "-m", "world.cli.swarm_world", "--scenario", "ch2_sine", *SET, "--run", "netns",
                                "--connect", f"tcp/{hosts.addr['w'][0]}:7447", "--out", str(out), "--progress",
                                *LEASE], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        procs.append(world)
        agents = {}
        for h, role in enumerate(agents_hosts):
            for j in range(PER_HOST):
                k = h * PER_HOST + j
                agents[k] = hosts.run(role, [PY, "-m", "agent.cli", "--id", str(k), "--scenario", "ch2_sine", *SET,
                                             "--run", "netns", "--connect", f"tcp/{hosts.addr[role][0]}:7447", *LEASE],
                                      stdout=log(f"agent-{k}"), stderr=subprocess.STDOUT)
                procs.append(agents[k])
        # Cut agent host a2's link once the run is well under way.
        cut_role, cut_ids = agents_hosts[-1], [k for k in agents if k // PER_HOST == N_HOSTS - 1]
        err_lines = []
        log("world")
        t_cut = None
        deadline = time.monotonic() + 300
        for line in world.stderr:
            err_lines.append(line)
            logs["world"].write(f"{time.monotonic():.3f} {line}")
            if t_cut is None and line.startswith("swarm-world: tick") and int(line.split()[2].split("/")[0]) >= STEPS // 4:
                hosts.cut(cut_role)
                t_cut = time.monotonic()
            assert time.monotonic() < deadline, "".join(err_lines)
        world.wait(timeout=60)
        err = "".join(err_lines)
        assert world.returncode == 0, err
        assert t_cut is not None, err
        doc = json.loads((out / "metrics.json").read_text())
        # The loss is reported: the world logged it and metrics.json names the lost agents.
        assert sorted(int(j) for j in doc["lost_agents"]) == cut_ids, doc.get("lost_agents")
        lost_at = list(doc["lost_agents"].values())
        assert all(STEPS // 4 <= t < STEPS for t in lost_at), lost_at
        assert all(f"agent {j} lost at tick" in err for j in cut_ids), err
        # The survivors went on to the end of the run and reported at the stop.
        survivors = [k for k in agents if k not in cut_ids]
        for k in survivors:
            agents[k].wait(timeout=60)
            assert agents[k].returncode == 0, (tmp_path / f"agent-{k}.log").read_text()
        assert doc["messages"]["sent"]["state"] >= len(survivors) * STEPS
        assert f"swarm-world: tick {STEPS}/{STEPS}" in err
        print(f"\nnetns: cut {cut_role} (agents {cut_ids}) at ticks {lost_at}; {len(survivors)} survivors ran "
              f"{STEPS} ticks; wall {doc['wall_s']} s; deadline drops {doc['deadline_drops']}; "
              f"lost reported {doc['lost_agents']}")
    finally:
        stop_all(procs)
        for f in logs.values():
            f.close()
