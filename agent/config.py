"""Configuration an agent reads: the law and its gains.

``LawConfig`` is the part of a ``[control]`` table every agent runs: the law, its schedule
and, inherited from ``agent.control.flocking.FlockingParams``, every gain with its one
default. The scenario's ``[control]`` table (world/scenario.py ``Control``) extends it.
"""

from __future__ import annotations

from functools import cached_property
from typing import Annotated

import msgspec

from agent.control.flocking import FlockingParams, gains_of

__all__ = ["SchedulePhase", "LawConfig"]

NonNeg = Annotated[float, msgspec.Meta(ge=0)]
Pos = Annotated[float, msgspec.Meta(gt=0)]


class SchedulePhase(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One entry of ``[[control.schedule]]``."""

    until_s: NonNeg
    """This law runs while t < until_s (phases in increasing order, then control.law)."""
    law: str


class LawConfig(FlockingParams, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The law an agent runs, when, and with which gains (the FlockingParams fields)."""

    law: str = "multi_com"
    """One of agent.control registry names (no_com, single_com, multi_com, potential_field, ...)."""
    lambda1: Pos = 9.0
    """Potential-field gain (2.6), single-sensor law only."""
    p_max_mps: NonNeg | None = None
    """Speed cap ||p_mt^max|| of (2.9), single-sensor law only (None: no cap)."""
    schedule: list[SchedulePhase] = msgspec.field(default_factory=list)
    """Laws that run before ``law``, e.g. a rendezvous with no_com (Algorithm 3, option 2)."""

    @cached_property
    def params(self) -> FlockingParams:
        """The gains alone, as a FlockingParams (hashable: no lists)."""
        return FlockingParams(**gains_of(self))
