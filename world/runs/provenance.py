"""Provenance of a run (metrics.json ``provenance``): how to re-make it and how to tell it apart.

``config_hash`` is the deployment handshake's hash (agent.config.config_hash: sorted msgspec JSON,
SHA-256, 16 hex digits) taken over the whole resolved scenario, every key and default included:
two runs with the same hash ran the same scenario. ``swarm report`` compares it with the hash of
the scenario a claim needs (world/report/claims.py) and does not judge a claim on a run that differs.
"""

from __future__ import annotations

import functools
import subprocess
from pathlib import Path
from typing import Any
from agent.config import config_hash

__all__ = ["provenance", "scenario_hash", "version", "commit"]


def scenario_hash(sc: Any) -> str:
    """The handshake's config hash over a resolved Scenario (or any msgspec Struct)."""

    return config_hash(sc)


@functools.cache
def version() -> str:
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as _v

    try:
        return _v("swarmsense")
    except PackageNotFoundError:
        return "unknown"


@functools.cache
def commit() -> str | None:
    """The git commit of the source tree this package runs from (``+dirty`` with local changes);
    None outside a git checkout (e.g. an installed wheel)."""
    here = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "") if head else None


def provenance(sc: Any, engine: str, overrides: list[str] | None) -> dict[str, Any]:
    """The ``provenance`` object of metrics.json. ``overrides``: every ``--set`` as typed (None:
    the caller does not know them, e.g. a run made through the Python API)."""
    return {"scenario": sc.name, "overrides": None if overrides is None else list(overrides), "seed": sc.seed,
            "engine": engine, "version": version(), "commit": commit(), "config_hash": scenario_hash(sc)}
