"""`swarm-router`: a Zenoh router as a Python session (no zenohd binary needed).

A session opened in ``mode: "router"`` routes for clients and peers and keeps liveliness; it
runs on Zenoh's own threads, so `Router` needs no thread of its own. Use it in-process
(tests, the launcher) as a context manager, or as a process via `main`.

Routers never find each other by themselves (multicast scouting is off): a router chained to
others lists them with ``--connect`` (one site router per network, each connected to a core
router; docs/deployment.md "Several sites"). Every router allows `MAX_SESSIONS` sessions and
`ACCEPT_PENDING` handshakes at once, as rmw_zenoh configures its router for hundreds of nodes
(Zenoh's defaults, 1000 and 100, refuse the 101st agent that connects while 100 are still
in their handshake).
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence

import os
from pathlib import Path

import zenoh

from agent.runtime.transport import TlsError, make_config, tls_files
from world.net.certs import acl_json, agent_ids_in

__all__ = ["Router", "main", "DEFAULT_LISTEN", "MAX_SESSIONS", "ACCEPT_PENDING", "RX_THREADS", "block_wait_us"]

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
MAX_SESSIONS = 10000
"""``transport/unicast/max_sessions`` of every router (Zenoh's default: 1000)."""
ACCEPT_PENDING = 10000
"""``transport/unicast/accept_pending``: sessions in their handshake at once (Zenoh's default: 100)."""


RX_THREADS = 16
"""Zenoh worker threads that read links, in a process that opens a router (Zenoh's default: 2).
Zenoh sets SO_LINGER = 10 s on its TCP links, so closing the session of a peer whose link is cut
with data still unsent blocks the closing thread for up to 10 s. With 2 such threads, two agents
cut at once froze the router for 10 s (no link read, nothing routed) and could let healthy
sessions' leases lapse: the false losses of issue 22. Each cut peer now holds one thread of 16."""
RUNTIME_ENV = "ZENOH_RUNTIME"
"""Zenoh reads its thread counts from this variable once, when the process opens its first
session; a value the user sets is kept."""

DEFAULT_LEASE_MS = 10000
"""Zenoh's own ``transport/link/tx/lease``."""


def block_wait_us(lease_ms: int | None) -> int:
    """``block/wait_before_close`` of a router [us]: half the lease (Zenoh's default, 5 s, is longer
    than the leases used here). A router forwarding a BLOCK message into the full queue of a
    session whose link is cut waits this long before it closes that session; while it waits, the
    task that reads the sender's link is stuck, so the sender's keep-alives go unread, and with a
    wait longer than the lease a healthy sender could lose its own lease first."""
    return (lease_ms or DEFAULT_LEASE_MS) * 1000 // 2


class Router:
    """An open Zenoh router session listening on `listen` (and optionally chained to
    other routers via `connect`). Multicast scouting is off; endpoints are explicit."""

    def __init__(self, listen: Sequence[str] | str = (DEFAULT_LISTEN,), *,
                 connect: Sequence[str] = (), lease_ms: int | None = None, tls_dir: str | None = None,
                 acl: bool = True):
        """``tls_dir``: the folder of ``swarm certs``: mutual TLS on every endpoint and, unless
        ``acl=False``, the role-based access control of `world.net.certs.acl_config` for the agents
        whose certificates are in that folder (everyone else is denied everything); another router
        of the swarm (certificate ``router``) may forward everything under ``swarm/``, so chained
        routers (``connect``) authenticate each other and each enforces the rules of its own clients."""
        self.listen = [listen] if isinstance(listen, str) else list(listen)
        self.connect = list(connect)
        tls = tls_files(tls_dir, "router") if tls_dir is not None else None
        self._config = make_config("router", self.connect, self.listen, lease_ms, tls=tls)
        self._config.insert_json5("transport/unicast/max_sessions", str(MAX_SESSIONS))
        self._config.insert_json5("transport/unicast/accept_pending", str(ACCEPT_PENDING))
        self._config.insert_json5("transport/link/tx/queue/congestion_control/block/wait_before_close",
                                  str(block_wait_us(lease_ms)))
        if tls_dir is not None and acl:

            self._config.insert_json5("access_control", acl_json(agent_ids_in(Path(tls_dir))))
        self._session: zenoh.Session | None = None

    @property
    def endpoint(self) -> str:
        """The first listen endpoint (what clients pass to ``--connect``)."""
        return self.listen[0]

    def open(self) -> Router:
        if self._session is None:
            # Set for this process only, and only while it opens: the agent processes it starts
            # later keep Zenoh's 2 threads (they have one link each).
            mine = RUNTIME_ENV not in os.environ
            if mine:
                os.environ[RUNTIME_ENV] = f"(rx: (worker_threads: {RX_THREADS}))"
            try:
                self._session = zenoh.open(self._config)
            finally:
                if mine:
                    del os.environ[RUNTIME_ENV]
        return self

    def close(self) -> None:
        session, self._session = self._session, None
        if session is not None:
            try:
                session.close()
            except zenoh.ZError as e:
                print(f"swarm-router: close: {e}", file=sys.stderr)

    @property
    def zid(self) -> str:
        if self._session is None:
            raise RuntimeError("router is not open")
        return str(self._session.zid())

    def __enter__(self) -> Router:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarm-router", description=__doc__.splitlines()[0])
    p.add_argument("--listen", "-l", action="append", default=None, metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN})")
    p.add_argument("--connect", "-e", action="append", default=[], metavar="ENDPOINT",
                   help="another router to chain to, e.g. the core router of a multi-site swarm (repeatable); "
                        "with --tls a tls/HOST:PORT endpoint, authenticated with this router's certificate")
    p.add_argument("--lease-ms", type=int, default=None)
    p.add_argument("--tls", metavar="DIR", default=None,
                   help="mutual TLS with the certificates of `swarm certs --out DIR` (tls/ endpoints only) "
                        "and access control by certificate: each agent-K may use only its own keys")
    p.add_argument("--no-acl", action="store_true", help="with --tls: mutual TLS only, no access control")
    args = p.parse_args(argv)
    # Zenoh's own log (Rust), to stderr: errors by default, more with e.g. RUST_LOG=zenoh=debug.
    zenoh.init_log_from_env_or("error")

    stop = threading.Event()

    def on_signal(signum, _frame):
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)

    try:
        default = [DEFAULT_LISTEN.replace("tcp/127.0.0.1", "tls/localhost")] if args.tls else [DEFAULT_LISTEN]
        router = Router(args.listen or default, connect=args.connect, lease_ms=args.lease_ms,
                        tls_dir=args.tls, acl=not args.no_acl).open()
    except TlsError as e:
        print(f"swarm-router: error: {e}", file=sys.stderr)
        return 2
    except zenoh.ZError as e:
        print(f"swarm-router: cannot open: {e}", file=sys.stderr)
        return 1
    try:
        print(f"swarm-router listening on {' '.join(router.listen)} (zid {router.zid})",
              flush=True)
        while not stop.wait(0.5):  # wake regularly so signals are handled promptly
            pass
    finally:
        router.close()
    print("swarm-router stopped", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
