"""Chapter 2 flocking laws: No-CoM (2.38), Single-CoM (2.42), Multi-CoM (2.43).

A law is written once over "rows + neighbour edges" so that both engines call the very
same code:

* the batch engine passes every agent's state, ``n_out = n`` and the radio's directed
  edge list ``(ei, ej)`` sorted by ``(i, j)``;
* a distributed node passes ``[self, neighbours sorted by id]``, ``n_out = 1`` and the
  edges ``(0, 1), (0, 2), ...``.

Pairwise terms are computed per edge and summed per row sequentially in edge order, so both
engines add the same floats in the same order; obstacle terms are accumulated obstacle by
obstacle for the same reason. The alpha, beta and local-CoM terms and the three laws run in
compiled kernels (agent/control/kernel.py), the one implementation both engines call; the
numpy primitives (agent/control/primitives.py) are the same maths, for the other laws and as
the kernels' reference in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Annotated, Any, Callable

import msgspec
import numpy as np

from agent.control import kernel
from agent.control.law import LawBase, Needs
from agent.control.primitives import sigma_norm_scalar
from agent.core.graph import Edges

__all__ = [
    "FlockingParams",
    "gains_of",
    "LawInputs",
    "Law",
    "LAWS",
    "alpha_term",
    "beta_term",
    "tracking_term",
    "local_com",
    "alpha_neighbours",
]


def _c2(c1: float, c2: float | None) -> float:
    return 2.0 * float(np.sqrt(c1)) if c2 is None else float(c2)


Pos = Annotated[float, msgspec.Meta(gt=0)]
NonNeg = Annotated[float, msgspec.Meta(ge=0)]
Open01 = Annotated[float, msgspec.Meta(gt=0, lt=1)]

_C2_TERMS = ("alpha", "beta", "mt", "sc", "mc")


class FlockingParams(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True, dict=True):
    """Gains and geometry of the flocking laws (units: metres, seconds).

    The one declaration of every gain, its default and its range: the scenario's
    ``[control]`` table (world/scenario.py ``Control``) and an agent config's ``[control]``
    (agent/config.py) are subclasses. Ranges are checked when decoding (TOML, msgpack);
    constructing directly checks only d_m > 0 and k > 1.

    Fields hold what was given: ``None`` means "the derived default" (c2_* = 2 sqrt(c1_*),
    ...). ``resolved`` is the same gains with those filled in, which is what the laws read.
    Derived geometry (r_m, r_alpha, d_alpha, r_prime_m, d_beta) is computed once, on first
    use. Only scalars, so the struct hashes (noisy.py caches on it).
    """

    d_m: Pos = 7.5
    """Desired inter-agent distance d of the alpha-lattice (2.19)."""
    k: Annotated[float, msgspec.Meta(gt=1)] = 1.2
    """Ratio r / d (interaction range over lattice distance)."""
    eps: Pos = 0.1
    """epsilon of the sigma-norm (2.24)."""
    a: Pos = 5.0
    b: Pos = 5.0
    """Parameters of the action function phi_alpha (0 < a <= b, checked by the scenario)."""
    h_alpha: Open01 = 0.2
    """Bump parameter h of phi_alpha and a_ij."""
    h_beta: Open01 = 0.9
    """Bump parameter h of phi_beta and b_ik."""
    r_prime_ratio: Pos = 0.6
    """r' = r_prime_ratio * r: obstacle sensing range of the beta-agents (2.31)."""
    c1_alpha: NonNeg = 1500.0
    c1_beta: NonNeg = 10000.0
    c1_mt: NonNeg = 3.0
    """Gain of the agent's own target-tracking feedback."""
    c1_sc: NonNeg = 3.0
    """Gain of the global CoM feedback (Single-CoM, 2.42)."""
    c1_mc: NonNeg = 3.0
    """Gain of the local CoM feedback (Multi-CoM, 2.43)."""
    c2_alpha: NonNeg | None = None
    c2_beta: NonNeg | None = None
    c2_mt: NonNeg | None = None
    c2_sc: NonNeg | None = None
    c2_mc: NonNeg | None = None
    """Velocity gains; None: 2 sqrt(c1_*) of the same term."""
    K1: Open01 = 0.95
    """MIA navigation term (Algorithm 1, 0.9 < K1 < 1): weak attraction while ||q - q_t|| > K1 ||q(0) - q_t(0)||."""
    K2: NonNeg = 1000.0
    K3: NonNeg = 1000.0
    K4: Open01 = 0.8
    """MIA damping term (Algorithm 2, 0 < K4 < 1): active while ||q - q_t|| < K4 r."""
    K_dam: NonNeg = 10.0
    c_a: Pos | None = None
    """Adaptive flocking (3.3): d_i = c_a / (|sum phi_beta| + 1) near obstacles (None: d_alpha)."""
    c1_alpha_weak: NonNeg | None = None
    """Adaptive flocking (3.7): c1_alpha' < c1_alpha for agents with < 3 neighbours (None: c1_alpha / 2)."""
    c1_mt_weak: NonNeg | None = None
    """Adaptive flocking (3.8): c1_mt' > c1_mt for agents with < 3 neighbours (None: 2 c1_mt)."""
    weak_neighbours: Annotated[int, msgspec.Meta(ge=1, le=100)] = 3
    """Adaptive flocking (3.7)-(3.8): an agent with fewer alpha-neighbours than this has a weak
    connection and takes the gains c1_alpha', c1_mt' (the text: 3)."""
    r_w_m: NonNeg = 0.0
    """Multi-CoM-Shrink (4.10): noise bound r_w; the law's lattice distance is r - 2 r_w."""
    c_pos: NonNeg = 30.0
    """Multi-CoM-Cohesion (4.18): local position cohesion gain (c_pos = c1_mc makes it No-CoM)."""
    c_ve: NonNeg | None = None
    """Multi-CoM-Cohesion (4.18): local velocity cohesion gain (None: 2 sqrt(c_pos))."""
    cohesion_obstacles: bool = True
    """Multi-CoM-Cohesion: include the beta term (2.30) (the analysis drops it)."""
    consensus_rounds: Annotated[int, msgspec.Meta(ge=1, le=200)] = 5
    """consensus_rendezvous: rounds of average consensus per tick (l)."""

    def __post_init__(self) -> None:
        if self.d_m <= 0 or self.k <= 1.0:
            raise ValueError(f"need d_m > 0 and k > 1, got d_m={self.d_m}, k={self.k}")

    # Derived geometry: cached on the instance on first use (msgspec's dict=True; the cache
    # is not a field, so it is neither encoded nor compared nor hashed).
    @cached_property
    def r_m(self) -> float:
        """r = k d: the interaction range."""
        return self.k * self.d_m

    @cached_property
    def r_alpha(self) -> float:
        return sigma_norm_scalar(self.r_m, self.eps)

    @cached_property
    def d_alpha(self) -> float:
        return sigma_norm_scalar(self.d_m, self.eps)

    @cached_property
    def r_prime_m(self) -> float:
        return self.r_prime_ratio * self.r_m

    @cached_property
    def d_beta(self) -> float:
        return sigma_norm_scalar(self.r_prime_ratio * self.r_m, self.eps)

    @cached_property
    def resolved(self) -> "FlockingParams":
        """These gains as the laws use them: every ``None`` replaced by its derived default and
        every c2_* a float (itself when nothing changes)."""
        fill: dict[str, object] = {f"c2_{t}": _c2(getattr(self, f"c1_{t}"), getattr(self, f"c2_{t}"))
                                   for t in _C2_TERMS}
        if self.c_a is None:
            fill["c_a"] = self.d_alpha
        if self.c1_alpha_weak is None:
            fill["c1_alpha_weak"] = 0.5 * self.c1_alpha
        if self.c1_mt_weak is None:
            fill["c1_mt_weak"] = 2.0 * self.c1_mt
        if self.c_ve is None:
            fill["c_ve"] = _c2(self.c_pos, None)
        if type(self) is FlockingParams and all(getattr(self, k) is not None and getattr(self, k) == v
                                                for k, v in fill.items()):
            return self
        return FlockingParams(**{**gains_of(self), **fill})

    @cached_property
    def kernel_gains(self) -> np.ndarray:
        """The resolved gains as the kernels' (1,) record array (agent/control/kernel.py ``GAINS``)."""
        return kernel.gains_record(self.resolved)


def gains_of(obj: object) -> dict[str, object]:
    """The FlockingParams fields of ``obj`` (e.g. a scenario's [control] table), by name."""
    return {name: getattr(obj, name) for name in FlockingParams.__struct_fields__}


def _alpha_edges(q: np.ndarray, e: Edges, prm: FlockingParams) -> tuple[np.ndarray, np.ndarray]:
    """Per-edge offsets z_ij = q_j - q_i and the mask ||z_ij|| <= r (2.23)."""
    z = q[e.j] - q[e.i]
    dist = np.sqrt(np.einsum("ek,ek->e", z, z))
    return z, dist <= prm.r_m


def alpha_neighbours(q: np.ndarray, e: Edges, prm: FlockingParams) -> Edges:
    """The edges of ``e`` within the interaction range r: the alpha-neighbours N_i^alpha (2.23)."""
    _, mask = _alpha_edges(q, e, prm)
    return Edges(e.i[mask], e.j[mask])


_ids, _f64 = kernel.ids, kernel.f64


def alpha_term(q: np.ndarray, p: np.ndarray, e: Edges, n_out: int, prm: FlockingParams) -> np.ndarray:
    """f_i^alpha (2.22): gradient term plus velocity consensus over alpha-neighbours."""
    return kernel.alpha_rows(_f64(q), _f64(p), _ids(e.i), _ids(e.j), n_out, prm.kernel_gains)


def beta_term(
    q: np.ndarray, p: np.ndarray, centers: np.ndarray, radii: np.ndarray, prm: FlockingParams
) -> np.ndarray:
    """f_i^beta (2.30) over circular/spherical obstacles, accumulated obstacle by obstacle."""
    return kernel.beta_rows(_f64(q), _f64(p), _f64(centers), _f64(radii), prm.kernel_gains)


def tracking_term(
    q: np.ndarray, p: np.ndarray, q_t: np.ndarray, p_t: np.ndarray, known: np.ndarray, c1: float, c2: float
) -> np.ndarray:
    """Linear feedback -c1 (q - q_t) - c2 (p - p_t); zero where the target is unknown."""
    out = -c1 * (q - q_t) - c2 * (p - p_t)
    out[~known] = 0.0
    return out


def local_com(q: np.ndarray, p: np.ndarray, e: Edges, n_out: int, prm: FlockingParams) -> tuple[np.ndarray, np.ndarray]:
    """CoM of N_i^alpha u {i} (2.44): own state plus alpha-neighbours within r."""
    return kernel.com_rows(_f64(q), _f64(p), _ids(e.i), _ids(e.j), n_out, prm.r_m)


@dataclass(frozen=True)
class LawInputs:
    """Everything a flocking law may read. Rows ``[:n_out]`` are the agents to control."""

    q: np.ndarray
    """Positions [m], shape (n_rows, dim): the controlled rows first, then others."""
    p: np.ndarray
    """Velocities [m/s], same shape as q."""
    edges: Edges
    n_out: int
    target_q: np.ndarray
    """Target position estimate per controlled row [m], (n_out, dim)."""
    target_p: np.ndarray
    """Target velocity estimate per controlled row [m/s], (n_out, dim)."""
    target_known: np.ndarray
    """(n_out,) bool: whether the row has any target estimate."""
    obstacle_centers: np.ndarray
    """(K, dim) obstacle centres [m] the rows can see."""
    obstacle_radii: np.ndarray
    """(K,) radii [m]."""
    global_com: tuple[np.ndarray, np.ndarray] | None = None
    """(q_bar, p_bar) of the whole network; only Single-CoM needs it (all-to-all)."""
    memory: Any = None
    """The law's typed per-row memory (rows [:n_out]; its ``init_memory`` Struct, or None)."""
    rng: Any = None
    """Per-row random streams (``agent.control.law.RowRng``) when the law declares ``needs.rng``."""
    tick: int = 0
    """The tick being decided."""
    ids: Any = None
    """(n_rows,) agent id of every view row (controlled rows first)."""
    predators: Any = None
    """Predators the controlled rows sense (``agent.control.decide.Sensed``: mask (n_out, P), pos_m,
    vel_mps), or None when the scenario has none (Chapter 5)."""
    episode: int = 0
    """Learning episode (Chapter 5 runs)."""
    cells: Any = None
    """Cell measurements of the controlled rows (Chapter 6, ``agent.mapping.params.CellObs``), or None."""


Law = LawBase
"""A control law: see agent/control/law.py for the contract."""


class _FlockingLaw(LawBase):
    """u = alpha + beta + own tracking + the law's CoM feedback (one kernel call)."""

    def __init__(self, name: str, mode: int, equation: str) -> None:
        self.name, self.mode, self.equation = name, mode, equation
        self.needs = Needs(global_com=mode == kernel.SINGLE_COM)

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        if self.mode == kernel.SINGLE_COM:
            if x.global_com is None:
                raise ValueError("single_com needs the global CoM (all-to-all channel)")
            q_bar, p_bar = (_f64(np.asarray(v)) for v in x.global_com)
        else:
            q_bar = p_bar = _NO_COM
        e = x.edges
        return kernel.flock_rows(_f64(x.q), _f64(x.p), _ids(e.i), _ids(e.j), x.n_out, _f64(x.target_q),
                                 _f64(x.target_p), np.asarray(x.target_known, dtype=bool), _f64(x.obstacle_centers),
                                 _f64(x.obstacle_radii), prm.kernel_gains, self.mode, q_bar, p_bar)


_NO_COM = np.zeros(0)

LAWS: dict[str, LawBase] = {
    "no_com": _FlockingLaw("no_com", kernel.NO_COM, "2.38"),
    "single_com": _FlockingLaw("single_com", kernel.SINGLE_COM, "2.42"),
    "multi_com": _FlockingLaw("multi_com", kernel.MULTI_COM, "2.43"),
}
