"""The compiled validators of agent/protocol.py (`_check`, `_dims_check`, `_ids_known`) give
exactly what the generic walks give (`_scan`, `_dims_ok`, and `_ids_in` below), message type by message
type: on random messages of every channel's type, with NaN, inf, huge floats, huge ints, wrong
lengths and unknown ids planted at random places."""

from __future__ import annotations

import math
import random

import msgspec
import msgspec.inspect as mi
import pytest

import agent.laws  # noqa: F401 - registers the laws' round channels (adaptive, consensus, alert, q, maf, cf)
import agent.partition.messages  # noqa: F401 - registers sggp
from agent import protocol as p

BAD_FLOATS = [math.nan, math.inf, -math.inf, 2e10, -3e11, 1e151, -1e200]
BAD_INTS = [2**53 + 1, -(2**60)]


def _value(t, rng: random.Random, bad: float):
    """A random value of msgspec type ``t``; with probability ``bad`` a numeric leaf is planted out
    of range, and a list's length is off."""
    if isinstance(t, mi.BoolType):
        return rng.random() < 0.5
    if isinstance(t, mi.IntType):
        return rng.choice(BAD_INTS) if rng.random() < bad else rng.randrange(-3, 12)
    if isinstance(t, mi.FloatType):
        return rng.choice(BAD_FLOATS) if rng.random() < bad else rng.uniform(-1e4, 1e4)
    if isinstance(t, mi.StrType):
        return rng.choice(["", "a", "x/y"])
    if isinstance(t, mi.NoneType):
        return None
    if isinstance(t, (mi.ListType, mi.VarTupleType)):
        n = rng.choice([0, 1, 2, 2, 3, 4])
        out = [_value(t.item_type, rng, bad) for _ in range(n)]
        return out if isinstance(t, mi.ListType) else tuple(out)
    if isinstance(t, mi.TupleType):
        return tuple(_value(u, rng, bad) for u in t.item_types)
    if isinstance(t, mi.DictType):
        return {f"k{i}": _value(t.value_type, rng, bad) for i in range(rng.randrange(3))}
    if isinstance(t, mi.UnionType):
        return _value(rng.choice(t.types), rng, bad)
    if isinstance(t, mi.StructType):
        return t.cls(**{f.name: _value(f.type, rng, bad) for f in t.fields})
    raise TypeError(f"no generator for {t!r}")


def _types() -> list[type]:
    out = []
    for ch in p.CHANNELS.values():
        info = mi.type_info(ch.type)
        out += [u.cls for u in info.types] if isinstance(info, mi.UnionType) else [info.cls]
    return sorted(set(out), key=lambda c: c.__name__)


TYPES = _types()


def _ids_in(msg):
    """Every agent id a message refers to, by the generic walk the decoder used before
    `_ids_known` (its sender, the ids it names, its target estimate's source)."""
    if (i := getattr(msg, "id", None)) is not None:
        yield i
    yield from getattr(msg, "links", ())
    yield from getattr(msg, "ids", ())
    target = getattr(msg, "target", None)
    if isinstance(target, p.TargetEstimate):
        yield target.source


def test_every_channel_type_is_covered():
    names = {t.__name__ for t in TYPES}
    assert {"Obs", "State", "Cmd", "Belief", "Truth", "Control", "SggpRound", "CfMsg", "ConsensusValues"} <= names


@pytest.mark.parametrize("tp", TYPES, ids=lambda t: t.__name__)
def test_compiled_checks_equal_the_generic_walks(tp):
    rng = random.Random(tp.__name__)
    info = mi.type_info(tp)
    reasons, dims = set(), set()
    for k in range(400):
        msg = _value(info, rng, bad=0.0 if k % 4 == 0 else 0.06)
        # the same message through the wire: what a decoder hands the checks
        got = msgspec.msgpack.Decoder(tp).decode(p.encode(msg))
        assert p._check(got) == p._scan(got)
        reasons.add(p._scan(got))
        for dim in (1, 2, 3):
            try:
                want = p._dims_ok(got, dim)
            except TypeError:
                continue
            assert p._dims_check(got, dim) == want
            dims.add(want)
        for known in (range(4), range(12)):
            assert p._ids_known(got, known) == all(i in known for i in _ids_in(got))
    numeric = [f for f in info.fields if not isinstance(f.type, (mi.StrType, mi.BoolType))]
    if numeric:  # every type with a number in it met a clean message and a planted problem
        assert None in reasons and len(reasons) >= 2, reasons
