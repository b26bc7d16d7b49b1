"""Every claim of the report, from the chapter modules, in order: the one registry (as agent/laws.py
is for the laws). A chapter adds a claim to its own module's ``CLAIMS``; nothing registers by import."""

from __future__ import annotations

from world.report import ch2, ch3, ch4, ch5, ch6
from world.report.claims import Claim, RunSpec

__all__ = ["CLAIMS", "run_specs"]


def _assemble() -> dict[str, Claim]:
    out: dict[str, Claim] = {}
    for chapter in (ch2, ch3, ch4, ch5, ch6):
        for claim in chapter.CLAIMS:
            if claim.id in out:
                raise ValueError(f"claim {claim.id} registered twice")
            out[claim.id] = claim
    return out


CLAIMS: dict[str, Claim] = _assemble()


def run_specs() -> list[RunSpec]:
    """Every run the registered claims need, each once, in registry order."""
    seen: dict[tuple, RunSpec] = {}
    for c in CLAIMS.values():
        for s in c.runs:
            seen.setdefault((s.scenario, s.law, s.overrides, s.tag), s)
    return list(seen.values())
