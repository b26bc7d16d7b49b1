"""The wire schema: every message on the Zenoh network and every key expression.

This module is the only place that knows how bytes on the wire look. It is pure (no
transport, no clocks): `agent/runtime/node.py`, `world/engines/server.py` and the bridges import it.

Messages are tagged, array-like msgspec Structs (the tag is the class name, first element of
the msgpack array). Each channel has one tagged union and one typed `Decoder`
(`CHANNELS[name]`). `decode()` never raises on bad input: a payload that does not decode, holds
NaN/inf anywhere, carries an unexpected tick or an unknown agent id is dropped and counted in a
`DropCounter`.

Key expressions all live under ``swarm/<run>/`` (docs/protocol.md):

=================================  ==========================================================
``agent/<id>/obs|cmd|belief``      world/bridge <-> one agent
``nbr/<cell>/<id>/<channel>``      state and protocol rounds to agents near ``<cell>``
``all/<id>/<channel>``             explicit all-to-all (Single-CoM only; NOT scalable: O(N^2))
``alive/<id>``                     liveliness token
``world/truth``                    ground truth for observers (agents never read it)
``ctl``                            world -> all control (``Control(kind="stop")``)
``hist/<id>/<channel>/<tick>/<r>`` queryable recent-message recovery (r: the round)
=================================  ==========================================================
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

import msgspec
import msgspec.inspect

__all__ = [
    "Msg", "TargetSeen", "ObstacleSeen", "TargetEstimate", "CellMeasurement",
    "Obs", "State", "RoundMsg", "Values", "Cmd", "Belief", "Truth", "Control",
    "ObsMsg", "CmdMsg", "BeliefMsg", "TruthMsg", "CtlMsg",
    "Channel", "CHANNELS", "register_round", "round_channel", "DropCounter", "DROP_REASONS", "encode", "decode",
    "obs_key", "cmd_key", "belief_key", "nbr_key", "nbr_cell_sub", "all_key", "all_sub",
    "alive_key", "alive_sub", "truth_key", "ctl_key", "hist_key", "hist_queryable", "parse_hist_key",
    "render_cell", "parse_cell", "parse_nbr_key", "alive_id", "agent_key_id", "all_key_id", "bridge_key_id",
    "decode_stats", "decode_bridge_status",
    "MAX_ABS_PHYS", "MAX_ABS_VALUE", "MAX_ABS_INT",
    "cell_of", "cells_covering", "PROTOCOL_VERSION", "handshake_mismatch", "config_differences",
]

Cell = tuple[int, ...]

PROTOCOL_VERSION = 2
"""Bumped whenever the wire schema or the meaning of a key changes incompatibly; the world and
every node compare it at the start-up handshake (``Obs.protocol``, ``Stats.protocol``)."""


# --------------------------------------------------------------------------- messages

class _Part(msgspec.Struct, array_like=True, forbid_unknown_fields=True, frozen=True):
    """Untagged nested record (never sent alone)."""


class Msg(msgspec.Struct, array_like=True, tag=True, forbid_unknown_fields=True, frozen=True):
    """Base of every top-level wire message. Tag = class name."""


class TargetSeen(_Part):
    """A target inside the agent's sensing range, as its sensor reports it."""

    target: int
    """Target id."""
    pos_m: list[float]
    """Target position [m; world frame]."""
    vel_mps: list[float]
    """Target velocity [m/s; world frame]."""


class ObstacleSeen(_Part):
    """A (spherical / circular) obstacle inside sensing range."""

    center_m: list[float]
    """Obstacle centre [m; world frame]."""
    radius_m: float
    """Obstacle radius [m]."""


class TargetEstimate(_Part):
    """Target information relayed between neighbours (uninformed agents learn it this way)."""

    target: int
    """Target id."""
    pos_m: list[float]
    """Estimated target position [m; world frame] at `stamp_tick`."""
    vel_mps: list[float]
    """Estimated target velocity [m/s; world frame]."""
    stamp_tick: int
    """Tick at which the estimate was sensed (its age = now - stamp_tick)."""
    source: int
    """Id of the agent that sensed it first-hand."""


class CellMeasurement(_Part):
    """One cell measurement (6.3): cell index k, value m_i^k and its variance V_i^k (6.5)."""

    cell: int
    """Cell index k = ix + nx iy of the map grid."""
    value: float
    """m_i^k = F^k + n_i^k."""
    var: float
    """V_i^k = (||q_i - q_c^k||^2 + c_v) / (r^s)^2."""


class Obs(Msg):
    """World (or bridge) -> agent: what agent `id` senses at `tick`."""

    tick: int
    id: int
    t_s: float
    """Simulation / wall time of the observation [s]."""
    pos_m: list[float]
    """Own (noisy) position [m; world frame]."""
    vel_mps: list[float]
    """Own (noisy) velocity [m/s; world frame]."""
    links: list[int]
    """Ids the agent can hear this tick (lockstep radio link set)."""
    targets: list[TargetSeen]
    obstacles: list[ObstacleSeen]
    predators: list[TargetSeen] = []
    """Predators within the predator detection range R2 (Chapter 5; ``target`` = predator index)."""
    episode: int = 0
    """Learning episode this tick belongs to (Chapter 5; 0 outside episode runs)."""
    handshake: bool = False
    """An episode's start-up handshake: subscribe around ``pos_m``, report ``Stats``, ack with a
    zero ``Cmd`` of this tick; no control. (Tick -1 of a run is always one.)"""
    cells: list[CellMeasurement] = []
    """Cells measured this tick, increasing cell index (Chapter 6; empty otherwise)."""
    config_hash: str = ""
    """Handshakes: the world's hash of the agent config it expects (``agent.config.config_hash``;
    "": not checked, e.g. a bridge that does not know it)."""
    protocol: int = 0
    """Handshakes: the sender's ``PROTOCOL_VERSION`` (0: not checked)."""
    config: dict[str, str] = {}
    """Handshakes: the expected agent config key by key (``agent.config.config_fields``), so a
    node that runs another one names the keys that differ ({}: not sent)."""


class State(Msg):
    """Agent -> neighbours: state broadcast of tick `tick`."""

    tick: int
    id: int
    pos_m: list[float]
    """Position [m; world frame]."""
    vel_mps: list[float]
    """Velocity [m/s; world frame]."""
    target: TargetEstimate | None = None
    """Best known target estimate (own or relayed), if any."""


class RoundMsg(Msg):
    """Agent -> neighbours: one protocol round of one channel (consensus, Q values, SGGP...).

    Every round channel has its own subclass (a tagged Struct), registered by the feature that
    owns the channel with `register_round`; the node decodes a ``nbr/<cell>/<id>/<channel>``
    payload with that channel's decoder only.
    """

    tick: int
    id: int
    round: int
    """Round number within the tick (0-based)."""


class Values(RoundMsg):
    """A dense round: one fixed-width row of floats per agent (subclass it per channel)."""

    values: list[float]


class Cmd(Msg):
    """Agent -> world (or bridge): control input for tick `tick`."""

    tick: int
    id: int
    accel_mps2: list[float]
    """Commanded acceleration u [m/s^2; world frame]."""
    group: int = -1
    """Index of the target the agent tracks (its group), for the world's metrics; -1: none."""


class Belief(Msg):
    """Agent -> observers (dashboard, metrics)."""

    tick: int
    id: int
    com_m: list[float]
    """Local centre-of-mass estimate [m; world frame]."""
    n_neighbors: int
    target: TargetEstimate | None
    dropped: int
    """Total messages this agent dropped so far."""
    extra: dict[str, float] = {}
    """Free-form named scalars (Q summary, d_i, ...)."""


class Truth(Msg):
    """World -> observers: ground truth of tick `tick`."""

    tick: int
    t_s: float
    """Simulation time [s]."""
    ids: list[int]
    pos_m: list[list[float]]
    """Agent positions [m; world frame], row i belongs to ids[i]."""
    vel_mps: list[list[float]]
    """Agent velocities [m/s; world frame]."""
    targets: list[list[float]]
    """Per target: position then velocity, flattened ([x, y, (z,) vx, vy, (vz)])."""
    predators: list[list[float]] = []
    """Per predator (Chapter 5): position then velocity, flattened like targets ([] while absent)."""


class Control(Msg):
    """World -> all on ``ctl``: run control (``kind="stop"``)."""

    kind: str
    tick: int


# One tagged union per channel. Unions of one type keep the tag so new types can be added.
ObsMsg = Obs
CmdMsg = Cmd
BeliefMsg = Belief
TruthMsg = Truth
CtlMsg = Control

_ENCODER = msgspec.msgpack.Encoder()


def encode(msg: Msg) -> bytes:
    """Encode any wire message to msgpack bytes."""
    return _ENCODER.encode(msg)


# --------------------------------------------------------------------------- validation

DROP_REASONS = ("undecodable", "nonfinite", "out_of_bounds", "wrong_dim", "wrong_tick", "future_tick",
                "unknown_id", "spoofed_id",
                "late", "overflow", "deadline", "radio_loss", "unknown_channel", "invalid_output")
"""Decoder reasons (first eight, `Channel.decode`) and the node's/world's own: a message for a
tick already past (late), a full inbound queue (overflow), a round closed with senders missing
(deadline, counted once per round), a message the realtime radio model dropped (radio_loss), a
message on a ``nbr`` channel no feature registered (unknown_channel), a command of the node's
own law that was not finite or beyond `MAX_ABS_PHYS` and was replaced by zeros (invalid_output). ``wrong_dim`` is also
the node's reason for a dense round row and the world's for a command of the wrong width."""

MAX_ABS_PHYS = 1e10
"""Largest magnitude a physical quantity may have on the wire: every float of a field whose name
ends in ``_m``, ``_mps``, ``_mps2`` or ``_s`` (positions, velocities, accelerations, radii,
times [s]; the wall clock is ~1.8e9 s). A square or a product of two stays far from overflow."""

MAX_ABS_VALUE = 1e150
"""Largest magnitude of any other float (round values, Q values, map states, belief scalars): a
product of two stays finite. (A diverging Q table is flagged long before, at
``learning.divergence_k`` times r_max / (1 - gamma).)"""

MAX_ABS_INT = 2**53
"""Largest magnitude of any integer on the wire (ticks, ids, rounds, cells, counters): numpy's
int64 and a float64 hold it exactly."""

_PHYS_SUFFIXES = ("_m", "_mps", "_mps2", "_s")
_PHYS_LISTS = frozenset({"targets", "predators"})
"""`Truth`'s flattened [position, velocity] rows (in `Obs` the same names hold records whose own
fields say it)."""
_VECTOR_FIELDS = frozenset({"pos_m", "vel_mps", "center_m", "com_m", "accel_mps2"})
"""Fields that are one ``dim``-vector (or, in `Truth`, one per row) when the caller gives ``dim``."""


@dataclass
class DropCounter:
    """Counts dropped inbound messages per channel (and per channel and reason)."""

    counts: dict[str, int] = field(default_factory=dict)
    """Dropped messages per channel name."""
    by_reason: dict[str, dict[str, int]] = field(default_factory=dict)
    """channel -> reason (one of `DROP_REASONS`) -> count."""

    def add(self, channel: str, reason: str) -> None:
        self.counts[channel] = self.counts.get(channel, 0) + 1
        per = self.by_reason.setdefault(channel, {})
        per[reason] = per.get(reason, 0) + 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready snapshot (for metrics.json ``dropped``)."""
        return {"counts": dict(self.counts),
                "by_reason": {k: dict(v) for k, v in self.by_reason.items()}}


def _scan(value: Any, phys: bool = False) -> str | None:
    """The first problem inside `value` (Struct, list, tuple, dict, scalar): ``nonfinite`` (a NaN
    or inf float), ``out_of_bounds`` (a physical float beyond `MAX_ABS_PHYS`, another float
    beyond `MAX_ABS_VALUE`, an int beyond `MAX_ABS_INT`); None if there is none. ``phys``: `value` belongs to a physical field."""
    if isinstance(value, float):
        if -MAX_ABS_PHYS <= value <= MAX_ABS_PHYS:
            return None
        if not math.isfinite(value):
            return "nonfinite"
        return "out_of_bounds" if phys or not -MAX_ABS_VALUE <= value <= MAX_ABS_VALUE else None
    if isinstance(value, int):  # bool included
        return None if -MAX_ABS_INT <= value <= MAX_ABS_INT else "out_of_bounds"
    if isinstance(value, msgspec.Struct):
        for f in value.__struct_fields__:
            if (why := _scan(getattr(value, f), f.endswith(_PHYS_SUFFIXES) or f in _PHYS_LISTS)) is not None:
                return why
        return None
    if isinstance(value, (list, tuple)):
        try:  # a list of numbers in two C loops (a dozen messages per agent per tick pass here)
            if all(map(math.isfinite, value)) and max(map(abs, value), default=0) <= MAX_ABS_PHYS:
                return None  # every element within every bound
        except (TypeError, OverflowError):  # Structs, lists, strings, None inside; or a huge int
            pass
        for v in value:
            if (why := _scan(v, phys)) is not None:
                return why
        return None
    if isinstance(value, dict):
        for v in value.values():
            if (why := _scan(v, phys)) is not None:
                return why
        return None
    return None  # str, None


def _dims_ok(value: Any, dim: int) -> bool:
    """Every vector field (`_VECTOR_FIELDS`) inside `value` has ``dim`` components; in `Truth`
    one row per id, ``2 dim`` per target row and ``2 dim`` (or none) per predator row."""
    if isinstance(value, Truth):
        n = len(value.ids)
        return (len(value.pos_m) == n and len(value.vel_mps) == n
                and all(len(r) == dim for r in value.pos_m) and all(len(r) == dim for r in value.vel_mps)
                and all(len(r) == 2 * dim for r in value.targets)
                and all(len(r) in (0, 2 * dim) for r in value.predators))
    if isinstance(value, msgspec.Struct):
        for f in value.__struct_fields__:
            v = getattr(value, f)
            if f in _VECTOR_FIELDS:
                if len(v) != dim:
                    return False
            elif not _dims_ok(v, dim):
                return False
        return True
    if isinstance(value, list) and value and isinstance(value[0], msgspec.Struct):
        return all(_dims_ok(v, dim) for v in value)
    return True


_NUMERIC = (msgspec.inspect.IntType, msgspec.inspect.FloatType, msgspec.inspect.BoolType)
_SEQUENCES = (msgspec.inspect.ListType, msgspec.inspect.VarTupleType)
_CHECKS: dict[type, Callable[[Any], str | None]] = {}
"""Struct type -> its compiled `_scan` (`_check`)."""
_DIMS: dict[type, Callable[[Any, int], bool]] = {}
"""Struct type -> its compiled `_dims_ok` (`_dims_check`)."""
_IDS: dict[type, Callable[[Any, Collection[int]], bool]] = {}
"""Struct type -> its compiled known-ids test (`_ids_known`)."""


def _is_struct(t: Any) -> bool:
    """A field type that is a Struct, or a union of Structs (and None)."""
    if isinstance(t, msgspec.inspect.StructType):
        return True
    return isinstance(t, msgspec.inspect.UnionType) and any(isinstance(u, msgspec.inspect.StructType) for u in t.types) \
        and all(isinstance(u, (msgspec.inspect.StructType, msgspec.inspect.NoneType)) for u in t.types)


def _compile(tp: type, name: str, args: str, lines: list[str], env: dict[str, Any]) -> Callable:
    src = f"def {name}({args}):\n" + "\n".join(f"    {ln}" for ln in lines)
    exec(compile(src, f"<protocol {name} {tp.__name__}>", "exec"), env)  # noqa: S102 - source built here from type info
    return env[name]


def _check(msg: Any) -> str | None:
    """``_scan(msg)`` for a decoded Struct, compiled once per type from its field types: the
    same first problem in the same order, without the generic walk (every inbound message of every
    agent passes here). A field the fast test does not clear goes through `_scan` itself, so the
    reason is always `_scan`'s."""
    fn = _CHECKS.get(type(msg))
    if fn is None:
        fn = _CHECKS[type(msg)] = _compile_check(type(msg))
    return fn(msg)


def _compile_check(tp: type) -> Callable[[Any], str | None]:
    env: dict[str, Any] = {"_scan": _scan, "isfinite": math.isfinite, "_check": _check,
                           "MAXP": MAX_ABS_PHYS, "MAXI": MAX_ABS_INT}
    lines: list[str] = []
    for f in msgspec.inspect.type_info(tp).fields:
        phys = f.name.endswith(_PHYS_SUFFIXES) or f.name in _PHYS_LISTS
        t, v = f.type, f"m.{f.name}"
        if isinstance(t, (msgspec.inspect.IntType, msgspec.inspect.BoolType)):
            lines.append(f"if not -MAXI <= {v} <= MAXI: return 'out_of_bounds'")
        elif isinstance(t, msgspec.inspect.FloatType):
            lines += [f"v = {v}", f"if not -MAXP <= v <= MAXP and (r := _scan(v, {phys})) is not None: return r"]
        elif isinstance(t, (msgspec.inspect.StrType, msgspec.inspect.NoneType)):
            continue
        elif isinstance(t, _SEQUENCES) and isinstance(t.item_type, _NUMERIC):
            lines += [f"v = {v}", "if not (all(map(isfinite, v)) and max(map(abs, v), default=0) <= MAXP) "
                                  f"and (r := _scan(v, {phys})) is not None: return r"]
        elif isinstance(t, _SEQUENCES) and _is_struct(t.item_type):
            lines += [f"for x in {v}:", "    if x is not None and (r := _check(x)) is not None: return r"]
        elif _is_struct(t):
            lines += [f"v = {v}", "if v is not None and (r := _check(v)) is not None: return r"]
        elif isinstance(t, msgspec.inspect.DictType) and isinstance(t.value_type, msgspec.inspect.StrType):
            continue
        else:  # anything else (nested lists, dicts of floats, unions): the generic walk
            lines.append(f"if (r := _scan({v}, {phys})) is not None: return r")
    lines.append("return None")
    return _compile(tp, "check", "m", lines, env)


def _dims_check(msg: Any, dim: int) -> bool:
    """``_dims_ok(msg, dim)`` for a decoded Struct, compiled once per type (as `_check`)."""
    fn = _DIMS.get(type(msg))
    if fn is None:
        fn = _DIMS[type(msg)] = _dims_ok if type(msg) is Truth else _compile_dims(type(msg))
    return fn(msg, dim)


def _compile_dims(tp: type) -> Callable[[Any, int], bool]:
    lines: list[str] = []
    for f in msgspec.inspect.type_info(tp).fields:
        t, v = f.type, f"m.{f.name}"
        if f.name in _VECTOR_FIELDS:
            lines.append(f"if len({v}) != dim: return False")
        elif isinstance(t, _SEQUENCES) and _is_struct(t.item_type):
            lines += [f"for x in {v}:", "    if x is not None and not _dims_check(x, dim): return False"]
        elif _is_struct(t):
            lines += [f"v = {v}", "if v is not None and not _dims_check(v, dim): return False"]
        elif not isinstance(t, (*_NUMERIC, msgspec.inspect.StrType, msgspec.inspect.NoneType, msgspec.inspect.DictType)) \
                and not (isinstance(t, _SEQUENCES) and isinstance(t.item_type, _NUMERIC)):
            lines.append(f"if not _dims_ok({v}, dim): return False")  # anything else: the generic walk
    lines.append("return True")
    return _compile(tp, "dims", "m, dim", lines, {"_dims_ok": _dims_ok, "_dims_check": _dims_check})


def _ids_known(msg: Any, known: Collection[int]) -> bool:
    """Every agent id ``msg`` names (its sender ``id``, its ``links`` and ``ids``, its target
    estimate's ``source``) is in ``known``: compiled once per type."""
    fn = _IDS.get(type(msg))
    if fn is None:
        names = {f.name for f in msgspec.inspect.type_info(type(msg)).fields}
        lines = ["if m.id not in known: return False"] if "id" in names else []
        lines += [f"for i in m.{f}:\n        if i not in known: return False" for f in ("links", "ids") if f in names]
        if "target" in names:
            lines.append("if isinstance(m.target, TargetEstimate) and m.target.source not in known: return False")
        lines.append("return True")
        fn = _IDS[type(msg)] = _compile(type(msg), "ids", "m, known", lines, {"TargetEstimate": TargetEstimate})
    return fn(msg, known)


M = TypeVar("M")


@dataclass(frozen=True)
class Channel(Generic[M]):
    """A channel's union type and its typed decoder."""

    name: str
    type: Any
    decoder: msgspec.msgpack.Decoder = field(repr=False)

    @classmethod
    def of(cls, name: str, type_: Any) -> Channel:
        return cls(name, type_, msgspec.msgpack.Decoder(type_))

    def encode(self, msg: M) -> bytes:
        return _ENCODER.encode(msg)

    def decode(self, payload: bytes, drops: DropCounter | None = None, *,
               expect_tick: Callable[[int], bool] | None = None,
               known_ids: Collection[int] | None = None,
               count_as: str | None = None,
               dim: int | None = None,
               max_tick: int | None = None,
               key_id: int | None = None) -> M | None:
        """Decode and validate; on any problem count it in `drops` and return None.

        Never raises for bad input. Checks, in this order (the first failing one is the
        reason): it decodes as the channel's type (``undecodable``); no float is NaN or inf
        (``nonfinite``); no physical float exceeds `MAX_ABS_PHYS` and no int `MAX_ABS_INT`
        (``out_of_bounds``); with `dim`, every position, velocity, centre, CoM and acceleration
        has `dim` components (``wrong_dim``); `expect_tick` accepts the tick (``wrong_tick``);
        the tick is at most `max_tick` (``future_tick``); every id it names is in `known_ids`
        (``unknown_id``); the sender id equals `key_id`, the id in the key it came on
        (``spoofed_id``). Drops are counted under `count_as` (e.g. the logical channel
        ``"cf"`` of a ``nbr`` message) or else the channel's name.
        """
        reason = None
        msg = None
        try:
            msg = self.decoder.decode(payload)
        except Exception:  # msgspec.DecodeError, ValidationError, TypeError on non-bytes
            reason = "undecodable"
        else:
            reason = _check(msg)
            if reason is not None:
                pass
            elif dim is not None and not _dims_check(msg, dim):
                reason = "wrong_dim"
            elif expect_tick is not None and not _safe_pred(expect_tick, msg.tick):
                reason = "wrong_tick"
            elif max_tick is not None and msg.tick > max_tick:
                reason = "future_tick"
            elif known_ids is not None and not _ids_known(msg, known_ids):
                reason = "unknown_id"
            elif key_id is not None and getattr(msg, "id", key_id) != key_id:
                reason = "spoofed_id"
        if reason is not None:
            if drops is not None:
                drops.add(count_as or self.name, reason)
            return None
        return msg


def _safe_pred(pred: Callable[[int], bool], tick: int) -> bool:
    try:
        return bool(pred(tick))
    except Exception:
        return False


CHANNELS: dict[str, Channel] = {
    c.name: c for c in (
        Channel.of("obs", ObsMsg),
        Channel.of("state", State),    # nbr/<cell>/<id>/state, all/<id>/state, hist/<id>/state/...
        Channel.of("cmd", CmdMsg),
        Channel.of("belief", BeliefMsg),
        Channel.of("truth", TruthMsg),
        Channel.of("ctl", CtlMsg),
    )
}
"""Every channel's decoder by name. ``nbr`` channels are the key's last chunk (``state``
here; the round channels are added by the features that own them, `register_round`)."""

ROUND_CHANNELS: dict[str, type[RoundMsg]] = {}
"""Round channel name -> its message type (registered by the owning feature)."""


def register_round(name: str, type_: type[RoundMsg]) -> Channel:
    """Register the protocol-round channel ``name`` carrying ``type_`` (a RoundMsg subclass).

    Called once at import by the module that owns the channel (agent/partition, a law...).
    Registering the same name again with the same type is a no-op; with another type, an error.
    """
    _chunk(name, "channel")
    if not (isinstance(type_, type) and issubclass(type_, RoundMsg)):
        raise TypeError(f"round channel {name!r}: {type_!r} is not a RoundMsg subclass")
    if name in CHANNELS and name not in ROUND_CHANNELS:
        raise ValueError(f"channel {name!r} is reserved")
    if ROUND_CHANNELS.get(name, type_) is not type_:
        raise ValueError(f"round channel {name!r} is already registered with {ROUND_CHANNELS[name].__name__}")
    ROUND_CHANNELS[name] = type_
    CHANNELS[name] = Channel.of(name, type_)
    return CHANNELS[name]


def round_channel(name: str) -> Channel | None:
    """The registered decoder of ``nbr`` channel ``name`` (state or a round), else None."""
    return CHANNELS.get(name) if name == "state" or name in ROUND_CHANNELS else None


def decode(kind: str, payload: bytes, drops: DropCounter | None = None, *,
           expect_tick: Callable[[int], bool] | None = None,
           known_ids: Collection[int] | None = None,
           count_as: str | None = None,
           dim: int | None = None,
           max_tick: int | None = None,
           key_id: int | None = None) -> Any | None:
    """Decode `payload` as channel `kind` (a key of `CHANNELS`); None if dropped
    (`Channel.decode` lists the checks).

    Raises KeyError only for an unknown `kind` (a programming error, not bad input).
    """
    return CHANNELS[kind].decode(payload, drops, expect_tick=expect_tick, known_ids=known_ids,
                                 count_as=count_as, dim=dim, max_tick=max_tick, key_id=key_id)


# --------------------------------------------------------------------------- key expressions

_FORBIDDEN = set("/*$?#")


def _chunk(s: str, what: str) -> str:
    if not s or _FORBIDDEN & set(s):
        raise ValueError(f"{what} {s!r} must be a non-empty key chunk without / * $ ? #")
    return s


def _sub_chunk(s: str, what: str) -> str:
    """A chunk of a subscription: a plain chunk or the single-chunk wildcard ``*``."""
    return s if s == "*" else _chunk(s, what)


def _id(i: int) -> str:
    if isinstance(i, bool) or not isinstance(i, int) or i < 0:
        raise ValueError(f"agent id must be a non-negative int, got {i!r}")
    return str(i)


def _root(run: str) -> str:
    return f"swarm/{_chunk(run, 'run')}"


def render_cell(cell: Sequence[int]) -> str:
    """``(3, -2)`` -> ``"3_-2"``; ``(3, -2, 0)`` -> ``"3_-2_0"``."""
    if not cell:
        raise ValueError("cell must have at least one coordinate")
    return "_".join(str(int(c)) for c in cell)


def parse_cell(s: str) -> Cell:
    """Inverse of `render_cell`."""
    return tuple(int(c) for c in s.split("_"))


def obs_key(run: str, id: int) -> str:
    return f"{_root(run)}/agent/{_id(id)}/obs"


def cmd_key(run: str, id: int) -> str:
    return f"{_root(run)}/agent/{_id(id)}/cmd"


def belief_key(run: str, id: int) -> str:
    return f"{_root(run)}/agent/{_id(id)}/belief"


def nbr_key(run: str, cell: Sequence[int], id: int, channel: str) -> str:
    """Where agent `id`, standing in `cell`, publishes on `channel`."""
    return f"{_root(run)}/nbr/{render_cell(cell)}/{_id(id)}/{_chunk(channel, 'channel')}"


def nbr_cell_sub(run: str, cell: Sequence[int], channel: str) -> str:
    """Subscription to every agent publishing `channel` (``"*"``: every channel) from `cell`."""
    return f"{_root(run)}/nbr/{render_cell(cell)}/*/{_sub_chunk(channel, 'channel')}"


def parse_nbr_key(key: str) -> tuple[str, Cell, int, str] | None:
    """``swarm/<run>/nbr/<cell>/<id>/<channel>`` -> (run, cell, id, channel); None if not one."""
    parts = key.split("/")
    if len(parts) != 6 or parts[0] != "swarm" or parts[2] != "nbr":
        return None
    try:
        return parts[1], parse_cell(parts[3]), int(parts[4]), parts[5]
    except ValueError:
        return None


def all_key(run: str, id: int, channel: str) -> str:
    """Explicit all-to-all channel (Single-CoM). Not scalable: every agent hears every agent."""
    return f"{_root(run)}/all/{_id(id)}/{_chunk(channel, 'channel')}"


def all_sub(run: str, channel: str) -> str:
    """Subscription to everyone's all-to-all `channel` (O(N) inbound per agent; ``"*"`` ok)."""
    return f"{_root(run)}/all/*/{_sub_chunk(channel, 'channel')}"


def alive_key(run: str, id: int) -> str:
    return f"{_root(run)}/alive/{_id(id)}"


def alive_sub(run: str) -> str:
    return f"{_root(run)}/alive/*"


def _key_id(key: str, section: str, chunks: int) -> int | None:
    """The ``<id>`` of ``swarm/<run>/<section>/<id>[/...]`` with ``chunks`` chunks in all, else None."""
    parts = key.split("/")
    if len(parts) != chunks or parts[0] != "swarm" or parts[2] != section:
        return None
    try:
        return int(parts[3])
    except ValueError:
        return None


def alive_id(key: str) -> int | None:
    """``swarm/<run>/alive/<id>`` -> id (None if the key is not an alive key)."""
    return _key_id(key, "alive", 4)


def agent_key_id(key: str) -> int | None:
    """``swarm/<run>/agent/<id>/<channel>`` -> id (None if the key is not an agent key)."""
    return _key_id(key, "agent", 5)


def all_key_id(key: str) -> int:
    """``swarm/<run>/all/<id>/<channel>`` -> id (-1, which no sender has, if not one)."""
    got = _key_id(key, "all", 5)
    return -1 if got is None else got


def bridge_key_id(key: str) -> int | None:
    """``swarm/<run>/bridge/<id>/<what>`` -> id (None if the key is not a bridge key)."""
    return _key_id(key, "bridge", 5)


def truth_key(run: str) -> str:
    return f"{_root(run)}/world/truth"


def ctl_key(run: str) -> str:
    return f"{_root(run)}/ctl"


def hist_key(run: str, id: int, channel: str, tick: int, round: int = 0) -> str:
    """Key of agent `id`'s recent `channel` message of `tick` and `round`, served by its queryable."""
    for what, v in (("tick", tick), ("round", round)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{what} must be a non-negative int, got {v!r}")
    return f"{_root(run)}/hist/{_id(id)}/{_chunk(channel, 'channel')}/{tick}/{round}"


def parse_hist_key(key: str) -> tuple[str, int, int] | None:
    """``swarm/<run>/hist/<id>/<channel>/<tick>/<round>`` -> (channel, tick, round); None if not one."""
    parts = key.split("/")
    if len(parts) != 7 or parts[0] != "swarm" or parts[2] != "hist":
        return None
    try:
        return parts[4], int(parts[5]), int(parts[6])
    except ValueError:
        return None


def hist_queryable(run: str, id: int) -> str:
    return f"{_root(run)}/hist/{_id(id)}/**"


# --------------------------------------------------------------------------- spatial cells

def cell_of(pos_m: Sequence[float], side_m: float) -> Cell:
    """Grid cell holding `pos_m` (floor division; cell i covers [i*side, (i+1)*side)).

    Raises ValueError for a non-positive side or a non-finite coordinate.
    """
    if not side_m > 0:
        raise ValueError(f"side_m must be > 0, got {side_m!r}")
    return tuple(int(float(p) // side_m) for p in pos_m)


def cells_covering(pos_m: Sequence[float], half_width_m: float, side_m: float) -> set[Cell]:
    """All cells intersecting the closed axis-aligned box ``pos_m ± half_width_m``.

    With ``side_m >= half_width_m`` this is at most 3^d cells (9 in 2-D, 27 in 3-D).
    """
    if half_width_m < 0:
        raise ValueError(f"half_width_m must be >= 0, got {half_width_m!r}")
    lo = cell_of([p - half_width_m for p in pos_m], side_m)
    hi = cell_of([p + half_width_m for p in pos_m], side_m)
    return set(itertools.product(*(range(a, b + 1) for a, b in zip(lo, hi))))


# --------------------------------------------------------------------------- run statistics

class Stats(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Agent -> world on ``agent/<id>/stats`` at every handshake and when the run stops: its
    message counters so far and its law's report of the episode it last ran."""

    id: int
    sent: dict[str, int]
    """Messages published per channel."""
    received: dict[str, int]
    """Messages accepted per channel."""
    dropped: dict[str, int]
    """Dropped inbound messages per ``channel:reason``."""
    recovered: int
    """Missing neighbour messages recovered from a history queryable."""
    deadline_drops: int
    """Neighbours dropped from a round at the deadline."""
    dead_drops: int
    """Neighbours dropped from a round because their liveliness token vanished."""
    partition: dict[str, int] = {}
    """Partition protocol counters: events, rounds, messages, joined (0/1), seed (0/1)."""
    episode: int = -1
    """The learning episode ``law`` describes (-1: no learning law memory yet)."""
    law: dict[str, float] = {}
    """The law's per-agent report of that episode (``LawBase.belief``): sent with every
    handshake (the episode just ended) and at the stop."""
    config_hash: str = ""
    """The hash of the agent config this node runs (``agent.config.config_hash``)."""
    protocol: int = 0
    """The node's ``PROTOCOL_VERSION``."""
    error: str = ""
    """Why the node refuses to run (a config or protocol mismatch at the handshake); "" if it runs."""
    config: dict[str, str] = {}
    """With a config mismatch: the node's agent config key by key (``agent.config.config_fields``),
    so the world names the keys that differ."""


STATS_DECODER = msgspec.msgpack.Decoder(Stats)


def _decode_plain(decoder: msgspec.msgpack.Decoder, channel: str, payload: bytes, drops: DropCounter | None,
                  known_ids: Collection[int] | None, key_id: int | None) -> Any | None:
    reason = None
    msg = None
    try:
        msg = decoder.decode(payload)
    except Exception:
        reason = "undecodable"
    else:
        if (reason := _scan(msg)) is None:
            if known_ids is not None and msg.id not in known_ids:
                reason = "unknown_id"
            elif key_id is not None and msg.id != key_id:
                reason = "spoofed_id"
    if reason is not None:
        if drops is not None:
            drops.add(channel, reason)
        return None
    return msg


def decode_stats(payload: bytes, drops: DropCounter | None = None, *,
                 known_ids: Collection[int] | None = None, key_id: int | None = None) -> Stats | None:
    """`Stats` (a plain map, not a `Channel`) checked like `Channel.decode`: ``undecodable``,
    ``nonfinite`` / ``out_of_bounds`` (in ``law`` or a counter), ``unknown_id``, ``spoofed_id``
    (counted under ``stats``); None if dropped."""
    return _decode_plain(STATS_DECODER, "stats", payload, drops, known_ids, key_id)


def stats_key(run: str, id: int) -> str:
    return f"{_root(run)}/agent/{_id(id)}/stats"


def stats_sub(run: str) -> str:
    return f"{_root(run)}/agent/*/stats"


def belief_sub(run: str) -> str:
    return f"{_root(run)}/agent/*/belief"


def cmd_sub(run: str) -> str:
    return f"{_root(run)}/agent/*/cmd"


def obs_sub(run: str) -> str:
    """Every agent's obs (observers: a ground station's separation check, swarm-bridge ros2 on robots
    where no world runs)."""
    return f"{_root(run)}/agent/*/obs"


def config_differences(here: dict[str, str], there: dict[str, str], where: str, limit: int = 6) -> str:
    """'dt_s = 0.05 here, 0.002 at the world; ...' for the keys whose values differ ("" if none)."""
    keys = sorted(k for k in here.keys() | there.keys() if here.get(k) != there.get(k))
    parts = [f"{k} = {here.get(k, '(unset)')} here, {there.get(k, '(unset)')} {where}" for k in keys[:limit]]
    more = f"; and {len(keys) - limit} more" if len(keys) > limit else ""
    return "; ".join(parts) + more


def handshake_mismatch(want_hash: str, want_protocol: int, have_hash: str, have_protocol: int,
                       want_fields: dict[str, str] | None = None, have_fields: dict[str, str] | None = None,
                       there: str = "at the world") -> str:
    """"" if a node running (``have_hash``, ``have_protocol``) may join a world expecting
    (``want_hash``, ``want_protocol``), else one sentence saying what differs: with both configs
    key by key (``have_fields`` here, ``want_fields`` ``there``), the keys and their two values.
    An empty hash or a protocol of 0 on the world's side is not checked (a bridge that does not
    know them)."""
    if want_protocol and have_protocol != want_protocol:
        return (f"protocol version {have_protocol} here, {want_protocol} {there}: "
                f"install the same swarmsense version on every machine")
    if want_hash and have_hash != want_hash:
        keys = config_differences(have_fields, want_fields, there) if want_fields and have_fields else ""
        return (f"agent config hash {have_hash or '(none)'} here, {want_hash} {there}"
                + (f" ({keys})" if keys else "")
                + ": every machine must run the same scenario with the same --set overrides "
                  "(make the agents' file with `swarm agent-config` from the world's scenario)")
    return ""


# --------------------------------------------------------------------------- hardware bridges

class TargetPose(Msg):
    """Target publisher or tracker -> bridges on ``target/<m>``: where target ``target`` is.

    A virtual target (``swarm target SCENARIO``: the scenario's path against the wall clock;
    ``swarm-bridge target``: fixed points or timed waypoints) or a tracked rigid body. Bridges put the freshest one in their agents' ``Obs.targets``."""

    tick: int
    """Wall-clock tick (agent.core.clock.wall_tick) of the measurement."""
    target: int
    t_s: float
    """Time on the target's path [s] (0 when the run started)."""
    pos_m: list[float]
    """Target position [m; world frame]."""
    vel_mps: list[float]
    """Target velocity [m/s; world frame]."""


CHANNELS["target"] = Channel.of("target", TargetPose)


class BridgeStatus(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Bridge -> observers on ``bridge/<id>/status`` (1 Hz, on every state change and at exit):
    what the bridge of agent ``id`` is doing and what it refused. A plain msgpack map, like Stats."""

    id: int
    state: str
    """connecting, arming, takeoff, hold (waiting for commands), flying, failsafe, landing,
    landed, gone (vehicle heartbeat lost), stopped."""
    sysid: int = 0
    """The vehicle's MAVLink system id."""
    refused: dict[str, int] = {}
    """Commands refused, per reason (nonfinite, wrong_dim, stale, ...)."""
    limited: dict[str, int] = {}
    """Setpoints changed by a safety rule, per rule (accel_limit, speed_limit, geofence)."""
    counts: dict[str, int] = {}
    """obs, cmd, setpoints, failsafes, malformed (MAVLink bytes that did not parse), wrong_sysid, ..."""
    latency_ms: dict[str, float] = {}
    """Obs in -> setpoint out through the agent: p50, p99, max, n; internal_p50/p99: the bridge's own
    share (vehicle message -> obs published plus cmd received -> setpoint sent)."""
    failsafe_s: float = -1.0
    """Seconds from the agent's last command (or its disappearance) to the first brake setpoint
    of the last failsafe (-1: none)."""


BRIDGE_STATUS_DECODER = msgspec.msgpack.Decoder(BridgeStatus)


def decode_bridge_status(payload: bytes, drops: DropCounter | None = None, *,
                         known_ids: Collection[int] | None = None, key_id: int | None = None) -> BridgeStatus | None:
    """`BridgeStatus` checked like `decode_stats` (counted under ``bridge_status``)."""
    return _decode_plain(BRIDGE_STATUS_DECODER, "bridge_status", payload, drops, known_ids, key_id)


def target_key(run: str, target: int) -> str:
    return f"{_root(run)}/target/{_id(target)}"


def target_sub(run: str) -> str:
    return f"{_root(run)}/target/*"


def bridge_status_key(run: str, id: int) -> str:
    return f"{_root(run)}/bridge/{_id(id)}/status"


def bridge_status_sub(run: str) -> str:
    return f"{_root(run)}/bridge/*/status"


def bridge_alive_key(run: str, id: int) -> str:
    """Liveliness token a bridge holds while its vehicle's heartbeat is fresh."""
    return f"{_root(run)}/bridge/{_id(id)}/alive"


class BodyPose(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Mocap bridge -> vehicle bridges on ``agent/<id>/pose`` (with ``publish_pose``): the full
    3-D pose of agent ``id``'s rigid body in the swarm frame, whatever the swarm's ``dim`` (a
    Crazyflie needs its height for extpos when the agents fly in 2-D). A plain msgpack map."""

    id: int
    t_s: float
    """Receive time of the mocap frame [Unix s]."""
    pos_m: list[float]
    """Position [m; swarm frame, 3 values, z up]."""
    vel_mps: list[float]
    """Velocity [m/s; swarm frame, 3 values] (the mocap bridge's filtered difference)."""


BODY_POSE_DECODER = msgspec.msgpack.Decoder(BodyPose)


def decode_body_pose(payload: bytes, drops: DropCounter | None = None, *,
                     known_ids: Collection[int] | None = None, key_id: int | None = None) -> BodyPose | None:
    """`BodyPose` checked like `decode_stats` (counted under ``pose``); 3 values each or None."""
    msg = _decode_plain(BODY_POSE_DECODER, "pose", payload, drops, known_ids, key_id)
    if msg is not None and (len(msg.pos_m) != 3 or len(msg.vel_mps) != 3):
        if drops is not None:
            drops.add("pose", "wrong_dim")
        return None
    return msg


def pose_key(run: str, id: int) -> str:
    return f"{_root(run)}/agent/{_id(id)}/pose"
