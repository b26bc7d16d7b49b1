"""Seeded per-agent random streams (shared by the world's sensor noise and a node's radio loss)."""

from __future__ import annotations

import numpy as np

__all__ = ["agent_rng"]


def agent_rng(seed: int, agent_id: int, stream: str = "noise") -> np.random.Generator:
    """The per-agent random stream, seeded from (seed, agent id, stream name)."""
    tag = int.from_bytes(stream.encode()[:8].ljust(8, b"\0"), "little")
    return np.random.default_rng([seed, agent_id, tag])
