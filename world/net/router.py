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

import zenoh

from pathlib import Path

from agent.runtime.transport import TlsError, make_config, tls_files
from world.net.certs import acl_json, agent_ids_in

__all__ = ["Router", "main", "DEFAULT_LISTEN", "MAX_SESSIONS", "ACCEPT_PENDING"]

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
MAX_SESSIONS = 10000
"""``transport/unicast/max_sessions`` of every router (Zenoh's default: 1000)."""
ACCEPT_PENDING = 10000
"""``transport/unicast/accept_pending``: sessions in their handshake at once (Zenoh's default: 100)."""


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
        if tls_dir is not None and acl:

            self._config.insert_json5("access_control", acl_json(agent_ids_in(Path(tls_dir))))
        self._session: zenoh.Session | None = None

    @property
    def endpoint(self) -> str:
        """The first listen endpoint (what clients pass to ``--connect``)."""
        return self.listen[0]

    def open(self) -> Router:
        if self._session is None:
            self._session = zenoh.open(self._config)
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
