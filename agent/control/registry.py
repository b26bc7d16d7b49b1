"""Registry of control laws by scenario name (``control.law``).

Every law listed here is exercised in both engines by the tests (equivalence and scenario
registry tests).
"""

from __future__ import annotations

from agent.control.adaptive import ADAPTIVE_LAWS
from agent.control.flocking import LAWS as FLOCKING_LAWS
from agent.control.informed import INFORMED_LAWS
from agent.control.noisy import NOISY_LAWS

NEIGHBOUR_LAWS = {**FLOCKING_LAWS, **INFORMED_LAWS, **ADAPTIVE_LAWS, **NOISY_LAWS}
"""Laws over self + neighbour arrays (everything but the single-sensor tracker and idle)."""

LAW_NAMES: tuple[str, ...] = (*NEIGHBOUR_LAWS, "potential_field", "idle")
"""Every valid ``control.law``. ``idle`` commands u = 0 after the full message exchange:
the benchmark's floor (what the runtime costs without a control law)."""

NEEDS_TARGET: frozenset[str] = frozenset(LAW_NAMES) - {"idle"}
"""Laws that are meaningless without a target."""

NEEDS_GLOBAL_COM: frozenset[str] = frozenset(n for n, law in NEIGHBOUR_LAWS.items() if law.needs_global_com)
"""Laws that need everyone's state (explicit all-to-all channel; not scalable)."""

EQUATION: dict[str, str | None] = {
    **{n: law.equation for n, law in NEIGHBOUR_LAWS.items()}, "potential_field": "2.6-2.11", "idle": None,
}


def rounds_of(name: str) -> tuple[str, ...]:
    """Protocol-round channels a law needs each tick (exchanged like states)."""
    return tuple(getattr(NEIGHBOUR_LAWS.get(name), "rounds", ()))


def get_law(name: str):
    try:
        return NEIGHBOUR_LAWS[name]
    except KeyError:
        raise ValueError(f"unknown control law {name!r}; known: {', '.join(LAW_NAMES)}") from None
