"""Registry of control laws by scenario name (``control.law``).

Every law listed here is exercised by tests/unit/test_registry.py in both engines.
"""

from __future__ import annotations

from agent.control.flocking import LAWS as FLOCKING_LAWS

LAW_NAMES: tuple[str, ...] = (*FLOCKING_LAWS, "potential_field", "idle")
"""Every valid ``control.law``. ``idle`` commands u = 0 after the full message exchange:
the benchmark's floor (what the runtime costs without a control law)."""

NEEDS_TARGET: frozenset[str] = frozenset(LAW_NAMES) - {"idle"}
"""Laws that are meaningless without a target."""

NEEDS_GLOBAL_COM: frozenset[str] = frozenset(n for n, law in FLOCKING_LAWS.items() if law.needs_global_com)
"""Laws that need everyone's state (explicit all-to-all channel; not scalable)."""

EQUATION: dict[str, str] = {"no_com": "2.38", "single_com": "2.42", "multi_com": "2.43", "potential_field": "2.6-2.11", "idle": None}
