"""Kernels of the Chapter 2 flocking laws: the one implementation both engines call.

The batch engine passes every agent as a row and the radio's edge list; a node passes
``[self, neighbours by id]`` and the star edges (agent/control/flocking.py). Both reach these
kernels through the same functions (``alpha_term``, ``beta_term``, ``local_com``, the No-CoM /
Single-CoM / Multi-CoM laws and target relaying), so both engines add the same floats in the
same order:

* a row's pairwise sum runs over its edges in edge order (neighbours by id), starting at 0.0,
  as ``np.bincount`` summed (what these kernels replaced);
* obstacle terms are added obstacle by obstacle; a law's terms are added in the order alpha,
  beta, own tracking, then the law's CoM feedback;
* each term is the formula of agent/control/primitives.py, operation by operation (those numpy
  functions stay the maths' reference: tests/unit/test_kernel.py). The one difference: a
  squared norm is summed over the axes in order (numpy's einsum pairs the axes of a 3-D vector
  differently, a last-bit difference in 3-D).

The kernels are plain scalar loops over flat row-major arrays (coordinate k of row i at
``i * dim + k``), run two ways from the same source:

* **compiled** (``compile()``): numba machine code with IEEE semantics (no ``fastmath``: no
  reassociation, no fused multiply-add) and ``cache=True``, so a process pays the compilation
  once per installation (``__pycache__``; ~20 CPU s) and afterwards numba's start-up and the
  cache load (~1 CPU s). The batch engine compiles on start; so does a node process started with
  ``swarm-agent --compiled-kernels``;
* **interpreted** (the nodes' default): the same functions run by CPython on flat lists of Python
  floats, the same IEEE double operations in the same order, so the results are the same bits
  (asserted by tests/unit/test_kernel.py on random swarms and end to end by
  tests/integration/test_equivalence.py: the batch engine compiled, the nodes interpreted). A
  node decides one row over ~10 edges a tick, tens of microseconds interpreted (faster than the
  small-array numpy it replaced), and a node process does not pay numba's start-up.

numba is a hard dependency: ``compile()`` imports it and fails loudly when it is missing.
"""

from __future__ import annotations

import math
import types
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

__all__ = ["GAINS", "gains_record", "lower_bound", "f64", "i64", "ids", "alpha_rows", "beta_rows", "com_rows",
           "flock_rows", "relay_best", "pre_exchange_rows", "compile", "is_compiled", "interpreted", "NO_COM",
           "MULTI_COM", "SINGLE_COM"]

GAINS = np.dtype([(name, np.float64) for name in (
    "eps", "r_m", "r_alpha", "d_alpha", "h_alpha", "a", "b", "phi_c", "c1_alpha", "c2_alpha",
    "d_beta", "h_beta", "r_prime_m", "c1_beta", "c2_beta", "c1_mt", "c2_mt", "c1_sc", "c2_sc", "c1_mc", "c2_mc")])
"""The resolved gains as one numpy record (one fast argument for the kernels)."""

NO_COM, MULTI_COM, SINGLE_COM = 0, 1, 2
"""``flock_rows`` modes: the law's feedback after alpha + beta + own tracking."""


def gains_record(prm) -> np.ndarray:
    """The (1,) GAINS array of resolved FlockingParams ``prm`` (a kernel reads ``gains[0].eps``;
    an array, not a record scalar, because numba types arrays fast)."""
    out = np.zeros(1, dtype=GAINS)
    for name in GAINS.names:
        out[name] = abs(prm.a - prm.b) / np.sqrt(4.0 * prm.a * prm.b) if name == "phi_c" else getattr(prm, name)
    return out


def _bump(z, h):
    """rho_h (2.27), as primitives.bump."""
    if z >= 0.0 and z < h:
        return 1.0
    if z >= h and z <= 1.0:
        return 0.5 * (1.0 + math.cos(math.pi * (z - h) / (1.0 - h)))
    return 0.0


def _sigma_1(z):
    return z / math.sqrt(1.0 + z * z)


def _div(a, b):
    """a / b for a divisor b >= +0 (a square root), with IEEE results at b = 0 in both modes."""
    if b == 0.0:
        return math.nan if a != a or a == 0.0 else math.copysign(math.inf, a)
    return a / b


def _zeros(n):
    """n zeros (interpreted: a list; compiled: replaced by an array)."""
    return [0.0] * n


def _zeros_compiled(n):
    return np.zeros(n)


# The kernels read flat row-major arrays: q[i * dim + k] is coordinate k of row i (a compiled
# kernel then never makes a row view; an interpreted one reads a flat list of Python floats).


def _edge_sq(q, a, b, dim):
    """||q_b - q_a||^2 of flat rows starting at a and b, the axes summed in order."""
    sq = 0.0
    for k in range(dim):
        z = q[b + k] - q[a + k]
        sq += z * z
    return sq


def _alpha_pair(q, p, a, b, dim, sq, g, t):
    """Write the alpha term (2.22) of the edge from flat row a to flat row b, ||q_b - q_a||^2 = sq
    (within r), into ``t``. Swapping the rows negates every operand's sign and nothing else, so the
    reverse edge's term is exactly ``-t`` (IEEE rounding is symmetric)."""
    s = math.sqrt(1.0 + g.eps * sq)
    sn = (s - 1.0) / g.eps                                   # sigma-norm (2.24)
    rho = _bump(sn / g.r_alpha, g.h_alpha)
    phi = 0.5 * ((g.a + g.b) * _sigma_1(sn - g.d_alpha + g.phi_c) + (g.a - g.b))
    phi_alpha = rho * phi                                    # (2.25)
    for k in range(dim):
        grad = phi_alpha * ((q[b + k] - q[a + k]) / s)       # phi_alpha n_ij (2.28)
        cons = rho * (p[b + k] - p[a + k])                   # a_ij (p_j - p_i)
        t[k] = g.c1_alpha * grad + g.c2_alpha * cons


def lower_bound(a, lo, hi, x):
    """The first index in ``lo..hi`` of sorted ``a[lo:hi]`` whose value is >= x (hi: none)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


def _find(a, lo, hi, x):
    """Index of ``x`` in sorted ``a[lo:hi]``, or -1."""
    at = lower_bound(a, lo, hi, x)
    return at if at < hi and a[at] == x else -1


def _alpha_rows(q, p, ei, ej, n_out, dim, gains):
    """f^alpha (2.22) of rows 0..n_out-1 over the directed edges (ei, ej), flat."""
    g = gains[0]
    out = _zeros(n_out * dim)
    t = _zeros(dim)
    for e in range(len(ei)):
        a, b = ei[e] * dim, ej[e] * dim
        sq = _edge_sq(q, a, b, dim)
        if math.sqrt(sq) <= g.r_m:
            _alpha_pair(q, p, a, b, dim, sq, g, t)
            for k in range(dim):
                out[a + k] += t[k]
    return out


def _obstacle_beta(q, p, a, dim, y, c, radius, g, out):
    """Add obstacle (flat centre row c of ``y``, radius)'s beta term (2.30) at flat row a to
    ``out[a:a + dim]``, within r'."""
    d2 = 0.0
    for k in range(dim):
        d = q[a + k] - y[c + k]
        d2 += d * d
    dist = math.sqrt(d2)
    mu = _div(radius, dist)
    pn = 0.0                                                 # a_k . p (2.35)
    for k in range(dim):
        pn += _div(q[a + k] - y[c + k], dist) * p[a + k]
    zz = 0.0
    for k in range(dim):
        z = (mu * q[a + k] + (1.0 - mu) * y[c + k]) - q[a + k]  # q_hat - q
        zz += z * z
    if math.sqrt(zz) > g.r_prime_m:
        return
    s = math.sqrt(1.0 + g.eps * zz)
    sn = (s - 1.0) / g.eps
    rho = _bump(sn / g.d_beta, g.h_beta)
    phi_beta = rho * (_sigma_1(sn - g.d_beta) - 1.0)         # (2.34)
    for k in range(dim):
        z = (mu * q[a + k] + (1.0 - mu) * y[c + k]) - q[a + k]
        p_hat = mu * (p[a + k] - _div(q[a + k] - y[c + k], dist) * pn)
        out[a + k] = out[a + k] + (g.c1_beta * (phi_beta * (z / s)) + g.c2_beta * rho * (p_hat - p[a + k]))


def _beta_rows(q, p, centers, radii, n_out, dim, gains):
    """f^beta (2.30) of rows 0..n_out-1, obstacle by obstacle, flat."""
    g = gains[0]
    out = _zeros(n_out * dim)
    for row in range(n_out):
        for o in range(len(radii)):
            _obstacle_beta(q, p, row * dim, dim, centers, o * dim, radii[o], g, out)
    return out


def _com_divide(q, p, n_out, dim, count, qs, ps):
    """qs[i] <- (q_i + qs[i]) / (1 + count[i]), the same for ps."""
    for i in range(n_out):
        c = 1.0 + count[i]
        for k in range(i * dim, (i + 1) * dim):
            qs[k] = (q[k] + qs[k]) / c
            ps[k] = (p[k] + ps[k]) / c


def _com_rows(q, p, ei, ej, n_out, dim, r_m):
    """(q_c, p_c): the CoM of N_i^alpha and i (2.44) of rows 0..n_out-1, flat."""
    qs, ps = _zeros(n_out * dim), _zeros(n_out * dim)
    count = _zeros(n_out)
    for e in range(len(ei)):
        a, b = ei[e] * dim, ej[e] * dim
        if math.sqrt(_edge_sq(q, a, b, dim)) <= r_m:
            for k in range(dim):
                qs[a + k] += q[b + k]
                ps[a + k] += p[b + k]
            count[ei[e]] += 1.0
    _com_divide(q, p, n_out, dim, count, qs, ps)
    return qs, ps


def _track(q, p, q_t, p_t, c1, c2):
    """-c1 (q - q_t) - c2 (p - p_t) for one coordinate."""
    return -c1 * (q - q_t) - c2 * (p - p_t)


def _flock_rows(q, p, ei, ej, n_out, dim, t_q, t_p, known, centers, radii, gains, mode, q_bar, p_bar):
    """The command of No-CoM (2.38), Multi-CoM (2.43) or Single-CoM (2.42) for rows 0..n_out-1,
    flat: ((alpha + beta) + own tracking) + the law's CoM feedback."""
    g = gains[0]
    multi = mode == MULTI_COM
    u = _zeros(n_out * dim)
    q_c, p_c = _zeros(n_out * dim if multi else 0), _zeros(n_out * dim if multi else 0)
    count = _zeros(n_out)
    n_e = len(ei)
    # Rows' edge ranges (edges sorted by (i, j)): an edge (i, j) whose reverse (j, i) is also a
    # controlled row's edge computes the pair once and hands the reverse -t (the same bits).
    first = _zeros(n_out + 1)
    for e in range(n_e):
        first[ei[e] + 1] = e + 1
    for i in range(n_out):
        first[i + 1] = max(first[i + 1], first[i])
    handed = _zeros(n_e * dim)
    has = _zeros(n_e)
    t = _zeros(dim)
    for e in range(n_e):  # alpha terms and (Multi-CoM) the local CoM sums in one pass
        i, j = ei[e], ej[e]
        a, b = i * dim, j * dim
        if has[e] != 0.0:
            for k in range(dim):
                u[a + k] += handed[e * dim + k]
        else:
            sq = _edge_sq(q, a, b, dim)
            if math.sqrt(sq) > g.r_m:
                continue
            _alpha_pair(q, p, a, b, dim, sq, g, t)
            for k in range(dim):
                u[a + k] += t[k]
            if i < j < n_out:
                back = _find(ej, int(first[j]), int(first[j + 1]), i)
                if back >= 0:
                    for k in range(dim):
                        handed[back * dim + k] = -t[k]
                    has[back] = 1.0
        if multi:
            for k in range(dim):
                q_c[a + k] += q[b + k]
                p_c[a + k] += p[b + k]
            count[i] += 1.0
    if multi:
        _com_divide(q, p, n_out, dim, count, q_c, p_c)
    beta = _beta_rows(q, p, centers, radii, n_out, dim, gains)
    for i in range(n_out):
        for x in range(i * dim, (i + 1) * dim):
            v = u[x] + beta[x]
            v = v + (_track(q[x], p[x], t_q[x], t_p[x], g.c1_mt, g.c2_mt) if known[i] else 0.0)
            if mode == MULTI_COM:
                v = v + (_track(q_c[x], p_c[x], t_q[x], t_p[x], g.c1_mc, g.c2_mc) if known[i] else 0.0)
            elif mode == SINGLE_COM:
                k = x if len(q_bar) > dim else x - i * dim  # a (dim,) CoM for every row, or one per row
                v = v + (_track(q_bar[k], p_bar[k], t_q[x], t_p[x], g.c1_sc, g.c2_sc) if known[i] else 0.0)
            u[x] = v
    return u


def _relay_best(stamp, source, target, want, use_want, ei, ej, n_out, relay, best, best_stamp):
    """Fill ``best[i]`` with the view row of row i's freshest estimate among its own and
    (``relay``) its neighbours': largest stamp (an estimate of another target than ``want[i]``
    counts as none, when ``use_want``), then smallest source id, then the earliest candidate (own
    row first, then edges in order): the order ``np.lexsort`` gave (agent/control/target_info.py)."""
    for i in range(n_out):
        best[i] = i
        best_stamp[i] = -1 if use_want and target[i] != want[i] else stamp[i]
    if relay:
        for e in range(len(ei)):
            i, j = ei[e], ej[e]
            s = -1 if use_want and target[j] != want[i] else stamp[j]
            if s > best_stamp[i] or (s == best_stamp[i] and source[j] < source[best[i]]):
                best[i] = j
                best_stamp[i] = s


def _pre_exchange(tick, ids, mask, pos, vel, assigned, group, s_pos, s_vel, s_stamp, s_source, s_target):
    """In place on copies (``agent.control.decide.pre_exchange``): each row's tracked target
    ``group`` and the estimate it sends (``s_*``)."""
    n = len(group)
    m = len(mask[0]) if n else 0
    for i in range(n):
        if m and not assigned[i]:
            for k in range(m):
                if mask[i][k]:
                    group[i] = k
                    break
        if s_target[i] != group[i]:
            s_stamp[i] = -1
            s_source[i] = -1
        s_target[i] = group[i]
        if m and group[i] >= 0:
            k = min(group[i], m - 1)
            if mask[i][k]:
                for d in range(len(s_pos[i])):
                    s_pos[i][d] = pos[i][k][d]
                    s_vel[i][d] = vel[i][k][d]
                s_stamp[i] = tick
                s_source[i] = ids[i]


# ---------------------------------------------------------------- entry points (both modes)


def f64(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous float64 array (itself when it is one): one compiled signature."""
    return a if a.dtype == np.float64 and a.flags.c_contiguous else np.ascontiguousarray(a, dtype=np.float64)


def i64(a: np.ndarray) -> np.ndarray:
    return a if a.dtype == np.int64 and a.flags.c_contiguous else np.ascontiguousarray(a, dtype=np.int64)


def ids(a: np.ndarray) -> np.ndarray:
    return a if a.dtype == np.intp and a.flags.c_contiguous else np.ascontiguousarray(a, dtype=np.intp)


def _flat(*arrays):
    """Each array as a flat list of Python scalars (the interpreted kernels' input)."""
    return [a.ravel().tolist() for a in arrays]


def _flat_in(*arrays):
    """Each array flat, as a view when it is C-contiguous (the compiled kernels' input)."""
    return [a.reshape(-1) for a in arrays]


def _array(flat, n_out, dim):
    return np.asarray(flat, dtype=np.float64).reshape(n_out, dim)


def alpha_rows(q, p, ei, ej, n_out, g):
    """f^alpha (2.22) of rows 0..n_out-1: (n_out, dim). Arrays float64 / intp, ``g`` (1,) GAINS."""
    dim = q.shape[1]
    if _compiled:
        return _array(_C["_alpha_rows"](*_flat_in(q, p), ei, ej, n_out, dim, g), n_out, dim)
    return _array(_alpha_rows(*_flat(q, p, ei, ej), n_out, dim, _floats(g)), n_out, dim)


def beta_rows(q, p, centers, radii, g):
    """f^beta (2.30) of every row of (q, p): (n, dim)."""
    n, dim = q.shape
    if _compiled:
        return _array(_C["_beta_rows"](*_flat_in(q, p, centers), radii, n, dim, g), n, dim)
    return _array(_beta_rows(*_flat(q, p, centers, radii), n, dim, _floats(g)), n, dim)


def com_rows(q, p, ei, ej, n_out, r_m):
    """(q_c, p_c) of rows 0..n_out-1, (n_out, dim) each."""
    dim = q.shape[1]
    if _compiled:
        q_c, p_c = _C["_com_rows"](*_flat_in(q, p), ei, ej, n_out, dim, r_m)
    else:
        q_c, p_c = _com_rows(*_flat(q, p, ei, ej), n_out, dim, r_m)
    return _array(q_c, n_out, dim), _array(p_c, n_out, dim)


def flock_rows(q, p, ei, ej, n_out, t_q, t_p, known, centers, radii, g, mode, q_bar, p_bar):
    """u (n_out, dim) of No-CoM, Multi-CoM or Single-CoM (``mode``); q_bar, p_bar: the global CoM
    (Single-CoM): (dim,) for every row, or (n_out, dim) when rows heard different sets (a host's
    actors that lost different messages), else any (dim,) arrays."""
    dim = q.shape[1]
    if _compiled:
        u = _C["_flock_rows"](*_flat_in(q, p), ei, ej, n_out, dim, *_flat_in(t_q, t_p), known,
                              _flat_in(centers)[0], radii, g, mode, *_flat_in(q_bar, p_bar))
    else:
        u = _flock_rows(*_flat(q, p, ei, ej), n_out, dim, *_flat(t_q, t_p, known, centers, radii), _floats(g), mode,
                        *_flat(q_bar, p_bar))
    return _array(u, n_out, dim)


def relay_best(stamp, source, target, want, use_want, ei, ej, n_out, relay):
    """(n_out,) intp: per row, the view row whose estimate it adopts (``_relay_best``)."""
    best = np.empty(n_out, dtype=np.intp)
    if _compiled:
        _C["_relay_best"](stamp, source, target, want, use_want, ei, ej, n_out, relay, best, np.empty(n_out, np.int64))
        return best
    out = [0] * n_out
    _relay_best(*_flat(stamp, source, target, want), use_want, *_flat(ei, ej), n_out, relay, out, [0] * n_out)
    best[:] = out
    return best


def pre_exchange_rows(tick, ids, mask, pos, vel, assigned, group, s_pos, s_vel, s_stamp, s_source, s_target):
    """Fill ``group`` and the sent estimate ``s_*`` in place (arrays; selection only, no arithmetic)."""
    run = _C["_pre_exchange"] if _compiled else _pre_exchange
    run(tick, ids, mask, pos, vel, assigned, group, s_pos, s_vel, s_stamp, s_source, s_target)


class _Floats:
    """A GAINS record as Python floats (interpreted mode: attribute access without numpy scalars)."""

    def __init__(self, g: np.void) -> None:
        for name in GAINS.names:
            setattr(self, name, float(g[name]))


_FLOATS: dict[bytes, list[_Floats]] = {}


def _floats(gains: np.ndarray) -> list[_Floats]:
    """``gains`` for the interpreted kernels: ``[_Floats]`` (read as ``gains[0].eps`` as well)."""
    key = gains.tobytes()
    out = _FLOATS.get(key)
    if out is None:
        out = _FLOATS[key] = [_Floats(gains[0])]
    return out


_KERNELS = ("_bump", "_sigma_1", "_div", "_zeros", "_edge_sq", "_alpha_pair", "lower_bound", "_find", "_alpha_rows",
            "_obstacle_beta", "_beta_rows", "_com_divide", "_com_rows", "_track", "_flock_rows", "_relay_best",
            "_pre_exchange")
"""Every kernel, callees before callers (a compiled caller binds the compiled callee)."""

_compiled = False
_C: dict = {}
"""The compiled kernels by name, once ``compile()`` ran (the interpreted ones stay this module's)."""


def is_compiled() -> bool:
    """Whether this process runs the compiled kernels."""
    return _compiled


@contextmanager
def interpreted() -> Iterator[None]:
    """Run the kernels interpreted inside the block (tests compare the two modes)."""
    global _compiled
    was, _compiled = _compiled, False
    try:
        yield
    finally:
        _compiled = was


def compile() -> None:
    """Switch this process to the compiled kernels (idempotent): compiles them, or loads them from
    numba's cache, with the argument types the laws use. Raises ImportError without numba."""
    global _compiled
    if _C:
        _compiled = True
        return
    import numba

    jit = numba.njit(cache=True, fastmath=False, error_model="numpy", nogil=True)
    ns = dict(globals())  # the compiled kernels call each other through their own namespace
    for name in _KERNELS:
        f = _zeros_compiled if name == "_zeros" else globals()[name]
        ns[name] = jit(types.FunctionType(f.__code__, ns, name, f.__defaults__, f.__closure__))
    _C.update({name: ns[name] for name in _KERNELS})
    _compiled = True
    q = np.zeros((2, 2))
    q[1, 0] = 1.0
    ei, ej = np.array([0, 1], dtype=np.intp), np.array([1, 0], dtype=np.intp)
    g = gains_record(_WarmGains())
    known = np.ones(2, dtype=np.bool_)
    centers, radii = np.full((1, 2), 5.0), np.ones(1)
    flock_rows(q, q, ei, ej, 2, q, q, known, centers, radii, g, MULTI_COM, q[0], q[0])
    alpha_rows(q, q, ei, ej, 2, g)
    beta_rows(q, q, centers, radii, g)
    com_rows(q, q, ei, ej, 2, 2.0)
    stamps = np.zeros(2, dtype=np.int64)
    relay_best(stamps, stamps, stamps, stamps, True, ei, ej, 2, True)
    sensed = np.zeros((2, 1), dtype=np.bool_)
    pre_exchange_rows(0, stamps, sensed, np.zeros((2, 1, 2)), np.zeros((2, 1, 2)), sensed[:, 0].copy(), stamps.copy(),
                      q.copy(), q.copy(), stamps.copy(), stamps.copy(), stamps.copy())


class _WarmGains:
    """Gains for compiling (any finite values)."""

    def __getattr__(self, name: str) -> float:
        return 1.0 if name not in ("h_alpha", "h_beta") else 0.5
