"""The plug-in contract of a control law (what the tick plan and the registry rely on).

A law is one object in ``agent.laws.LAWS`` with:

* ``name``, ``equation``: its scenario name (``control.law``) and where it comes from;
* ``needs``: what the tick plan must give it (``global_com``: everyone's state over the
  all-to-all channel; ``target``: a law meaningless without one; ``rng``: a seeded random
  stream per agent, identical across engines);
* ``channels``: the round channels it exchanges on (each registered once, with its wire type,
  by ``agent.protocol.register_round``);
* ``init_memory(n)``: its typed per-row memory (a ``msgspec.Struct``, or None);
* ``exchange(x, cfg, memory, rng)``: a generator that yields the protocol rounds the law needs
  this tick (``agent.exchange.DenseRound`` / ``SparseRound``), receives the neighbours'
  values, and returns the law's new memory. Any number of rounds, fixed or until a local stop
  condition with a bound. The default: no rounds, memory unchanged;
* ``control(x, cfg)``: the acceleration (n_out, dim) [m/s^2]; default ``self(x, cfg.params)``;
* ``columns(memory)`` / ``belief(memory)``: named scalars of the memory for the batch
  engine's timeseries (over all rows) and for a node's belief message (its row);
* ``example``: a scenario and overrides on which the conformance tests run the law in both
  engines (tests/integration/test_equivalence.py iterates over the registry).

Adding a law: one module with a ``LawBase`` subclass, one line in registry.py.
"""

from __future__ import annotations

from collections.abc import Generator
from typing import Any

import msgspec
import numpy as np

__all__ = ["Needs", "LawBase", "RowRng", "no_rounds"]


class Needs(msgspec.Struct, frozen=True):
    """What a law needs from the tick plan."""

    global_com: bool = False
    """Everyone's state (all-to-all channel, O(N^2) messages: not scalable)."""
    target: bool = True
    """The law is meaningless without a target (scenario validation)."""
    rng: bool = False
    """A seeded random stream per agent (``RowRng``), identical in both engines."""


class RowRng:
    """Per-row random streams, pure in (seed, agent id, stream, tick, round).

    Row ``i``'s draws depend only on its agent id, so the batch engine (all rows) and a node
    (one row) draw the same numbers for the same agent, whatever the order they run in.
    """

    def __init__(self, seed: int, ids: np.ndarray, stream: str) -> None:
        self.seed = int(seed)
        self.ids = [int(i) for i in ids]
        self.tag = int.from_bytes(stream.encode()[:8].ljust(8, b"\0"), "little")

    def generators(self, tick: int, round: int = 0) -> list[np.random.Generator]:
        """One fresh generator per row for this (tick, round)."""
        return [np.random.default_rng([self.seed, i, self.tag, int(tick), int(round)]) for i in self.ids]

    def random(self, tick: int, round: int = 0) -> np.ndarray:
        """(n_rows,) uniform draws in [0, 1)."""
        return np.array([g.random() for g in self.generators(tick, round)])


def no_rounds(memory: Any) -> Generator[Any, Any, Any]:
    """An exchange with no rounds that returns ``memory`` (for ``yield from``)."""
    return memory
    yield  # pragma: no cover  (makes this a generator)


class LawBase:
    """Defaults of the contract; a law overrides what it uses."""

    name: str = ""
    equation: str | None = None
    needs: Needs = Needs()
    channels: tuple[str, ...] = ()
    example: tuple[str, tuple[str, ...]] = ("ch2_sine", ("swarm.n=20", "sim.steps=100", "swarm.box_max_m=[30.0, 30.0]",
                                                       "sim.record_every=50"))
    """(scenario, overrides) the conformance tests run this law on (kept small)."""

    @property
    def needs_global_com(self) -> bool:
        return self.needs.global_com

    def init_memory(self, n: int) -> Any:
        return None

    def exchange(self, x, cfg, memory: Any, rng: RowRng | None) -> Generator[Any, Any, Any]:
        """The law's rounds this tick (``cfg`` is the DecideConfig: ``cfg.params`` the gains)."""
        return (yield from no_rounds(memory))

    def control(self, x, cfg) -> np.ndarray:
        return self(x, cfg.params)

    def __call__(self, x, prm) -> np.ndarray:  # pragma: no cover - every law overrides
        raise NotImplementedError

    def columns(self, memory: Any) -> dict[str, float]:
        return {}

    def layers(self, memory: Any) -> dict[str, np.ndarray]:
        """Per-cell pictures of the swarm's law state for observers (Chapter 6: the built map and
        its confidence, (C,) each); empty for most laws."""
        return {}

    def belief(self, memory: Any, row: int = 0) -> dict[str, float]:
        """What controlled row ``row`` reports of its law state (a node's ``Belief.extra`` and
        ``Stats.law``; the batch engine asks for every row)."""
        return {}
