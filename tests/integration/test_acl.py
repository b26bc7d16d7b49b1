"""Security: mutual TLS and the router's access control (`swarm certs`, `swarm-router --tls`).

Every check here looks at the router's decision, not at silence: a denied put must be missing at
a legitimate subscriber of the same key that does receive the allowed puts, and a denied read is
missing at the intruder while an allowed reader of the same key receives it."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time

import msgspec
import numpy as np
import pytest
import zenoh

from agent.runtime.transport import make_config, tls_files
from tests.conftest import free_port
from world.net.certs import acl_config, make_certs
from world.engines.launch import run_processes
from world.engines.server import serve_world
from world.net.router import Router
from world.scenario import load_scenario
from world.to_agent import agent_config

pytestmark = pytest.mark.integration

RUN = "sec"


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    make_certs(d, 6)
    return d


def _session(certs, ep, identity):
    return zenoh.open(make_config("client", [ep], tls=tls_files(str(certs), identity)))


class Inbox:
    def __init__(self):
        self.got: list[tuple[str, bytes]] = []

    def __call__(self, sample):
        self.got.append((str(sample.key_expr), sample.payload.to_bytes()))


def _wait_for(cond, timeout=10.0):
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.05)
    return cond()


def test_acl_session_without_a_certificate_is_refused(certs, tmp_path):
    ep = f"tls/localhost:{free_port()}"
    other = tmp_path / "other"
    make_certs(other, 1)  # a certificate from another CA
    with Router([ep], tls_dir=str(certs)):
        c = make_config("client", [ep])  # trusts the router's CA but shows no certificate
        c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(certs / "ca.crt")))
        with pytest.raises(zenoh.ZError):
            zenoh.open(c)
        ca, cert, key = tls_files(str(other), "agent-0")
        with pytest.raises(zenoh.ZError):  # a certificate, but not signed by this swarm's CA
            zenoh.open(make_config("client", [ep], tls=(str(certs / "ca.crt"), cert, key)))
        with pytest.raises(zenoh.ZError):  # plain TCP to a TLS port
            zenoh.open(make_config("client", [ep.replace("tls/localhost", "tcp/127.0.0.1")]))
        s = _session(certs, ep, "agent-0")  # the swarm's own certificate gets in
        s.close()
    # The CLI: a missing certificate is one line, no traceback.
    out = subprocess.run([sys.executable, "-m", "agent.cli", "--id", "9", "--tls", str(certs), "--scenario", "ch2_sine",
                          "--set", "swarm.n=10", "--connect", ep], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "agent-9.crt not found" in out.stderr and "Traceback" not in out.stderr


def test_acl_agent_3_cannot_act_as_agent_4_nor_read_the_truth(certs):
    ep = f"tls/localhost:{free_port()}"
    with Router([ep], tls_dir=str(certs)):
        world, a3, a4, dash = (_session(certs, ep, n) for n in ("world", "agent-3", "agent-4", "dashboard"))
        try:
            w_cmd, a3_truth, a3_obs4, a3_all, a4_obs, d_truth, a4_hist = (Inbox() for _ in range(7))
            subs = [world.declare_subscriber(f"swarm/{RUN}/agent/*/cmd", w_cmd),
                    a3.declare_subscriber(f"swarm/{RUN}/world/truth", a3_truth),
                    a3.declare_subscriber(f"swarm/{RUN}/agent/4/obs", a3_obs4),
                    a3.declare_subscriber("swarm/**", a3_all),
                    a4.declare_subscriber(f"swarm/{RUN}/agent/4/obs", a4_obs),
                    dash.declare_subscriber(f"swarm/{RUN}/world/truth", d_truth)]
            q4 = a4.declare_queryable(f"swarm/{RUN}/hist/4/**", lambda q: q.reply(q.key_expr, b"hist-of-4"))
            q3_fake = a3.declare_queryable(f"swarm/{RUN}/hist/4/**", lambda q: q.reply(q.key_expr, b"forged-by-3"))
            time.sleep(1.0)
            for i in range(3):
                world.put(f"swarm/{RUN}/world/truth", b"truth")
                world.put(f"swarm/{RUN}/agent/4/obs", b"obs-4")
                a3.put(f"swarm/{RUN}/agent/4/cmd", b"forged-by-3")
                a4.put(f"swarm/{RUN}/agent/4/cmd", b"from-4")
                a3.put(f"swarm/{RUN}/agent/3/cmd", b"from-3")
                a3.put(f"swarm/{RUN}/world/truth", b"forged-truth")
            assert _wait_for(lambda: len(w_cmd.got) >= 6 and len(d_truth.got) >= 3 and len(a4_obs.got) >= 3)
            time.sleep(0.5)
            # Publishing as agent 4 is denied at the router; the world hears both agents' own cmds.
            assert sorted(set(w_cmd.got)) == [(f"swarm/{RUN}/agent/3/cmd", b"from-3"),
                                              (f"swarm/{RUN}/agent/4/cmd", b"from-4")]
            # Reading the truth or another agent's obs is denied; the allowed readers receive them.
            # (A session hands its own puts to its own subscribers without the router: agent 3 sees
            # only what it sent itself.)
            own = {b"forged-by-3", b"from-3", b"forged-truth"}
            assert a3_obs4.got == []
            assert {p for _, p in a3_truth.got} <= own and {p for _, p in a3_all.got} <= own
            assert set(d_truth.got) == {(f"swarm/{RUN}/world/truth", b"truth")}  # not the forged one
            assert set(a4_obs.got) == {(f"swarm/{RUN}/agent/4/obs", b"obs-4")}
            # History: the world's recovery query reaches agent 4's queryable, not agent 3's forgery.
            replies = [r.ok.payload.to_bytes() for r in world.get(f"swarm/{RUN}/hist/4/cmd/7/0", timeout=3.0)
                       if r.ok is not None]
            assert replies == [b"hist-of-4"]
            for e in [*subs, q4, q3_fake]:
                e.undeclare()
        finally:
            for s in (world, a3, a4, dash):
                s.close()


def test_acl_rules_give_each_agent_only_its_own_keys():
    acl = acl_config([0, 1])
    assert acl["default_permission"] == "deny"
    by_id = {r["id"]: r for r in acl["rules"]}
    pol = {p["id"]: p for p in acl["policies"]}
    puts = [k for rid in pol["agent-1"]["rules"] for r in [by_id[rid]] if "put" in r["messages"]
            and r["flows"] == ["ingress"] for k in r["key_exprs"]]
    assert puts and all("/1/" in k or k.endswith("/1") for k in puts), puts
    assert not any("truth" in k for rid in pol["agent-1"]["rules"] for k in by_id[rid]["key_exprs"])


SC = ["swarm.n=5", "swarm.box_max_m=[10.0, 10.0]", "sim.steps=60", "sim.record_every=5"]


def test_acl_full_run_under_mtls_gives_the_same_trajectories(certs, tmp_path):
    sc = load_scenario("ch2_sine", SC)
    plain = run_processes(sc)
    ep = f"tls/localhost:{free_port()}"
    spec = tmp_path / "agent.msgpack"
    spec.write_bytes(msgspec.msgpack.encode(agent_config(sc)))
    procs = []
    try:
        router = subprocess.Popen([sys.executable, "-m", "world.net.router", "--tls", str(certs), "--listen", ep],
                                  stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        procs.append(router)
        assert "listening" in router.stdout.readline()
        procs += [subprocess.Popen([sys.executable, "-m", "agent.cli", "--id", str(k), "--tls", str(certs),
                                    "--connect", ep, "--run", RUN, "--config", str(spec)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                  for k in range(sc.swarm.n)]
        secured = asyncio.run(serve_world([ep], sc, RUN, config=make_config(
            "client", [ep], tls=tls_files(str(certs), "world"))))
        for p in procs[1:]:
            _, err = p.communicate(timeout=30)
            assert p.returncode == 0, err
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
    assert len(secured.positions) == len(plain.positions) == sc.sim.steps // 5 + 1
    for a, b in zip(secured.positions, plain.positions):
        assert np.array_equal(a, b)
    assert secured.extra["messages"]["sent"] == plain.extra["messages"]["sent"]  # received: cell timing varies
    assert secured.extra["deadline_drops"] == 0 and secured.extra["dropped"] == {}
