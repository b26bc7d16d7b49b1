"""The neighbour graph every law and both engines share: directed edges sorted by (i, j) and the
sum over them in edge order (the reason both engines add the same floats in the same order)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Edges", "row_sum"]


@dataclass(frozen=True)
class Edges:
    """Directed neighbour edges: row ``i[e]`` hears agent ``j[e]`` (sorted by (i, j))."""

    i: np.ndarray
    j: np.ndarray

    @staticmethod
    def star(k: int) -> "Edges":
        """Edges of a node's local view [self, k neighbours]: (0, 1), ..., (0, k)."""
        return Edges(np.zeros(k, dtype=np.intp), np.arange(1, k + 1, dtype=np.intp))


def row_sum(rows: np.ndarray, values: np.ndarray, n_out: int) -> np.ndarray:
    """Sum ``values`` (E, dim) into ``n_out`` rows, sequentially in edge order."""
    dim = values.shape[1]
    out = np.empty((n_out, dim))
    for axis in range(dim):
        out[:, axis] = np.bincount(rows, weights=values[:, axis], minlength=n_out)[:n_out]
    return out
