"""Registry of control laws by scenario name (``control.law``).

Every law here follows the contract of agent/control/law.py, and the tests iterate over this
registry (tests/integration/test_equivalence.py runs every law on both engines; the scenario
tests check every name validates). Adding a law: one module, one line below.
"""

from __future__ import annotations

import numpy as np

from agent.control.adaptive import ADAPTIVE_LAWS
from agent.control.consensus import CONSENSUS_LAWS
from agent.learning.predator import PREDATOR_LAWS
from agent.control.flocking import LAWS as FLOCKING_LAWS
from agent.control.informed import INFORMED_LAWS
from agent.control.law import LawBase, Needs
from agent.control.noisy import NOISY_LAWS
from agent.control.potential_field import POTENTIAL_FIELD_LAWS
from agent.mapping.law import MAPPING_LAWS


class _Idle(LawBase):
    """u = 0 after the full message exchange: the benchmark's floor (the runtime without a law)."""

    name = "idle"
    needs = Needs(target=False)
    example = ("ch2_sine", ("swarm.n=10", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=30", "control.law='idle'"))

    def control(self, x, cfg) -> np.ndarray:
        return np.zeros((x.n_out, x.q.shape[1]))


LAWS: dict[str, LawBase] = {
    **FLOCKING_LAWS, **INFORMED_LAWS, **ADAPTIVE_LAWS, **NOISY_LAWS, **POTENTIAL_FIELD_LAWS,
    **CONSENSUS_LAWS, **PREDATOR_LAWS, **MAPPING_LAWS, "idle": _Idle(),
}
"""Every valid ``control.law`` -> its law object."""

LAW_NAMES: tuple[str, ...] = tuple(LAWS)

NEEDS_TARGET: frozenset[str] = frozenset(n for n, law in LAWS.items() if law.needs.target)
"""Laws that are meaningless without a target."""

NEEDS_GLOBAL_COM: frozenset[str] = frozenset(n for n, law in LAWS.items() if law.needs.global_com)
"""Laws that need everyone's state (explicit all-to-all channel; not scalable)."""

EQUATION: dict[str, str | None] = {n: law.equation for n, law in LAWS.items()}


def get_law(name: str) -> LawBase:
    try:
        return LAWS[name]
    except KeyError:
        raise ValueError(f"unknown control law {name!r}; known: {', '.join(LAW_NAMES)}") from None
