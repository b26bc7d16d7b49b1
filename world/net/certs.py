"""`swarm certs`: a private CA and one certificate per role, and the router's access control.

Every session of a secured swarm speaks mutual TLS: the router shows ``router.crt`` and asks each
client for a certificate signed by the same CA; the certificate's common name is the client's
role, which the router's access-control rules (`acl_config`) key on:

=================  ==============================================================================
``agent-K``        publishes only its own keys (cmd, belief, stats, state/rounds under id K, its
                   liveliness token, its history replies); receives only its own obs, neighbour
                   cells, all-to-all states, ctl and liveliness; never ``world/truth``
``world``          the simulator: publishes obs, truth and ctl; receives cmd, stats and belief;
                   queries the agents' history
``bridge``         a hardware bridge: the world's rights (it stands in for the world)
``dashboard``      read-only observer: receives truth, beliefs, ctl and liveliness; publishes nothing
``router``         another router of the swarm (a chain of site routers): everything under swarm/,
                   both ways; each router enforces the rules above on its own clients
=================  ==============================================================================

Keys are EC P-256 (PKCS8 PEM, what Zenoh's rustls accepts); each ``*.key`` is written mode 0600.
See docs/security.md for the threat model.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import json
import os
import re
from collections.abc import Sequence
from pathlib import Path

__all__ = ["make_certs", "acl_config", "agent_ids_in", "ROLES", "CertError"]

ROLES = ("world", "bridge", "dashboard")
"""The non-agent roles that get a certificate (besides the router and agent-0 .. agent-N-1)."""

VALID_DAYS = 365

ROUTER_MESSAGES = ["put", "delete", "declare_subscriber", "declare_queryable", "query", "reply",
                   "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]
"""Every message kind of Zenoh 1.10's access control: what one router forwards to another."""


class CertError(ValueError):
    pass


def _name(cn: str):
    from cryptography.x509.oid import NameOID
    from cryptography import x509

    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "swarmsense"),
                      x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _write_key(path: Path, key) -> None:
    from cryptography.hazmat.primitives import serialization

    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, 0o600)


def _sans(hosts: Sequence[str]):
    from cryptography import x509

    out = []
    for h in hosts:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            out.append(x509.DNSName(h))
    return out


def make_certs(out: Path, n_agents: int, hosts: Sequence[str] = ()) -> list[Path]:
    """Write ca.crt/ca.key, router.crt/.key (SAN localhost, 127.0.0.1 and ``hosts``), and
    agent-K, world, bridge and dashboard certificates into ``out``; returns the files written."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    if n_agents < 1:
        raise CertError("--agents: must be >= 1")
    out.mkdir(parents=True, exist_ok=True)
    now = dt.datetime.now(dt.timezone.utc) - dt.timedelta(minutes=5)
    until = now + dt.timedelta(days=VALID_DAYS)
    written: list[Path] = []

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name("swarmsense CA")
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(now).not_valid_after(until)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    (out / "ca.crt").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    _write_key(out / "ca.key", ca_key)
    written += [out / "ca.crt", out / "ca.key"]

    def leaf(stem: str, cn: str, server: bool) -> None:
        key = ec.generate_private_key(ec.SECP256R1())
        b = (x509.CertificateBuilder().subject_name(_name(cn)).issuer_name(ca_name).public_key(key.public_key())
             .serial_number(x509.random_serial_number()).not_valid_before(now).not_valid_after(until)
             .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
             .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
                                                  if server else [ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False))
        if server:
            b = b.add_extension(x509.SubjectAlternativeName(_sans(["localhost", "127.0.0.1", *hosts])), critical=False)
        cert = b.sign(ca_key, hashes.SHA256())
        (out / f"{stem}.crt").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        _write_key(out / f"{stem}.key", key)
        written.extend([out / f"{stem}.crt", out / f"{stem}.key"])

    leaf("router", "router", server=True)
    for role in ROLES:
        leaf(role, role, server=False)
    for k in range(n_agents):
        leaf(f"agent-{k}", f"agent-{k}", server=False)
    return written


def agent_ids_in(folder: Path) -> list[int]:
    """The K of every ``agent-K.crt`` in ``folder``, sorted."""
    ids = []
    for p in Path(folder).glob("agent-*.crt"):
        m = re.fullmatch(r"agent-(\d+)\.crt", p.name)
        if m:
            ids.append(int(m.group(1)))
    return sorted(ids)


def _rule(rid: str, messages: list[str], flows: list[str], keys: list[str]) -> dict:
    return {"id": rid, "messages": messages, "flows": flows, "permission": "allow", "key_exprs": keys}


def acl_config(agent_ids: Sequence[int]) -> dict:
    """Zenoh 1.10 ``access_control`` of a secured router: deny by default, allow per role.

    Flows are the router's view: ``ingress`` is what a client sends to the router, ``egress``
    what the router forwards to it. A rule allows a declaration only if its key expression
    includes the declared one (a ``swarm/**`` subscriber of an agent is refused), and a put only
    if its concrete key is included (so a subscriber can never receive another agent's obs or the
    truth). Runs are not told apart (``swarm/*/...``): a certificate holds in every run.
    """
    R = "swarm/*"
    decl_out = ["declare_subscriber", "declare_queryable", "declare_liveliness_subscriber"]
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []

    # shared by every client role: learn the routing state and the liveliness of the swarm
    rules.append(_rule("common-egress", decl_out + ["liveliness_token"], ["egress"], ["swarm/**"]))
    rules.append(_rule("common-alive", ["declare_liveliness_subscriber", "liveliness_query"], ["ingress"],
                       [f"{R}/alive/*"]))
    rules.append(_rule("common-alive-reply", ["reply"], ["egress"], [f"{R}/alive/*"]))
    common = ["common-egress", "common-alive", "common-alive-reply"]

    # the world (and a bridge standing in for it)
    rules += [
        _rule("world-put", ["put"], ["ingress"], [f"{R}/agent/*/obs", f"{R}/world/truth", f"{R}/ctl"]),
        _rule("world-sub", ["declare_subscriber"], ["ingress"],
              [f"{R}/agent/*/cmd", f"{R}/agent/*/stats", f"{R}/agent/*/belief"]),
        _rule("world-recv", ["put"], ["egress"], [f"{R}/agent/*/cmd", f"{R}/agent/*/stats", f"{R}/agent/*/belief"]),
        _rule("world-query", ["query"], ["ingress"], [f"{R}/hist/**"]),
        _rule("world-reply", ["reply"], ["egress"], [f"{R}/hist/**"]),
    ]
    subjects += [{"id": "world", "cert_common_names": ["world", "bridge"]}]
    policies.append({"id": "world", "subjects": ["world"],
                     "rules": common + ["world-put", "world-sub", "world-recv", "world-query", "world-reply"]})

    # the dashboard: read-only
    watch = [f"{R}/world/truth", f"{R}/agent/*/belief", f"{R}/ctl"]
    rules += [_rule("dash-sub", ["declare_subscriber"], ["ingress"], watch),
              _rule("dash-recv", ["put"], ["egress"], watch)]
    subjects.append({"id": "dashboard", "cert_common_names": ["dashboard"]})
    policies.append({"id": "dashboard", "subjects": ["dashboard"], "rules": common + ["dash-sub", "dash-recv"]})

    # every agent: what any agent may do, then what only agent K may do
    rules += [
        _rule("agent-sub", ["declare_subscriber"], ["ingress"], [f"{R}/nbr/*/*/*", f"{R}/all/*/*", f"{R}/ctl"]),
        _rule("agent-recv", ["put"], ["egress"], [f"{R}/nbr/*/*/*", f"{R}/all/*/*", f"{R}/ctl"]),
        _rule("agent-query", ["query"], ["ingress"], [f"{R}/hist/*/**"]),
        _rule("agent-reply", ["reply"], ["egress"], [f"{R}/hist/*/**"]),
    ]
    agent_common = common + ["agent-sub", "agent-recv", "agent-query", "agent-reply"]
    for k in agent_ids:
        mine = f"agent-{k}"
        rules += [
            _rule(f"{mine}-put", ["put"], ["ingress"],
                  [f"{R}/agent/{k}/cmd", f"{R}/agent/{k}/belief", f"{R}/agent/{k}/stats",
                   f"{R}/nbr/*/{k}/*", f"{R}/all/{k}/*"]),
            _rule(f"{mine}-obs", ["declare_subscriber"], ["ingress"], [f"{R}/agent/{k}/obs"]),
            _rule(f"{mine}-obs-recv", ["put"], ["egress"], [f"{R}/agent/{k}/obs"]),
            _rule(f"{mine}-alive", ["liveliness_token"], ["ingress"], [f"{R}/alive/{k}"]),
            _rule(f"{mine}-hist", ["declare_queryable", "reply"], ["ingress"], [f"{R}/hist/{k}/**"]),
            _rule(f"{mine}-hist-query", ["query"], ["egress"], [f"{R}/hist/{k}/**"]),
        ]
        subjects.append({"id": mine, "cert_common_names": [mine]})
        policies.append({"id": mine, "subjects": [mine],
                         "rules": agent_common + [f"{mine}-put", f"{mine}-obs", f"{mine}-obs-recv", f"{mine}-alive",
                                                  f"{mine}-hist", f"{mine}-hist-query"]})
    # another router of the swarm (chained routers): it forwards for its own clients, whose rules
    # it enforces itself, so between routers everything under swarm/ passes both ways
    rules.append(_rule("router-all", ROUTER_MESSAGES, ["ingress", "egress"], ["swarm/**"]))
    subjects.append({"id": "router", "cert_common_names": ["router"]})
    policies.append({"id": "router", "subjects": ["router"], "rules": ["router-all"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def acl_json(agent_ids: Sequence[int]) -> str:
    return json.dumps(acl_config(agent_ids))
