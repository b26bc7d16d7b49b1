"""SGGP protocol messages and their encoding into a generic ``Round(values, ints)``.

Every message is a broadcast from ``src`` to all its graph neighbours (the transport delivers
it to every neighbour). Messages meant for one neighbour name it in ``dst``; the others
ignore them. The wire layer wraps a message in ``agent.protocol.Round`` with
``values, ints = to_wire(msg)`` and gets it back with ``from_wire(values, ints)``;
``ints[0]`` is the kind code, ``ints[1]`` the sender.

=========  ======  ===========================================================================
kind       code    meaning (Section 3.3.1 step / Remark 2)
=========  ======  ===========================================================================
Cand       1       Steps 2-3: candidate key ``(rank, dist_m, cand)`` flooded hop by hop;
                   ``parent`` = neighbour it was adopted from (-1: own candidacy)
Echo       2       Steps 2-3: "the wave of ``cand`` is complete below me", to ``dst``
Grow       3       Step 4: "I am in generation ``gen`` of seed ``seed``"; ``pfather`` is the
                   father with priority {P} to count me (smallest-id father); the Grow of a
                   same-generation neighbour is its {DB} (direct brother) notice
Count      4       Step 4, counting number CN: per-generation head count of the sender's
                   subtree (``counts[j]`` = members ``j`` generations below it), to ``dst``
Admit      5       Step 4 stop + final "done" broadcast: cut generation ``cut_gen``, whether
                   the component is short of Theta_S, and each counted son's share of the
                   cut generation as ``(son, share)`` pairs
=========  ======  ===========================================================================
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import msgspec

__all__ = [
    "Cand", "Echo", "Grow", "Count", "Admit", "Message", "KIND_CODES", "kind_name",
    "to_wire", "from_wire", "NO_ID",
]

NO_ID = -1
"""Placeholder id (no parent / no father / no seed yet)."""


class _Msg(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    src: int
    """Sender id."""


class Cand(_Msg, frozen=True):
    """Seed candidacy flooded through every agent (extinction wave with echoes)."""

    rank: int
    """0 for a border candidate (<= 4 neighbours), 1 otherwise (fallback, see sggp.py)."""
    dist_m: float
    """Candidate's distance to the new target [m]."""
    cand: int
    """Candidate id (the wave's name)."""
    parent: int
    """Neighbour the sender adopted this wave from (NO_ID if it is the sender's own)."""


class Echo(_Msg, frozen=True):
    """Wave ``cand`` is complete in the sender's subtree; addressed to its wave parent."""

    cand: int
    dst: int


class Grow(_Msg, frozen=True):
    """Seed-growing broadcast: sender's generation and its priority father."""

    seed: int
    gen: int
    """Hop distance from the seed (the seed is generation 0)."""
    pfather: int
    """Father that counts the sender (smallest-id neighbour of generation gen-1); NO_ID for the seed."""
    theta_s: int
    """Predetermined size of the new group (Step 4: broadcast to the sons)."""


class Count(_Msg, frozen=True):
    """Counting number of the sender's subtree, per generation below it, to its priority father."""

    dst: int
    counts: tuple[int, ...]
    """counts[0] = 1 (the sender), counts[j] = its counted descendants j generations down."""


class Admit(_Msg, frozen=True):
    """Decision flowing down the counting tree; the final 'done' broadcast."""

    seed: int
    cut_gen: int
    """Every agent of a generation < cut_gen joins; of generation == cut_gen only its share."""
    short: bool
    """The component has fewer than Theta_S agents: all of them join."""
    shares: tuple[tuple[int, int], ...]
    """(son, how many agents of generation cut_gen in the son's subtree join)."""


Message = Cand | Echo | Grow | Count | Admit

KIND_CODES: dict[type, int] = {Cand: 1, Echo: 2, Grow: 3, Count: 4, Admit: 5}
_BY_CODE = {code: cls for cls, code in KIND_CODES.items()}


def kind_name(msg: Message) -> str:
    return type(msg).__name__


def to_wire(msg: Message) -> tuple[list[float], list[int]]:
    """Flatten a message to ``(values, ints)`` for ``agent.protocol.Round``."""
    head = [KIND_CODES[type(msg)], msg.src]
    match msg:
        case Cand(rank=rank, dist_m=dist, cand=cand, parent=parent):
            return [float(dist)], head + [rank, cand, parent]
        case Echo(cand=cand, dst=dst):
            return [], head + [cand, dst]
        case Grow(seed=seed, gen=gen, pfather=pfather, theta_s=theta):
            return [], head + [seed, gen, pfather, theta]
        case Count(dst=dst, counts=counts):
            return [], head + [dst, *counts]
        case Admit(seed=seed, cut_gen=cut, short=short, shares=shares):
            flat = [x for pair in shares for x in pair]
            return [], head + [seed, cut, int(short), *flat]
    raise TypeError(f"not an SGGP message: {msg!r}")


def from_wire(values: Sequence[float], ints: Sequence[int]) -> Message:
    """Inverse of ``to_wire``; raises ValueError on a malformed payload."""
    ints = [int(x) for x in ints]
    if len(ints) < 2 or ints[0] not in _BY_CODE:
        raise ValueError(f"SGGP payload with unknown kind: ints={ints[:2]}")
    cls, src, rest = _BY_CODE[ints[0]], ints[1], ints[2:]
    want = {Cand: 3, Echo: 2, Grow: 4}.get(cls)
    if want is not None and len(rest) != want:
        raise ValueError(f"SGGP {cls.__name__}: expected {want} ints after the header, got {len(rest)}")
    if cls is Cand:
        if len(values) != 1 or not math.isfinite(values[0]):
            raise ValueError("SGGP Cand: expected one finite distance")
        return Cand(src, rest[0], float(values[0]), rest[1], rest[2])
    if values:
        raise ValueError(f"SGGP {cls.__name__}: unexpected float values")
    if cls is Echo:
        return Echo(src, rest[0], rest[1])
    if cls is Grow:
        return Grow(src, rest[0], rest[1], rest[2], rest[3])
    if cls is Count:
        if len(rest) < 2:
            raise ValueError("SGGP Count: expected dst and at least one count")
        return Count(src, rest[0], tuple(rest[1:]))
    if len(rest) < 3 or (len(rest) - 3) % 2:
        raise ValueError("SGGP Admit: expected seed, cut_gen, short and (son, share) pairs")
    pairs = tuple((rest[k], rest[k + 1]) for k in range(3, len(rest), 2))
    return Admit(src, rest[0], rest[1], bool(rest[2]), pairs)
