"""The router's Zenoh configuration (world/net/router.py, agent/runtime/transport.py): session
limits for hundreds of nodes, and mutual TLS on the links a chained router opens itself."""

import json

from agent.runtime.transport import make_config
from world.net.certs import ROUTER_MESSAGES, acl_config
from world.net.router import ACCEPT_PENDING, MAX_SESSIONS, Router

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
