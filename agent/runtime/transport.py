"""Zenoh session bridged into asyncio.

One `Transport` owns one `zenoh.Session`. Zenoh delivers samples on its own (Rust) threads; the
handlers here only copy the key and payload out of the sample and hand them to the asyncio loop
with `loop.call_soon_threadsafe` - they never block and never call Zenoh. User callbacks
therefore run on the loop thread, in arrival order.

Backpressure is chosen per subscription on purpose:

* outbound: every publisher uses ``CongestionControl.BLOCK`` - protocol traffic is never
  dropped by Zenoh (the default, DROP, lost neighbour states in bursts and deadlocked lockstep);
* inbound: `queue_subscribe(policy="fifo")` for protocol rounds (a full queue refuses the
  newest item and counts it in ``.dropped``: size it above the per-tick fan-in, so a drop means a
  flood or a bug, and lockstep deadlines recover), ``policy="drop_oldest"`` for pose/telemetry.

Queryable handlers are the one exception: they run on the Zenoh thread (a reply must be sent
from there) and must only read memory, e.g. a `RecentRing`.
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Literal

import zenoh

__all__ = [
    "Mode", "make_config", "tls_files", "TlsError",
    "Transport", "Handle", "Subscription", "SampleQueue", "RecentRing", "Wake",
]

log = logging.getLogger(__name__)

Mode = Literal["peer", "client", "router"]
OnSample = Callable[[str, bytes], None]
QueryHandler = Callable[[str], "bytes | Iterable[tuple[str, bytes]] | None"]

_PUBLISHER_CACHE_MAX = 8192
"""Publishers kept per session (the world has one per agent obs key: N = 1,000 must fit)."""
_DECLARED_KEYS_MAX = 8192
"""Exact keys declared per session (`Transport.declare_keys`); the oldest go first beyond it."""


# --------------------------------------------------------------------------- config

def make_config(mode: Mode = "client", connect: Sequence[str] = (), listen: Sequence[str] = (),
                lease_ms: int | None = None, *, gossip: bool | None = None,
                tls: tuple[str, str, str] | None = None) -> zenoh.Config:
    """A Zenoh config with explicit endpoints only; multicast scouting is always off.

    `gossip` (scouting over the already-open links, never multicast) defaults to off for
    clients (they do not gossip) and on for peers and routers: Zenoh 1.10 peers that connect to
    a router only find each other through gossip - with it off on either side, two peers behind
    the same router exchange nothing (the router does not broker between them). Peers also
    need a `listen` endpoint (e.g. ``tcp/127.0.0.1:0``) for the others to connect to.

    `tls`: ``(ca, certificate, key)`` files (`tls_files`): mutual TLS on ``tls/HOST:PORT``
    endpoints; a router presents the certificate and requires one signed by ``ca`` from every
    client, a client presents its own and checks the router's name against the endpoint's host
    (a router with ``connect`` endpoints does both: on its links to the routers it chains to it
    is the client).
    """
    if mode not in ("peer", "client", "router"):
        raise ValueError(f"mode must be peer, client or router, got {mode!r}")
    if mode == "client" and not connect:
        # zenoh.open would fail with "No peer specified and multicast scouting deactivated!"
        raise ValueError("client mode needs at least one connect endpoint")
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(mode))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("scouting/gossip/enabled",
                   json.dumps(mode != "client" if gossip is None else bool(gossip)))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if lease_ms is not None:
        c.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms)))
    if tls is not None:
        ca, cert, key = tls
        # A router presents its certificate to whoever connects; a router chained to another
        # (``connect``) also presents it on that link, as a client does, and checks the other's name.
        sides = (["listen"] if mode == "router" else []) + (["connect"] if mode != "router" or connect else [])
        c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(ca))
        for side in sides:
            c.insert_json5(f"transport/link/tls/{side}_certificate", json.dumps(cert))
            c.insert_json5(f"transport/link/tls/{side}_private_key", json.dumps(key))
        c.insert_json5("transport/link/tls/enable_mtls", "true")
        if "connect" in sides:
            c.insert_json5("transport/link/tls/verify_name_on_connect", "true")
        plain = [e for e in (*connect, *listen) if not e.startswith("tls/")]
        if plain:
            raise TlsError(f"with TLS every endpoint must be tls/HOST:PORT, not {plain[0]}")
    return c


class TlsError(ValueError):
    """Missing certificate files or a plain endpoint in a TLS session (a one-line user error)."""


def tls_files(folder: str, identity: str) -> tuple[str, str, str]:
    """``(ca.crt, <identity>.crt, <identity>.key)`` in ``folder`` (made by ``swarm certs``), each
    checked to exist; TlsError naming the missing file otherwise."""
    import os

    files = tuple(os.path.join(folder, f) for f in ("ca.crt", f"{identity}.crt", f"{identity}.key"))
    for f in files:
        if not os.path.isfile(f):
            raise TlsError(f"--tls {folder}: {f} not found (make the certificates with "
                           f"`swarm certs --out {folder} --agents N`)")
    return files  # type: ignore[return-value]


# --------------------------------------------------------------------------- handles

class Handle:
    """A declared Zenoh entity whose callbacks land on the loop; `close()` undeclares it."""

    def __init__(self, owner: Transport, entity, label: str):
        self._owner = owner
        self._entity = entity
        self.label = label
        self.closed = False

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._owner._entities.discard(self)
        try:
            self._entity.undeclare()
        except zenoh.ZError as e:  # session already closed
            log.debug("undeclare %s: %s", self.label, e)

    def __repr__(self) -> str:
        return f"Handle({self.label!r}, closed={self.closed})"


Subscription = Handle


class SampleQueue:
    """Bounded queue of ``(key, payload)`` filled from a subscription, consumed on the loop.

    ``policy="fifo"``: a full queue refuses the newest sample; ``"drop_oldest"``: a ring that
    evicts the oldest. Either way each lost sample is counted in `dropped`.
    """

    def __init__(self, maxsize: int, policy: Literal["fifo", "drop_oldest"]):
        if maxsize < 1:
            raise ValueError("maxsize must be >= 1")
        if policy not in ("fifo", "drop_oldest"):
            raise ValueError(f"policy must be fifo or drop_oldest, got {policy!r}")
        self.maxsize = maxsize
        self.policy = policy
        self.dropped = 0
        self._q: asyncio.Queue[tuple[str, bytes]] = asyncio.Queue(maxsize)
        self.subscription: Handle | None = None

    def _offer(self, key: str, payload: bytes) -> None:  # on the loop
        if self._q.full():
            self.dropped += 1
            if self.policy == "fifo":
                return
            self._q.get_nowait()
        self._q.put_nowait((key, payload))

    async def get(self) -> tuple[str, bytes]:
        return await self._q.get()

    def get_nowait(self) -> tuple[str, bytes]:
        """Raises asyncio.QueueEmpty if empty."""
        return self._q.get_nowait()

    def qsize(self) -> int:
        return self._q.qsize()

    def empty(self) -> bool:
        return self._q.empty()

    def close(self) -> None:
        if self.subscription is not None:
            self.subscription.close()

    def __aiter__(self):
        return self

    async def __anext__(self) -> tuple[str, bytes]:
        return await self._q.get()


class RecentRing:
    """Thread-safe in-memory store of the last `maxlen` messages, keyed by concrete key.

    Fill it from the loop (`put`); serve it from a queryable (`transport.queryable(k,
    ring.query)`), which runs on a Zenoh thread: `query` only takes a lock and scans memory.
    """

    def __init__(self, maxlen: int):
        self._data: collections.OrderedDict[str, bytes] = collections.OrderedDict()
        self._maxlen = maxlen
        self._lock = threading.Lock()

    def put(self, key: str, payload: bytes) -> None:
        with self._lock:
            self._data[key] = payload
            self._data.move_to_end(key)
            while len(self._data) > self._maxlen:
                self._data.popitem(last=False)

    def query(self, selector: str) -> list[tuple[str, bytes]]:
        ke = zenoh.KeyExpr(selector)
        with self._lock:
            items = list(self._data.items())
        return [(k, p) for k, p in items if ke.intersects(k)]

    def __len__(self) -> int:
        return len(self._data)


class Wake:
    """``asyncio.Event`` + ``wait_for(event.wait(), timeout)`` without the task that ``wait_for``
    wraps around every wait: a future and one timer handle per waiter. ``set`` wakes every waiter
    and keeps no state (a waiter checks its condition before it waits). Unlike ``wait_for`` on
    Python 3.11, a cancellation that comes as the wake-up does is never swallowed (the first
    Ctrl-C of a lockstep run once went unheard that way)."""

    __slots__ = ("_futs",)

    def __init__(self) -> None:
        self._futs: list[asyncio.Future] = []

    def set(self) -> None:
        for fut in self._futs:
            if not fut.done():
                fut.set_result(True)

    def clear(self) -> None:
        """Kept for the Event idiom (clear, then wait): a Wake holds no state between waits."""

    async def wait(self, timeout_s: float) -> bool:
        """Until ``set`` (True) or ``timeout_s`` (False)."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        self._futs.append(fut)
        timer = loop.call_later(timeout_s, _settle, fut)
        try:
            return await fut
        finally:
            timer.cancel()
            self._futs.remove(fut)

    async def until(self, cond: Callable[[], bool], timeout_s: float, *, clock: Callable[[], float] = time.monotonic,
                    check: Callable[[], None] | None = None, poll_s: float = 0.5) -> bool:
        """Wait until ``cond()`` (True) or ``timeout_s`` on ``clock`` (False), re-checking at each
        ``set`` and at least every ``poll_s``; ``check()`` runs before each wait and may raise
        (e.g. a child process died)."""
        deadline = clock() + timeout_s
        while not cond():
            if check is not None:
                check()
            left = deadline - clock()
            if left <= 0:
                return False
            await self.wait(min(left, poll_s))
        return True


def _settle(fut: asyncio.Future) -> None:
    if not fut.done():
        fut.set_result(False)


# --------------------------------------------------------------------------- transport

class Transport:
    """One Zenoh session as an async context manager.

    `drop_filter(key) -> True` discards an inbound sample before any callback or queue sees it
    (a test hook to simulate a lost message); discarded samples are counted in `filtered`.
    """

    def __init__(self, config: zenoh.Config | None = None, *,
                 drop_filter: Callable[[str], bool] | None = None):
        # Default: a standalone peer (no endpoints) - local delivery only, handy in tests.
        self._config = config if config is not None else make_config("peer")
        self.drop_filter = drop_filter
        self.filtered = 0
        self._session: zenoh.Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._declared: dict[str, zenoh.KeyExpr] = {}
        self._entities: set[Handle] = set()
        self._inbound: collections.deque = collections.deque()
        """(callback, args) handed from Zenoh threads to the loop, in arrival order (`_to_loop`)."""
        self._drain_scheduled = False

    @classmethod
    def client(cls, connect: Sequence[str], **kw) -> Transport:
        return cls(make_config("client", connect, lease_ms=kw.pop("lease_ms", None)), **kw)

    # ----- lifecycle
    async def __aenter__(self) -> Transport:
        self.open()
        return self

    async def __aexit__(self, *exc) -> None:
        self.close()

    def open(self) -> None:
        if self._session is not None:
            raise RuntimeError("transport already open")
        self._loop = asyncio.get_running_loop()
        self._session = zenoh.open(self._config)

    def close(self) -> None:
        """Undeclare everything (a live subscriber blocks process exit), then close."""
        for ent in list(self._entities):
            ent.close()
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except zenoh.ZError:
                pass
        self._publishers.clear()
        self._declared.clear()  # undeclared with the session
        session, self._session = self._session, None
        if session is not None:
            try:
                session.close()
            except zenoh.ZError as e:
                log.warning("zenoh session close: %s", e)

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("transport is not open")
        return self._session

    @property
    def zid(self) -> str:
        return str(self.session.zid())

    # ----- publishing
    def publisher(self, key: str) -> zenoh.Publisher:
        """Cached publisher on `key` with BLOCK congestion control (never drops)."""
        pub = self._publishers.get(key)
        if pub is None:
            if len(self._publishers) >= _PUBLISHER_CACHE_MAX:
                old_key = next(iter(self._publishers))
                self._publishers.pop(old_key).undeclare()
            pub = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
            self._publishers[key] = pub
        return pub

    def declare_keys(self, keys: Iterable[str]) -> None:
        """Declare exact keys that will arrive at this session often (``declare_keyexpr``).

        A sample whose key is no declared resource has its route computed afresh, by matching
        the key against every resource the session (and its router) holds, each time it arrives:
        with a wildcard subscription (``agent/*/cmd``, a cell's ``nbr/<cell>/*/state``) that is
        every sample, at a cost that grows with the resources (the world's ~4 per agent: 0.44 ms
        a sample with 3,000 of them). A declared key has its route cached by both the session
        and its router (35 us a sample there). Only in the loop thread, never in a callback."""
        declared, session = self._declared, self.session
        for key in keys:
            if key in declared:
                continue
            if len(declared) >= _DECLARED_KEYS_MAX:
                old = next(iter(declared))
                try:
                    session.undeclare(declared.pop(old))
                except zenoh.ZError:
                    pass
            declared[key] = session.declare_keyexpr(key)

    def put(self, key: str, payload: bytes) -> None:
        """Publish; may block the caller briefly if the link's queue is full (BLOCK)."""
        self.publisher(key).put(payload)

    # ----- receiving (callbacks on the loop)
    def _to_loop(self, fn: Callable[..., None], *args) -> None:
        """From any thread: run ``fn(*args)`` on the loop, after everything handed over before it.

        Items wait in one deque; the loop is woken (``call_soon_threadsafe``: a self-pipe write
        and a wake-up) only when the deque was empty, and then drains the whole burst: a tick's
        dozen inbound messages cost one wake-up, not twelve.
        """
        self._inbound.append((fn, args))
        if not self._drain_scheduled:
            self._drain_scheduled = True
            try:
                self._loop.call_soon_threadsafe(self._drain)
            except RuntimeError:  # loop closed during shutdown
                pass

    def _drain(self) -> None:  # on the loop
        self._drain_scheduled = False  # first: an item appended from now on schedules another drain
        pop = self._inbound.popleft
        # Only what is here now: items that keep arriving meanwhile wait for the next drain, so a
        # steady inbound stream cannot starve the loop's tasks and timers.
        for _ in range(len(self._inbound)):
            fn, args = pop()
            try:
                fn(*args)
            except Exception:  # as the loop would for a failed callback: log it, go on with the rest
                log.exception("callback %r failed", fn)

    def _bridge(self, deliver: Callable[..., None], sub_ref: list) -> Callable:
        """Zenoh-thread handler: copy out key and payload, schedule `deliver` on the loop."""
        to_loop = self._to_loop

        def on_loop(key: str, payload: bytes) -> None:
            sub = sub_ref[0]
            if sub is not None and sub.closed:
                return
            if self.drop_filter is not None and self.drop_filter(key):
                self.filtered += 1
                return
            deliver(key, payload)

        def on_sample(sample: zenoh.Sample) -> None:
            to_loop(on_loop, str(sample.key_expr), sample.payload.to_bytes())

        return on_sample

    def subscribe(self, key_expr: str, callback: OnSample) -> Handle:
        """`callback(key, payload)` runs on the asyncio loop thread, in arrival order."""
        ref: list = [None]
        handler = zenoh.handlers.Callback(self._bridge(callback, ref), indirect=False)
        sub = Handle(self, self.session.declare_subscriber(key_expr, handler),
                           f"sub {key_expr}")
        ref[0] = sub
        self._entities.add(sub)
        return sub

    def queue_subscribe(self, key_expr: str, maxsize: int,
                        policy: Literal["fifo", "drop_oldest"] = "fifo") -> SampleQueue:
        q = SampleQueue(maxsize, policy)
        q.subscription = self.subscribe(key_expr, q._offer)
        return q

    # ----- liveliness
    def declare_token(self, key: str) -> Handle:
        tok = Handle(self, self.session.liveliness().declare_token(key), f"token {key}")
        self._entities.add(tok)
        return tok

    def watch_alive(self, key_expr: str, on_change: Callable[[str, bool], None]) -> Handle:
        """`on_change(key, alive)` on the loop; tokens already alive are reported first."""
        ref: list = [None]

        def on_loop(key: str, alive: bool) -> None:
            if ref[0] is None or not ref[0].closed:
                on_change(key, alive)

        def on_sample(sample: zenoh.Sample) -> None:
            self._to_loop(on_loop, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        ent = self.session.liveliness().declare_subscriber(
            key_expr, zenoh.handlers.Callback(on_sample, indirect=False), history=True)
        sub = Handle(self, ent, f"alive {key_expr}")
        ref[0] = sub
        self._entities.add(sub)
        return sub

    # ----- queries
    def queryable(self, key_expr: str, handler: QueryHandler) -> Handle:
        """Serve queries on `key_expr`. `handler(query_key)` runs ON THE ZENOH THREAD.

        It returns None (no reply), bytes (one reply on the query's key, which must then be
        concrete) or an iterable of ``(key, payload)`` (replies whose key does not intersect
        the query are skipped: Zenoh would reject them). It must be fast and non-blocking.
        """

        def on_query(query: zenoh.Query) -> None:
            with query:  # finalises the query (ends the getter's wait) when we return
                ke = query.key_expr
                try:
                    result = handler(str(ke))
                    if result is None:
                        return
                    if isinstance(result, (bytes, bytearray, memoryview)):
                        query.reply(ke, bytes(result))
                        return
                    for key, payload in result:
                        if ke.intersects(key):
                            query.reply(key, payload)
                except Exception:
                    log.exception("queryable %s failed on %s", key_expr, ke)

        ent = self.session.declare_queryable(
            key_expr, zenoh.handlers.Callback(on_query, indirect=False))
        sub = Handle(self, ent, f"queryable {key_expr}")
        self._entities.add(sub)
        return sub

    async def get(self, selector: str, timeout_s: float = 2.0,
                  payload: bytes | None = None) -> list[tuple[str, bytes]]:
        """Query `selector`; returns the ``(key, payload)`` of every successful reply."""
        session = self.session

        def blocking_get() -> list[tuple[str, bytes]]:
            out = []
            for reply in session.get(selector, timeout=timeout_s, payload=payload):
                if (ok := reply.ok) is not None:
                    out.append((str(ok.key_expr), ok.payload.to_bytes()))
            return out

        return await asyncio.to_thread(blocking_get)
