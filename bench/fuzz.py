"""`swarm bench --fuzz`: bounded fuzzing of every decoder and channel, through the entry points
the node, the world and the bridges use (no network; a null transport stands in for Zenoh).

Per channel it sends ``payloads`` payloads (default 100,000) drawn from: random bytes, valid
messages truncated, valid messages with bytes flipped, inserted or deleted, valid messages with
one element replaced by a wrong type, NaN, inf, a huge number or a huge array (structure-aware),
valid messages whose sender id is spoofed (another run member than the key's, or an id outside
the run), valid messages with a tick from the future, and valid messages. Each payload's fate is
read from the counters the system itself keeps (the node's and world's ``DropCounter``, the
bridges' refusal counters): accepted, or rejected with a reason. A crash is any exception that
escapes the entry point. After the run every message the node or world kept is checked: all
finite, within bounds, of the run's dimension, no tick beyond the horizon. Every
``probe_every`` payloads of the neighbour channels the node runs a whole tick on what it kept
(a real `Node.step` of the law that consumes the channel: multi-CoM for states, adaptive,
consensus_rendezvous, predator_avoidance for alert/q/maf, active_attract_repulse for cf) and the
command it sends must be a valid, finite ``Cmd``. Payloads include "odd values": one number
replaced by a well-typed value that may mean nothing to its consumer (an action of 7, a degree of
-1, a variance of 0), which is how a consumer's own assumptions are tested.

Channels: obs, state, all, adaptive, consensus, alert, q, maf, cf, sggp (node: `Node._on_obs`,
`Host._dispatch`), ctl (`Host._on_ctl`), cmd, stats, belief (`WorldServer`), truth (the
dashboard's decode), cmd@bridge (decode + `bridges.safety.check_cmd`), target (the MAVLink
bridge's decode), bridge_status (the vehicles engine's decode), mocap (the reader's frames:
`mocap_source.parse_frame` + `MocapCore.frame`), mavlink (pymavlink's parser + the bridge's
`local_position`).
"""

from __future__ import annotations

import asyncio
import random
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgspec
import numpy as np

from agent import protocol as proto
from agent.control.adaptive import AdaptiveValues
from agent.control.consensus import ConsensusValues
from agent.learning.predator import AlertValues, MafMsg, QValues
from agent.mapping.law import CfMsg
from agent.partition.messages import Admit, Cand, Count, Echo, Grow, SggpRound
from bridges.safety import Limits, check_cmd
from bridges.mocap_config import MocapConfig
from bridges.mocap_source import parse_frame
from bridges.mocap_track import MocapCore
from bridges.mavlink import local_position
from agent.config import node_settings
from agent.laws import get_law
from agent.runtime.host import Host
from agent.runtime.node import Node
from world.engines.server import WorldServer
from world.scenario import load_scenario
from world.to_agent import agent_config
import agent.learning.predator  # noqa: F401  (registers the Chapter 5 and 6 laws)
import agent.mapping.law # noqa: F401

__all__ = ["run_fuzz", "main", "ChannelReport", "Mutator", "Rig"]

RUN = "fuzz"
N = 8
DIM = 2
T = 1000
"""The tick the node and the world are at while they are fuzzed."""
ME = 0
"""The node's own id."""

_NAN, _INF = float("nan"), float("inf")
PALETTE: tuple[Any, ...] = (
    _NAN, _INF, -_INF, 1e300, -1e300, 1e11, -3e10, 2**53 + 1, -(2**63), 2**64 - 1, 0, -1, 7, 0.5,
    "x", "", None, True, False, [], {}, {"k": 1.0}, [0.0], [0.0, 0.0, 0.0], [_NAN, 0.0], b"\x00\x01",
    ["Cand", 1, 0, 1.0, 1, -1], [[0.0, 0.0]], {"id": 1},
)
"""Replacement values for one element of a valid message: wrong types, non-finite, huge."""


# --------------------------------------------------------------------------- payloads

class Mutator:
    """Payload generator for one channel from its valid samples (a callable: tick -> sample)."""

    KINDS = (("random_bytes", 8), ("truncated", 10), ("byte_mutation", 12), ("structure", 26),
             ("odd_value", 12), ("huge_array", 2), ("spoofed_id", 9), ("future_tick", 9), ("valid", 12))
    ODD = (-2, -1, 0, 1, 5, 7, 99, N, N + 1, 10**6, 1e9, -1e9, 0.0, -0.5, 1e-300, 3e9)
    """In-range values that decode but may mean nothing to the consumer (an action, degree, variance...)."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        names, weights = zip(*self.KINDS)
        self._names, self._cum = names, list(np.cumsum(weights) / sum(weights))

    def kind(self) -> str:
        x = self.rng.random()
        for name, c in zip(self._names, self._cum):
            if x <= c:
                return name
        return self._names[-1]

    def bytes_(self, n: int) -> bytes:
        return bytes(self.rng.getrandbits(8) for _ in range(n))

    def mutate_bytes(self, data: bytes) -> bytes:
        b = bytearray(data)
        for _ in range(self.rng.randint(1, 4)):
            op = self.rng.random()
            pos = self.rng.randrange(len(b) + 1)
            if op < 0.5 and b:
                b[min(pos, len(b) - 1)] ^= 1 << self.rng.randrange(8)
            elif op < 0.75:
                b[pos:pos] = self.bytes_(self.rng.randint(1, 3))
            elif b:
                del b[min(pos, len(b) - 1)]
        return bytes(b)

    def _slots(self, tree: Any, path: tuple = ()) -> list[tuple]:
        out = []
        if isinstance(tree, list):
            for i, v in enumerate(tree):
                out.append(path + (i,))
                out += self._slots(v, path + (i,))
        elif isinstance(tree, dict):
            for k, v in tree.items():
                out.append(path + (k,))
                out += self._slots(v, path + (k,))
        return out

    def odd_value(self, tree: Any) -> Any:
        """One number of the message replaced by an odd but well-typed one (int by int, float by float)."""
        slots = []
        for path in self._slots(tree):
            parent = tree
            for p in path[:-1]:
                parent = parent[p]
            v = parent[path[-1]]
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                slots.append((parent, path[-1], type(v)))
        if slots:
            parent, last, kind = self.rng.choice(slots)
            parent[last] = kind(self.rng.choice(self.ODD))
        return tree

    def mutate_tree(self, tree: Any, huge: bool = False) -> Any:
        slots = self._slots(tree)
        if not slots:
            return self.rng.choice(PALETTE)
        path = self.rng.choice(slots)
        parent = tree
        for p in path[:-1]:
            parent = parent[p]
        last = path[-1]
        r = self.rng.random()
        if huge:
            parent[last] = [self.rng.uniform(-10.0, 10.0) for _ in range(self.rng.choice((1000, 20000)))]
        elif r < 0.75:
            parent[last] = self.rng.choice(PALETTE)
        elif r < 0.85:
            parent[last] = self.rng.choice((self.rng.uniform(-1e12, 1e12), self.rng.randint(-(2**62), 2**62)))
        elif r < 0.93 and isinstance(parent, list):
            del parent[last]
        elif isinstance(parent, list):
            parent.insert(last, self.rng.choice(PALETTE))
        else:
            parent[str(self.rng.random())] = self.rng.choice(PALETTE)
        return tree

    def payload(self, sample: msgspec.Struct, ids: dict[str, int]) -> tuple[str, bytes, int]:
        """(mutation kind, bytes, the sender id the key names)."""
        kind = self.kind()
        key_id = ids.get("id", ME)
        if kind == "random_bytes":
            return kind, self.bytes_(self.rng.choice((0, 1, 3, 16, 64, 300))), key_id
        data = proto.encode(sample) if isinstance(sample, proto.Msg) else msgspec.msgpack.encode(sample)
        if kind == "valid":
            return kind, data, key_id
        if kind == "truncated":
            return kind, data[:self.rng.randrange(len(data))], key_id
        if kind == "byte_mutation":
            return kind, self.mutate_bytes(data), key_id
        tree = msgspec.msgpack.decode(data)
        fields = type(sample).__struct_fields__
        array = isinstance(tree, list)

        def set_field(name: str, value: Any) -> bool:
            if name not in fields:
                return False
            if array:
                tree[1 + fields.index(name)] = value
            else:
                tree[name] = value
            return True

        if kind == "spoofed_id":
            other = self.rng.choice([i for i in range(N) if i != key_id] + [N, N + 7, -1, 2**40])
            if not set_field("id", other):
                kind = "structure"
        elif kind == "future_tick":
            if not set_field("tick", T + self.rng.choice((2, 3, 50, 10**6, 10**12))):
                kind = "structure"
        if kind in ("structure", "huge_array"):
            tree = self.mutate_tree(tree, huge=kind == "huge_array")
        elif kind == "odd_value":
            tree = self.odd_value(tree)
        try:
            return kind, msgspec.msgpack.encode(tree), key_id
        except (OverflowError, TypeError, msgspec.EncodeError):
            return kind, data, key_id


# --------------------------------------------------------------------------- the system under test

class _Handle:
    def close(self) -> None:
        pass


class NullTransport:
    """Zenoh stand-in: subscriptions go nowhere, puts are kept (the last per key), queries get nothing."""

    def __init__(self) -> None:
        self.last: dict[str, bytes] = {}

    def subscribe(self, key: str, callback) -> _Handle:
        return _Handle()

    def queryable(self, key: str, handler) -> _Handle:
        return _Handle()

    def declare_token(self, key: str) -> _Handle:
        return _Handle()

    def declare_keys(self, keys) -> None:
        pass

    def watch_alive(self, key: str, on_change) -> _Handle:
        return _Handle()

    def put(self, key: str, payload: bytes) -> None:
        self.last[key] = payload

    async def get(self, key: str, timeout_s: float = 1.0) -> list:
        return []


def _rand_vec(rng: random.Random, scale: float = 20.0) -> list[float]:
    return [rng.uniform(-scale, scale) for _ in range(DIM)]


def samples(rng: random.Random) -> dict[str, Callable[[], tuple[msgspec.Struct, dict[str, int]]]]:
    """Per channel: a maker of one random valid message (and the ids its key names)."""

    def sender() -> int:
        return rng.randrange(1, N)

    def est():
        return None if rng.random() < 0.5 else proto.TargetEstimate(0, _rand_vec(rng), _rand_vec(rng, 1.0),
                                                                      T - rng.randrange(5), rng.randrange(N))

    def state():
        j = sender()
        return proto.State(T, j, _rand_vec(rng), _rand_vec(rng, 2.0), est()), {"id": j}

    def rnd(make):
        def f():
            j = sender()
            return make(j), {"id": j}
        return f

    def sggp_msgs():
        kinds = [lambda: Cand(sender(), rng.randrange(2), rng.uniform(0, 50), sender(), -1),
                 lambda: Echo(sender(), sender(), sender()),
                 lambda: Grow(sender(), sender(), rng.randrange(5), -1, rng.randrange(1, N)),
                 lambda: Count(sender(), sender(), (1, rng.randrange(4))),
                 lambda: Admit(sender(), sender(), 1, rng.random() < 0.5, ((sender(), 1),))]
        return [rng.choice(kinds)() for _ in range(rng.randrange(4))]

    def cells():
        k = sorted(rng.sample(range(625), rng.randrange(5)))
        return k

    def obs():
        links = sorted(rng.sample(range(1, N), rng.randrange(N)))
        return proto.Obs(T + 1, ME, 1.0, _rand_vec(rng), _rand_vec(rng, 1.0), links,
                         [proto.TargetSeen(0, _rand_vec(rng), _rand_vec(rng, 1.0))] if rng.random() < 0.5 else [],
                         [proto.ObstacleSeen(_rand_vec(rng), rng.uniform(0.5, 3.0))] if rng.random() < 0.5 else [],
                         cells=[proto.CellMeasurement(c, rng.uniform(0, 1), rng.uniform(0.1, 2)) for c in cells()]), \
            {"id": ME}

    def cmd():
        j = sender()
        return proto.Cmd(T, j, _rand_vec(rng, 3.0), rng.randrange(2)), {"id": j}

    def belief():
        j = sender()
        return proto.Belief(T, j, _rand_vec(rng), rng.randrange(N), est(), rng.randrange(9),
                            {"d_i": rng.random(), "group": 0.0}), {"id": j}

    def stats():
        j = sender()
        return proto.Stats(j, {"state": 10}, {"state": 9}, {"state:late": 1}, 0, 0, 0, law={"q": rng.random()},
                           config_hash="abc", protocol=proto.PROTOCOL_VERSION), {"id": j}

    def truth():
        return proto.Truth(T, 1.0, list(range(N)), [_rand_vec(rng) for _ in range(N)],
                           [_rand_vec(rng, 1.0) for _ in range(N)], [_rand_vec(rng) + _rand_vec(rng, 1.0)]), {}

    def target():
        return proto.TargetPose(T, 0, 1.0, _rand_vec(rng), _rand_vec(rng, 1.0)), {}

    def status():
        j = sender()
        return proto.BridgeStatus(j, "flying", 1, {"stale": 1}, {"accel_limit": 2}, {"obs": 10},
                                  {"p50": rng.uniform(1, 9)}, -1.0), {"id": j}

    return {
        "obs": obs, "state": state, "all": state,
        "adaptive": rnd(lambda j: AdaptiveValues(T, j, 0, [rng.random(), rng.random(), rng.uniform(1, 9)])),
        "consensus": rnd(lambda j: ConsensusValues(T, j, rng.randrange(5), _rand_vec(rng) + [float(rng.randrange(N))])),
        "alert": rnd(lambda j: AlertValues(T, j, 0, [float(T - 3), float(j)] + [rng.uniform(-50, 50) for _ in range(8)])),
        "q": rnd(lambda j: QValues(T, j, 0, [1.0] + [rng.uniform(-5, 5) for _ in range(5)])),
        "maf": rnd(lambda j: MafMsg(T, j, rng.randrange(3), rng.randrange(-1, 4), rng.random() < 0.5)),
        "cf": rnd(lambda j: CfMsg(T, j, rng.randrange(3), cells(), [rng.random()] * 2, [rng.random()] * 2,
                                  [rng.uniform(0.1, 3)] * 2)),
        "sggp": rnd(lambda j: SggpRound(T, j, 0, sggp_msgs(), rng.random() < 0.5)),
        "ctl": lambda: (proto.Control("stop", T), {}),
        "cmd": cmd, "stats": stats, "belief": belief, "truth": truth,
        "cmd@bridge": lambda: (proto.Cmd(T, ME, _rand_vec(rng, 3.0), 0), {"id": ME}),
        "target": target, "bridge_status": status,
    }


@dataclass
class ChannelReport:
    channel: str
    payloads: int = 0
    crashes: int = 0
    accepted: int = 0
    rejected: dict[str, int] = field(default_factory=dict)
    """reason -> count."""
    ignored: int = 0
    """Decoded, valid, and ignored without counting (the node's own echo, a ctl that is not stop)."""
    by_kind: dict[str, int] = field(default_factory=dict)
    crash_examples: list[str] = field(default_factory=list)
    invariant_violations: int = 0
    """Kept messages that were not finite, in bounds and of the run's dimension (must be 0)."""
    probes: int = 0
    """Node ticks run on what the node kept (neighbour channels)."""
    invalid_sent: int = 0
    """Probe ticks whose command on the wire was not a valid finite, in-bounds ``Cmd`` (must be 0)."""
    invalid_outputs: int = 0
    """Commands the law computed that were non-finite or beyond MAX_ABS_PHYS, which the node's last
    guard replaced by zeros (``cmd:invalid_output``): big-but-bounded inputs (a 1e9 m/s neighbour
    velocity times the gains) can get there; NaN cannot."""
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items()}


def _delta(before: dict[str, int], after: dict[str, int]) -> dict[str, int]:
    return {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)}


PROBE_LAW = {"adaptive": "adaptive", "consensus": "consensus_rendezvous", "alert": "predator_avoidance",
             "q": "predator_avoidance", "maf": "predator_avoidance", "cf": "active_attract_repulse"}
"""The law whose node consumes a round channel in the probe ticks (others: multi_com)."""


class Rig:
    """One node (id 0 of an N-agent run of ``law``'s example scenario), its host and a world, on a
    null transport."""

    def __init__(self, law: str = "multi_com") -> None:


        name, overrides = get_law(law).example
        self.sc = load_scenario(name, [*overrides, f"swarm.n={N}", f"control.law={law!r}", "control.schedule=[]",
                                       "process.round_deadline_s=0.05", "process.recovery_after_s=10.0"])
        if self.sc.sim.dim != DIM:
            raise ValueError(f"{name} is {self.sc.sim.dim}-D; the fuzz rig is {DIM}-D")
        cfg = agent_config(self.sc)
        self.tr = NullTransport()
        self.host = Host(self.tr, RUN)
        self.node = Node(self.host, node_settings(cfg, RUN, ME))
        self.host.nodes = [self.node]
        self.host._global = [self.node]  # it listens to all/<id>/state too
        self.host._known = range(N)
        self.host._dim = DIM
        self.world = WorldServer(NullTransport(), self.sc, RUN)
        self.world._tick = T
        self.reset()

    def reset(self) -> None:
        """Back to tick T with nothing kept (between payloads of the obs channel, between probes)."""
        node = self.node
        node.tick = node._last_obs_tick = T
        node._inbox.clear()
        node._latest.clear()
        node._latest_round.clear()
        while not node.obs_queue.empty():
            node.obs_queue.get_nowait()
        self.world._cmds.clear()
        self.world._latest_cmd.clear()

    # ---------------------------------------------------------------- invariants
    def kept_ok(self) -> int:
        """Kept messages violating an invariant (finite, bounds, dimension, tick horizon)."""
        node, bad = self.node, 0
        kept: list[proto.Msg] = [m for box in node._inbox.values() for m in box.values()]
        kept += list(node._latest.values()) + list(node._latest_round.values())
        kept += [m for box in self.world._cmds.values() for m in box.values()] + list(self.world._latest_cmd.values())
        for m in kept:
            if proto._scan(m) is not None or not proto._dims_ok(m, DIM) or m.tick > T + 1:
                bad += 1
        for m in list(node.obs_queue._queue):  # an obs may jump ahead (only increasing ticks are required)
            if m is not None and (proto._scan(m) is not None or not proto._dims_ok(m, DIM)):
                bad += 1
        return bad

    async def probe(self) -> bool:
        """One node tick T on what the node kept of tick T (a sender with only round messages gets a
        valid state near the node, so its rounds are gathered and used); True if the command the
        node sends is finite. The law's memory carries over from probe to probe."""
        node = self.node
        senders = sorted({j for (_, t, _), box in node._inbox.items() if t == T for j in box} - {ME})
        for j in senders:
            if j not in node._inbox.get(("state", T, 0), {}):
                node.file("state", proto.State(T, j, [1.0 + 0.4 * j, 2.0 - 0.1 * j], [0.0, 0.0], None))
        self.host.alive = {ME}  # gather takes what is there and drops the missing at once, as dead
        sc = self.sc
        obs = proto.Obs(T, ME, T * sc.sim.dt_s, [1.0, 2.0], [0.1, 0.0], senders,
                        [proto.TargetSeen(0, [5.0, 5.0], [0.5, 0.0])], [],
                        predators=[proto.TargetSeen(0, [6.0, 2.0], [-1.0, 0.0])] if sc.predators else [],
                        cells=[proto.CellMeasurement(c, 0.5, 1.0) for c in range(625)] if sc.field else [])
        node.tick, node._last_obs_tick = T - 1, T
        self.tr.last.pop(proto.cmd_key(RUN, ME), None)
        await node.step(obs)
        raw = self.tr.last.get(proto.cmd_key(RUN, ME))
        cmd = proto.decode("cmd", raw, None, dim=DIM) if raw is not None else None
        return cmd is not None and cmd.tick == T


def _handler(rig: Rig, channel: str) -> Callable[[bytes, int], tuple[dict[str, int], int, int]]:
    """channel -> handle(payload, key id) -> (rejections by reason, accepted, ignored)."""

    node, host, world = rig.node, rig.host, rig.world

    def node_side(name: str, call: Callable[[bytes, int], None]):
        def handle(payload: bytes, key_id: int):
            before = dict(node.drops.by_reason.get(name, {}))
            got = node.received[name]
            call(payload, key_id)
            rej = _delta(before, node.drops.by_reason.get(name, {}))
            acc = node.received[name] - got
            return rej, acc, int(not rej and not acc)
        return handle

    def world_side(name: str, call: Callable[[bytes, int], None]):
        """The world stores every message it does not count as dropped (cmd, stats, belief)."""
        def handle(payload: bytes, key_id: int):
            before = dict(world.drops.by_reason.get(name, {}))
            call(payload, key_id)
            rej = _delta(before, world.drops.by_reason.get(name, {}))
            return rej, int(not rej), 0
        return handle

    def plain(decode: Callable[[bytes, int, proto.DropCounter], Any], after=None):
        def handle(payload: bytes, key_id: int):
            drops = proto.DropCounter()
            msg = decode(payload, key_id, drops)
            if msg is None:
                return next(iter(drops.by_reason.values())), 0, 0
            why = after(msg) if after else None
            return ({why: 1}, 0, 0) if why else ({}, 1, 0)
        return handle

    if channel == "obs":
        def obs(payload: bytes, key_id: int) -> None:
            rig.reset()
            node._on_obs(proto.obs_key(RUN, ME), payload)
        return node_side("obs", obs)
    if channel == "all":
        return node_side("all", lambda payload, j: host._on_all(proto.all_key(RUN, j, "state"), payload))
    if channel in ("state", "adaptive", "consensus", "alert", "q", "maf", "cf", "sggp"):
        return node_side(channel, lambda payload, j: host._dispatch(
            proto.nbr_key(RUN, (0, 0), j if j >= 0 else 1, channel), payload, [node]))
    if channel == "ctl":
        def ctl(payload: bytes, key_id: int):
            host.stopped.clear()
            host._on_ctl(proto.ctl_key(RUN), payload)
            drops = proto.DropCounter()
            msg = proto.decode("ctl", payload, drops)
            node.stop()  # drain what a stop queued
            while not node.obs_queue.empty():
                node.obs_queue.get_nowait()
            if msg is None:
                return next(iter(drops.by_reason.values())), 0, 0
            return {}, int(msg.kind == "stop"), int(msg.kind != "stop")
        return ctl
    if channel == "cmd":
        return world_side("cmd", lambda payload, j: world._on_cmd(proto.cmd_key(RUN, j), payload))
    if channel == "stats":
        return world_side("stats", lambda payload, j: world._on_stats(proto.stats_key(RUN, j), payload))
    if channel == "belief":
        return world_side("belief", lambda payload, j: world._on_belief(proto.belief_key(RUN, j), payload))
    if channel == "truth":
        return plain(lambda payload, j, d: proto.decode("truth", payload, d, dim=DIM))
    if channel == "target":
        return plain(lambda payload, j, d: proto.decode("target", payload, d, dim=DIM))
    if channel == "bridge_status":
        return plain(lambda payload, j, d: proto.decode_bridge_status(payload, d, known_ids=range(N), key_id=j))
    if channel == "cmd@bridge":
        limits = Limits()
        return plain(lambda payload, j, d: proto.decode("cmd", payload, d),
                     lambda m: check_cmd(m.accel_mps2, m.id, m.tick, own_id=ME, dim=DIM, now_tick=T,
                                         last_tick=T - 1, limits=limits))
    raise KeyError(channel)



# --------------------------------------------------------------------------- bridges' own inputs

def _mocap_handler(rig_seed: int):
    """The mocap reader's frames (msgpack from the child) -> `parse_frame` -> `MocapCore.frame`."""

    cfg = msgspec.convert(dict(type="mock", map={"cf1": 0, "cf2": 1}, dt_s=0.02,
                               targets=[{"body": "tgt", "index": 0, "range_m": 100.0}]), MocapConfig)
    core = MocapCore(cfg)
    dec = msgspec.msgpack.Decoder()
    clock = [1_800_000_000.0]

    def refusals() -> dict[str, int]:
        out = Counter({"malformed": core.stats.malformed})
        for t in core.tracks.values():
            out.update(t.refused)
        return dict(out)

    def handle(payload: bytes, key_id: int):
        before = refusals()
        try:
            msg = dec.decode(payload)
        except msgspec.DecodeError:
            return {"undecodable": 1}, 0, 0
        frame = parse_frame(msg)
        if frame is None:
            return {"not_a_frame": 1}, 0, 0
        out = core.frame(*frame)
        for o in out:  # what the bridge publishes must pass any node's edge
            if proto.decode("obs", proto.encode(o), None, dim=cfg.dim) is None:
                raise AssertionError(f"the mocap bridge would publish an invalid obs: {o}")
        rej = {k: 1 for k in _delta(before, refusals())}  # a reason once per frame
        return rej, int(not rej), 0

    walk = {name: [0.0, 0.0, 1.0] for name in ("cf1", "cf2", "tgt")}

    def sample(rng: random.Random) -> list:
        clock[0] += 0.02
        for xyz in walk.values():  # bodies that move at most 0.5 m/s between frames
            for c in range(3):
                xyz[c] += rng.uniform(-0.01, 0.01)
        return ["frame", clock[0], [[name, *xyz, 1.0, 0.0, 0.0, 0.0] for name, xyz in walk.items()]]

    return handle, sample


def _mavlink_handler():
    """Datagrams from a vehicle -> pymavlink's parser as the bridge's UDP link runs it (one
    parser kept across datagrams, ``robust_parsing`` as mavutil sets it, one ``parse_char`` per
    datagram) -> the bridge's `local_position`. After every payload a valid LOCAL_POSITION_NED
    must come through again within 3 datagrams (``lost_sync`` otherwise)."""
    import os

    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as mavlink


    out_link = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    probe = mavlink.MAVLink_local_position_ned_message(1, 0.5, 0.5, -1.0, 0.0, 0.0, 0.0).pack(out_link)

    def feed(data: bytes):
        try:
            return parser.parse_char(data), False
        except Exception:  # the link's reader counts it (malformed) and reads on
            return None, True

    def handle(payload: bytes, key_id: int):
        m, raised = feed(payload)
        rej: Counter[str] = Counter()
        acc = 0
        if raised or (m is not None and m.get_type() == "BAD_DATA"):
            rej["malformed"] = 1
        elif m is not None and m.get_type() == "LOCAL_POSITION_NED":
            got = local_position(m)
            if isinstance(got, str):
                rej[got] = 1
            else:
                acc = 1
        elif m is not None:
            acc = 1
        for _ in range(3):
            back, _ = feed(probe)
            if back is not None and back.get_type() == "LOCAL_POSITION_NED":
                break
        else:
            rej["lost_sync"] += 1
        return dict(rej), acc, int(not rej and not acc)

    def sample(rng: random.Random) -> bytes:
        if rng.random() < 0.2:
            return mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(out_link)
        vals = [rng.uniform(-50, 50) for _ in range(6)]
        if rng.random() < 0.3:
            vals[rng.randrange(6)] = rng.choice((_NAN, _INF, -_INF, 3e38, 1e11))
        return mavlink.MAVLink_local_position_ned_message(rng.randrange(2**31), *vals).pack(out_link)

    return handle, sample


# --------------------------------------------------------------------------- running

NODE_CHANNELS = ("obs", "state", "all", "adaptive", "consensus", "alert", "q", "maf", "cf", "sggp", "ctl")
WORLD_CHANNELS = ("cmd", "stats", "belief", "truth")
BRIDGE_CHANNELS = ("cmd@bridge", "target", "bridge_status", "mocap", "mavlink")
CHANNELS = NODE_CHANNELS + WORLD_CHANNELS + BRIDGE_CHANNELS


async def _fuzz_channel(rigs: dict[str, Rig], channel: str, payloads: int, seed: int, probe_every: int
                        ) -> ChannelReport:
    rig = rigs.setdefault(PROBE_LAW.get(channel, "multi_com"), Rig(PROBE_LAW.get(channel, "multi_com")))
    rep = ChannelReport(channel)
    rng = random.Random(f"{seed}:{channel}")
    mut = Mutator(rng.getrandbits(32))
    raw_sample = None
    if channel == "mocap":
        handle, raw_sample = _mocap_handler(seed)
    elif channel == "mavlink":
        handle, raw_sample = _mavlink_handler()
    else:
        handle = _handler(rig, channel)
        make = samples(rng)[channel]
    rig.reset()
    t0 = time.perf_counter()
    kinds: Counter[str] = Counter()
    rejected: Counter[str] = Counter()
    for i in range(payloads):
        if raw_sample is not None:
            data = raw_sample(rng)
            kind = mut.kind()
            if kind == "random_bytes":
                data = mut.bytes_(rng.choice((0, 1, 3, 16, 64, 300)))
            elif kind == "truncated":
                data = (data if isinstance(data, bytes) else msgspec.msgpack.encode(data))
                data = data[:rng.randrange(len(data))]
            elif kind == "byte_mutation":
                data = mut.mutate_bytes(data if isinstance(data, bytes) else msgspec.msgpack.encode(data))
            elif isinstance(data, bytes):
                kind = "valid"
            else:
                if kind == "odd_value":
                    data = mut.odd_value(data)
                elif kind in ("structure", "huge_array", "spoofed_id", "future_tick"):
                    data = mut.mutate_tree(data, huge=kind == "huge_array")
                    kind = "structure" if kind != "huge_array" else kind
                try:
                    data = msgspec.msgpack.encode(data)
                except (OverflowError, TypeError, msgspec.EncodeError):
                    data = b""
            key_id = ME
        else:
            sample, ids = make()
            kind, data, key_id = mut.payload(sample, ids)
        kinds[kind] += 1
        try:
            rej, acc, ign = handle(data, key_id)
        except Exception as exc:  # a crash: what this whole exercise is for
            rep.crashes += 1
            if len(rep.crash_examples) < 5:
                rep.crash_examples.append(f"{kind}: {type(exc).__name__}: {exc} <- {data[:80]!r}")
            rig.reset()
            continue
        rejected.update(rej)
        rep.accepted += acc
        rep.ignored += ign
        if (i + 1) % probe_every == 0 and channel in NODE_CHANNELS:
            rep.invariant_violations += rig.kept_ok()
            if channel in ("state", "all", *PROBE_LAW):
                rep.probes += 1
                try:
                    guarded = rig.node.drops.by_reason.get("cmd", {}).get("invalid_output", 0)
                    if not await rig.probe():
                        rep.invalid_sent += 1
                    rep.invalid_outputs += rig.node.drops.by_reason.get("cmd", {}).get("invalid_output", 0) - guarded
                except Exception as exc:
                    rep.crashes += 1
                    if len(rep.crash_examples) < 5:
                        rep.crash_examples.append(f"probe tick: {type(exc).__name__}: {exc}")
            rig.reset()
    rep.invariant_violations += rig.kept_ok()
    rep.payloads = payloads
    rep.rejected = dict(rejected.most_common())
    rep.by_kind = dict(kinds)
    rep.seconds = round(time.perf_counter() - t0, 2)
    return rep


def run_fuzz(payloads: int = 100_000, seed: int = 0, channels: tuple[str, ...] = CHANNELS,
             probe_every: int = 100, log: Callable[[str], None] | None = print) -> list[ChannelReport]:
    """Fuzz every channel in ``channels`` with ``payloads`` payloads each; the per-channel reports."""
    import logging

    logging.getLogger("swarm").setLevel(logging.ERROR)  # the node warns on deadline drops by design

    async def go() -> list[ChannelReport]:
        rigs: dict[str, Rig] = {}
        out = []
        for ch in channels:
            rep = await _fuzz_channel(rigs, ch, payloads, seed, probe_every)
            out.append(rep)
            if log is not None:
                log(format_row(rep))
        return out

    return asyncio.run(go())


def format_row(rep: ChannelReport) -> str:
    why = ", ".join(f"{k} {v}" for k, v in rep.rejected.items())
    extra = (f"; {rep.probes} node ticks: {rep.invalid_sent} invalid commands sent, "
             f"{rep.invalid_outputs} zeroed by the output guard") if rep.probes else ""
    return (f"  {rep.channel:13s} {rep.payloads:>8d} payloads  {rep.crashes} crashes  {rep.accepted:>6d} accepted  "
            f"{rep.ignored:>5d} ignored  {rep.invariant_violations} kept-invalid{extra}  ({rep.seconds:.1f} s)\n"
            f"  {'':13s} rejected: {why or 'none'}")


def main(payloads: int = 100_000, seed: int = 0, out=None) -> int:
    import json
    from pathlib import Path

    print(f"swarm bench --fuzz: {payloads} payloads per channel, seed {seed}, {len(CHANNELS)} channels")
    reports = run_fuzz(payloads, seed)
    crashes = sum(r.crashes for r in reports)
    bad = sum(r.invariant_violations + r.invalid_sent for r in reports)
    guarded = sum(r.invalid_outputs for r in reports)
    out = Path(out) if out is not None else Path("bench") / "results" / f"fuzz-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"suite": "swarm bench --fuzz", "payloads_per_channel": payloads, "seed": seed,
                               "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
                               "channels": [r.as_dict() for r in reports]}, indent=2) + "\n")
    print(f"total: {payloads * len(reports)} payloads, {crashes} crashes, {bad} invalid values kept or sent, "
          f"{guarded} law outputs zeroed by the node's output guard")
    print(f"written {out}")
    return 1 if crashes or bad else 0
