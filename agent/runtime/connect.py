"""Open a Zenoh client session patiently: a router that is not up yet is one line and a retry
with back-off, not a traceback; after ``timeout_s`` a ``ConnectTimeout`` says what to check.

Used by ``swarm-agent`` and ``swarm-world`` (``--connect-timeout``): machines of a deployment
start in any order.
"""

from __future__ import annotations

import asyncio
import contextlib
import re
import socket
import time
from collections.abc import AsyncIterator, Callable, Sequence

import zenoh

from agent.runtime.transport import Transport

__all__ = ["ConnectTimeout", "ConnectRefused", "open_patiently", "connected", "BACKOFF_S", "REFUSALS"]

BACKOFF_S = (0.25, 0.5, 1.0, 2.0)
"""Pauses between attempts; the last one repeats."""


REFUSALS = 3
"""Quick failed session attempts in a row to a router whose port accepts TCP before we call it a
refusal and stop retrying."""


class ConnectTimeout(RuntimeError):
    """No router answered on any endpoint within the connect timeout."""


class ConnectRefused(ConnectTimeout):
    """A router listens on the endpoint but will not open a session with us (TLS, scheme, ACL):
    waiting would not help, so this comes at once, not after the connect timeout."""


def _listening(endpoints: Sequence[str]) -> list[str]:
    """The tcp/ and tls/ endpoints whose port accepts a TCP connection (Zenoh says the same
    "Unable to connect" for no router and for a router that refuses us; this tells them apart)."""
    out = []
    for ep in endpoints:
        m = re.fullmatch(r"(tcp|tls)/\[?([^\]]+?)\]?:(\d+)(?:[#?].*)?", ep)
        if m is None:
            continue
        try:
            with socket.create_connection((m.group(2), int(m.group(3))), timeout=0.3):
                out.append(ep)
        except OSError:
            pass
    return out


def _short(exc: BaseException) -> str:
    """Zenoh's message without its source location (``... at /root/.cargo/...rs:447.``)."""
    text = str(exc).strip()
    return text.split("  at ")[0].split(" at /")[0].rstrip(".! ") or type(exc).__name__


async def open_patiently(tr: Transport, endpoints: Sequence[str], timeout_s: float,
                         say: Callable[[str], None] = lambda _m: None, prog: str = "swarm") -> None:
    """``tr.open()``, retried with back-off while no router answers, for up to ``timeout_s``
    (0: one attempt). ``say`` gets one line when the first attempt fails."""
    deadline = time.monotonic() + timeout_s
    attempt = refused = 0
    while True:
        t_try = time.monotonic()
        try:
            tr.open()
            if attempt:
                say(f"{prog}: connected to {' '.join(endpoints)}")
            return
        except zenoh.ZError as exc:
            # A refusal (TLS, scheme, ACL) is quick; a router too busy to finish the handshake is slow
            # (Zenoh's open timeout) and is retried like a router that is not up yet.
            up = _listening(endpoints) if time.monotonic() - t_try < 1.0 else []
            refused = refused + 1 if up else 0
            left = deadline - time.monotonic()
            if refused >= REFUSALS or (up and left <= 0):
                raise ConnectRefused(
                    f"a router listens on {' '.join(up)} but refused this session ({_short(exc)}): check that the "
                    f"endpoint's scheme matches the router's (tls/ vs tcp/), the TLS files (--tls: this swarm's "
                    f"ca.crt and this machine's own certificate) and the router's access control") from None
            if left <= 0:
                raise ConnectTimeout(
                    f"no Zenoh router accepted this session on {' '.join(endpoints)}"
                    + (f" within {timeout_s:g} s" if timeout_s > 0 else "")
                    + f" ({_short(exc)}): start one with `swarm-router --listen {endpoints[0]}`, check the "
                      f"address and port, or wait longer with --connect-timeout S") from None
            if attempt == 0 and up:
                say(f"{prog}: the router on {' '.join(up)} did not accept this session ({_short(exc)}); "
                    f"trying {REFUSALS - 1} more times")
            elif attempt == 0:
                say(f"{prog}: no router on {' '.join(endpoints)} yet ({_short(exc)}); retrying for up to "
                    f"{timeout_s:g} s (--connect-timeout)")
            pause = BACKOFF_S[min(attempt, len(BACKOFF_S) - 1)]
            attempt += 1
            await asyncio.sleep(min(pause, max(left, 0.0)))


@contextlib.asynccontextmanager
async def connected(config: zenoh.Config, endpoints: Sequence[str], timeout_s: float,
                    say: Callable[[str], None] = lambda _m: None, prog: str = "swarm") -> AsyncIterator[Transport]:
    """``async with Transport(config)``, opened with ``open_patiently``."""
    tr = Transport(config)
    await open_patiently(tr, endpoints, timeout_s, say, prog)
    try:
        yield tr
    finally:
        tr.close()
