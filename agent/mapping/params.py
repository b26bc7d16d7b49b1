"""The mapping's parameters: the ``[sensing]`` keys of Chapter 6 and the map grid.

Declared once here and used by the scenario (world/scenario.py ``Sensing`` extends
``MappingParams``; ``[field]`` extends ``Grid``) and by an agent config (``[sensing]`` and
``[grid]``). Strict like every table: unknown keys and out-of-range values fail when decoding.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec
import numpy as np

__all__ = ["MappingParams", "Grid", "Filter", "Fusion", "FILTERS", "FUSIONS", "MAX_CF_ROUNDS"]

Filter = Literal["wd1", "wd2", "metropolis", "ratio"]
Fusion = Literal["weighted", "weighted_literal", "normal_average"]
FILTERS: tuple[str, ...] = ("wd1", "wd2", "metropolis", "ratio")
FUSIONS: tuple[str, ...] = ("weighted", "weighted_literal", "normal_average")
MAX_CF_ROUNDS = 20000
"""Upper bound on ``sensing.cf_rounds`` (l_c)."""

Pos = Annotated[float, msgspec.Meta(gt=0)]
NonNeg = Annotated[float, msgspec.Meta(ge=0)]
Open01 = Annotated[float, msgspec.Meta(gt=0, lt=1)]


class MappingParams(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """Measurement model (6.3)-(6.5), consensus filters, temporal fusion, active-sensing bounds."""

    cell_range_m: Pos = 1.6
    """r^s of (6.4): an agent measures every cell whose centre is within this distance [m]."""
    c_v: Open01 = 0.01
    """c_v of (6.5): V = (||q_i - q_c^k||^2 + c_v) / (r^s)^2."""
    filter: Filter = "wd2"
    """Consensus filter 1: ``wd1`` (6.15), ``wd2`` (6.21), ``metropolis`` (6.26, plain average),
    ``ratio`` (ours: Metropolis averages of w m and of w, their ratio is (6.7) with w = 1/V)."""
    fusion: Fusion = "weighted"
    """Temporal fusion: ``weighted`` ((6.37)-(6.39) with the sum up to t, from the first
    observation), ``weighted_literal`` ((6.37) as printed: sum to t - 1), ``normal_average``."""
    cf_rounds: Annotated[int, msgspec.Meta(ge=1, le=MAX_CF_ROUNDS)] = 10
    """l_c: consensus iterations per measurement step (one more protocol round announces the
    observed cells and their variances)."""
    measure_every: Annotated[int, msgspec.Meta(ge=1)] = 1
    """Measure and run the filters every this many ticks (a measurement step t of Chapter 6)."""
    c1_w: Pos | None = None
    """Weight Design 1 constant c_1^w; None: 0.99 times the bound (6.18) with |N_i| = n - 1."""
    c2_w: Pos | None = None
    """Weight Design 2 constant c_2^w; None: 0.99 times the bound (6.23)."""
    confidence_low: NonNeg = 0.5e5
    """W_d^L: lower bound of the desired confidence (Algorithms 7, 8)."""
    confidence_high: NonNeg = 1.9e5
    """W_d^H: upper bound (Algorithm 9); measuring a cell above it is a wasted measurement."""
    confidence_scale: Literal["absolute", "mean"] = "absolute"
    """How W_d^L / W_d^H are read (agent/mapping/active.py ``confidence_bounds``): ``absolute``
    as given (as written); ``mean``: the pair divided by its midpoint, times the agent's mean
    confidence over the cells it has seen: the run's own scale (docs/claims.md C6.4). The wasted
    measurements count against the W_d^H in use."""
    c_att: NonNeg = 1.0
    """c_a of Algorithm 8: amplitude of the attractive force."""
    c_rep: NonNeg = 1.0
    """c_r of Algorithm 9: amplitude of the repulsive force."""
    c_dist: Pos | None = None
    """c of Algorithm 7's K^c = d / (mean Delta_W + c); None: W_d^L (the row's, with
    ``confidence_scale = "mean"``)."""
    h_active: Open01 = 0.2
    """h of the bump rho_h (6.42) in phi_att and phi_rep."""

    def c1(self, n_agents: int) -> float:
        """c_1^w in use: the given one, else 0.99 x (6.18) with |N_i| = max(1, n - 1)."""
        if self.c1_w is not None:
            return float(self.c1_w)
        return 0.99 * 2.0 * self.c_v / (self.cell_range_m ** 2 * max(1, n_agents - 1))

    def c2(self) -> float:
        """c_2^w in use: the given one, else 0.99 x (6.23)."""
        return float(self.c2_w) if self.c2_w is not None else 0.99 * self.c_v / self.cell_range_m ** 2

    def distance_c(self) -> float:
        return float(self.c_dist) if self.c_dist is not None else float(self.confidence_low)


class Grid(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    """The map's grid: a rectangle split into cells[0] x cells[1] cells (cell k = ix + nx * iy)."""

    min_m: tuple[float, float] = (0.0, 0.0)
    """Lower-left corner of the field [m]."""
    max_m: tuple[float, float] = (12.0, 12.0)
    """Upper-right corner [m]."""
    cells: tuple[int, int] = (25, 25)
    """Cells along x and along y (C = cells[0] * cells[1])."""

    @property
    def n_cells(self) -> int:
        return int(self.cells[0]) * int(self.cells[1])

    @property
    def size_m(self) -> np.ndarray:
        return np.asarray(self.max_m, dtype=float) - np.asarray(self.min_m, dtype=float)

    def centers(self) -> np.ndarray:
        """(C, 2) cell centres q_c^k [m], k = ix + nx * iy."""
        nx, ny = int(self.cells[0]), int(self.cells[1])
        lo = np.asarray(self.min_m, dtype=float)
        step = self.size_m / np.array([nx, ny], dtype=float)
        ix, iy = np.meshgrid(np.arange(nx), np.arange(ny))
        return np.stack([lo[0] + (ix.ravel() + 0.5) * step[0], lo[1] + (iy.ravel() + 0.5) * step[1]], axis=1)

    def problem(self) -> str | None:
        """A one-line error, or None."""
        if any(int(c) < 1 for c in self.cells):
            return f"cells: need >= 1 cell per axis, got {list(self.cells)}"
        if any(hi <= lo for lo, hi in zip(self.min_m, self.max_m)):
            return f"max_m: must be > min_m on both axes, got {list(self.min_m)} .. {list(self.max_m)}"
        return None


def covered(centers: np.ndarray, q: np.ndarray, r_s: float) -> np.ndarray:
    """(n, C) bool: cell k within r^s of row i (O_i^c of (6.41))."""
    d = q[:, None, :2] - centers[None, :, :]
    return np.einsum("ick,ick->ic", d, d) <= r_s * r_s


def variance(dist2: np.ndarray, r_s: float, c_v: float) -> np.ndarray:
    """V of (6.5) from squared distances: (d^2 + c_v) / r_s^2."""
    return (dist2 + c_v) / (r_s * r_s)


class CellObs:
    """The controlled rows' cell measurements of one tick (6.3): rows sorted by (row, cell).

    Built by the world for every agent (batch engine) or from one agent's ``Obs.cells`` (a
    node). ``value`` m_i^k = F^k + n_i^k, ``var`` V_i^k of (6.5) (the sensor reports its own
    variance, like any sensor model).
    """

    __slots__ = ("row", "cell", "value", "var")

    def __init__(self, row: np.ndarray, cell: np.ndarray, value: np.ndarray, var: np.ndarray) -> None:
        self.row = np.asarray(row, dtype=np.int64)
        self.cell = np.asarray(cell, dtype=np.int64)
        self.value = np.asarray(value, dtype=float)
        self.var = np.asarray(var, dtype=float)

    @classmethod
    def empty(cls) -> "CellObs":
        return cls(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return len(self.row)

    @classmethod
    def from_wire(cls, cells: list, n_cells: int) -> "CellObs":
        """One row from ``Obs.cells`` (``CellMeasurement``s): cells outside 0..n_cells-1 and
        repeated cells (after the first) are ignored; sorted by cell."""
        seen: dict[int, tuple[float, float]] = {}
        for c in cells:
            if 0 <= c.cell < n_cells and c.cell not in seen and c.var > 0:
                seen[c.cell] = (c.value, c.var)
        keys = sorted(seen)
        return cls(np.zeros(len(keys), np.int64), keys, [seen[k][0] for k in keys], [seen[k][1] for k in keys])
