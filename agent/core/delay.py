"""Lockstep radio delay: neighbour states delivered ``d`` ticks late, the same on both engines.

At tick k, agent i hears neighbour j (a link of tick k's radio link set) through the state j
broadcast at tick ``s = max(0, k - d_ij(k))``, with ``d_ij(k) = delay_ticks + u`` and u
uniform in {0, ..., delay_jitter_ticks}, drawn per (seed, i, j, k) by a counter-based hash
(splitmix64): a pure function, so the batch engine (every edge at once) and a node (its own
edges) draw the same delays without sharing a stream. Only the ``state`` channel is delayed:
the rounds of a tick's protocols (consensus, SGGP, MAF ...) happen within the tick, and the
all-to-all channel of Single-CoM is not delayed either.

An agent knows how old each state it uses is (``Neighbourhood.age_ticks``): with
``control.extrapolate_states`` the tick plan advances each neighbour's position by its
velocity over that age (the compensation measured in docs/protocol.md).
"""

from __future__ import annotations

import numpy as np

__all__ = ["DELAY_TAG", "MAX_DELAY_TICKS", "delays", "source_ticks"]

DELAY_TAG = 0xDE1A7
MAX_DELAY_TICKS = 30
"""delay_ticks + delay_jitter_ticks may not exceed this (a node keeps 32 ticks of history)."""


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 arrays (wrapping arithmetic)."""
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def delays(seed: int, i, j, tick: int, base: int, jitter: int) -> np.ndarray:
    """(E,) int64 delay in ticks of each directed edge (receiver ``i``, sender ``j``) at ``tick``."""
    i = np.asarray(i, dtype=np.int64)
    out = np.full(i.shape, int(base), dtype=np.int64)
    if jitter <= 0 or i.size == 0:
        return out
    with np.errstate(over="ignore"):
        h = _mix(np.full(i.shape, (int(seed) * 0x9E3779B97F4A7C15 + DELAY_TAG) & 0xFFFFFFFFFFFFFFFF, dtype=np.uint64))
        h = _mix(h ^ i.astype(np.uint64))
        h = _mix(h ^ np.asarray(j, dtype=np.int64).astype(np.uint64))
        h = _mix(h ^ np.uint64(int(tick) & 0xFFFFFFFFFFFFFFFF))
    return out + (h % np.uint64(int(jitter) + 1)).astype(np.int64)


def source_ticks(tick: int, d: np.ndarray, first: int = 0) -> np.ndarray:
    """The tick whose state each edge delivers at ``tick``: never before the run's (or the
    learning episode's) first tick ``first``."""
    return np.maximum(int(first), int(tick) - np.asarray(d, dtype=np.int64))
