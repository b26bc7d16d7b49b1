"""Numbers in messages: plurals and durations as a person writes them (unit-tested in test_messages)."""

from __future__ import annotations

__all__ = ["plural", "seconds", "packing"]


def plural(k: int, noun: str, many: str | None = None) -> str:
    """'1 process', '2 processes', '1 agent', '30 agents'."""
    if k == 1:
        return f"1 {noun}"
    return f"{k} {many or (noun + 'es' if noun.endswith(('s', 'x', 'sh', 'ch')) else noun + 's')}"


def seconds(x: float) -> str:
    """A duration for a message: '0.5 s', '2 s', '12.3 s', never '0 s' for half a second."""
    return f"{x:.3g} s"


def packing(groups: list[list[int]]) -> str:
    """How agents sit in OS processes: '30 agents in 30 processes (one node actor each)',
    '20 agents in 1 process (20 node actors)', '50 agents in 2 processes (30 and 20 node actors)'."""
    n = sum(len(g) for g in groups)
    sizes = sorted({len(g) for g in groups}, reverse=True)
    if len(groups) == 1:
        inner = plural(n, "node actor")
    elif len(sizes) == 1:
        inner = "one node actor each" if sizes[0] == 1 else f"{sizes[0]} node actors each"
    else:
        inner = " and ".join(str(s) for s in sizes) + " node actors"
    return f"{plural(n, 'agent')} in {plural(len(groups), 'process')} ({inner})"
