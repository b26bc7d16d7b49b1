"""The router's Zenoh configuration (world/net/router.py, agent/runtime/transport.py): session
limits for hundreds of nodes, mutual TLS on the links a chained router opens itself, and what
keeps a cut peer from freezing the router (its threads, its BLOCK wait)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from agent.runtime.transport import make_config
from world.engines.spawn import free_port
from world.net.certs import ROUTER_MESSAGES, acl_config
from world.net.router import ACCEPT_PENDING, MAX_SESSIONS, RX_THREADS, Router, block_wait_us

TLS = ("/c/ca.crt", "/c/router.crt", "/c/router.key")


def _get(cfg, key):
    return json.loads(cfg.get_json(key))


def test_every_router_allows_ten_thousand_sessions_and_handshakes():
    r = Router(["tcp/127.0.0.1:1"], connect=["tcp/127.0.0.1:2"])
    assert _get(r._config, "transport/unicast/max_sessions") == MAX_SESSIONS == 10000
    assert _get(r._config, "transport/unicast/accept_pending") == ACCEPT_PENDING == 10000
    assert _get(r._config, "connect/endpoints") == ["tcp/127.0.0.1:2"]


def test_a_chained_router_presents_its_certificate_on_the_link_it_opens():
    chained = make_config("router", ["tls/core:7447"], ["tls/localhost:7448"], tls=TLS)
    assert _get(chained, "transport/link/tls/listen_certificate") == TLS[1]
    assert _get(chained, "transport/link/tls/connect_certificate") == TLS[1]
    assert _get(chained, "transport/link/tls/connect_private_key") == TLS[2]
    assert _get(chained, "transport/link/tls/verify_name_on_connect") is True
    alone = make_config("router", [], ["tls/localhost:7448"], tls=TLS)
    assert _get(alone, "transport/link/tls/listen_certificate") == TLS[1]
    assert _get(alone, "transport/link/tls/connect_certificate") is None
    client = make_config("client", ["tls/localhost:7448"], tls=("/c/ca.crt", "/c/agent-1.crt", "/c/agent-1.key"))
    assert _get(client, "transport/link/tls/connect_certificate") == "/c/agent-1.crt"
    assert _get(client, "transport/link/tls/listen_certificate") is None


def test_between_routers_everything_under_swarm_passes_and_nothing_else():
    acl = acl_config([0, 1])
    pol = {p["id"]: p for p in acl["policies"]}["router"]
    rules = {r["id"]: r for r in acl["rules"]}
    (rule,) = [rules[rid] for rid in pol["rules"]]
    assert rule["key_exprs"] == ["swarm/**"] and sorted(rule["flows"]) == ["egress", "ingress"]
    assert rule["messages"] == ROUTER_MESSAGES and rule["permission"] == "allow"
    assert {"id": "router", "cert_common_names": ["router"]} in acl["subjects"]


def test_a_router_closes_a_stuck_peer_before_a_blocked_sender_loses_its_lease():
    # a BLOCK message into a cut peer's full queue holds the sender's link unread until then
    assert _get(Router(["tcp/127.0.0.1:1"], lease_ms=2000)._config,
                "transport/link/tx/queue/congestion_control")["block"]["wait_before_close"] == 1_000_000
    assert block_wait_us(None) == 5_000_000 and block_wait_us(3000) == 1_500_000


_THREADS = """
import collections, glob, os, sys, time
import zenoh
from agent.runtime.transport import make_config
from world.net.router import Router
r = Router(["tcp/127.0.0.1:%d"]).open()
leaked = os.environ.get("ZENOH_RUNTIME")
c = zenoh.open(make_config("client", ["tcp/127.0.0.1:%d"]))
time.sleep(0.3)
names = collections.Counter(open(f).read().split("-")[0] for f in glob.glob("/proc/self/task/*/comm"))
print(names["rx"], leaked)
c.close(); r.close()
"""


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc")
def test_a_router_process_reads_its_links_on_sixteen_threads_and_its_children_keep_two():
    """Closing a cut peer's session blocks one Zenoh thread up to 10 s (SO_LINGER): the router
    needs more than Zenoh's 2, and the environment its later children inherit stays clean."""
    port = free_port()
    out = subprocess.run([sys.executable, "-c", _THREADS % (port, port)], capture_output=True, text=True,
                         timeout=60, env={k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(RX_THREADS), "None"] and RX_THREADS == 16
