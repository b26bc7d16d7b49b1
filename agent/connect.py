"""Open a Zenoh client session patiently: a router that is not up yet is one line and a retry
with back-off, not a traceback; after ``timeout_s`` a ``ConnectTimeout`` says what to check.

Used by ``swarm-agent`` and ``swarm-world`` (``--connect-timeout``): machines of a deployment
start in any order.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator, Callable, Sequence

import zenoh

from agent.transport import Transport

__all__ = ["ConnectTimeout", "open_patiently", "connected", "BACKOFF_S"]

BACKOFF_S = (0.25, 0.5, 1.0, 2.0)
"""Pauses between attempts; the last one repeats."""


class ConnectTimeout(RuntimeError):
    """No router answered on any endpoint within the connect timeout."""


def _short(exc: BaseException) -> str:
    """Zenoh's message without its source location (``... at /root/.cargo/...rs:447.``)."""
    text = str(exc).strip()
    return text.split("  at ")[0].split(" at /")[0].rstrip(".! ") or type(exc).__name__


async def open_patiently(tr: Transport, endpoints: Sequence[str], timeout_s: float,
                         say: Callable[[str], None] = lambda _m: None, prog: str = "swarm") -> None:
    """``tr.open()``, retried with back-off while no router answers, for up to ``timeout_s``
    (0: one attempt). ``say`` gets one line when the first attempt fails."""
    deadline = time.monotonic() + timeout_s
    attempt = 0
    while True:
        try:
            tr.open()
            if attempt:
                say(f"{prog}: connected to {' '.join(endpoints)}")
            return
        except zenoh.ZError as exc:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ConnectTimeout(
                    f"no Zenoh router accepted this session on {' '.join(endpoints)}"
                    + (f" within {timeout_s:g} s" if timeout_s > 0 else "")
                    + f" ({_short(exc)}): start one with `swarm-router --listen {endpoints[0]}`, check the "
                      f"address and port, or wait longer with --connect-timeout S") from None
            if attempt == 0:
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
