"""Chapter 6 laws: Algorithm 6 (distributed sensor fusion) under a flocking law.

Every measurement step (``sensing.measure_every`` ticks) each agent runs, on channel ``cf``:

* round 0: it sends the cells it observes and their variances V (6.5) (``CfMsg.cells``,
  ``aux``). From its neighbours' lists it knows, per cell, the neighbours that observe it too:
  consensus runs over the observers of a cell only (a non-observer holding m = 0 would pull
  the estimate towards 0);
* rounds 1..l_c: it sends, for those cells in the same order, x^k(l-1) and y^k(l-1) (and in
  round 1 its degree among the cell's observers, for the Metropolis weights), then applies
  one iteration of CF1 (x, the configured filter) and CF2 (y, Metropolis) (agent/mapping/filters.py);
* it fuses E = x (ratio: x / y) with confidence W = y into its own map (agent/mapping/fusion.py).

Messages are sparse: only the cells the sender observes, never a map tile. The map, the
confidence map and the counters live in the law memory (``MapMemory``, per-row arrays).

The laws differ in their command only:

* ``mapping_multi_com``: Multi-CoM (2.43), i.e. (6.40), tracking the virtual leader;
* ``mapping_mia``: Algorithm 3 (minority of informed agents, agent/control/informed.py);
* ``active_distance``: (6.40) with each agent's lattice distance from Algorithm 7;
* ``active_attract``: (6.46) = alpha-lattice + leader tracking + attraction (Algorithm 8);
* ``active_attract_repulse``: (6.48) = (6.46) + repulsion (Algorithm 9).
"""

from __future__ import annotations

import zlib

import msgspec
import numpy as np

from agent.control.flocking import LAWS as FLOCKING_LAWS
from agent.control.flocking import FlockingParams, LawInputs, local_com, tracking_term
from agent.core.graph import row_sum
from agent.control.informed import INFORMED_LAWS, NavMemory, nav_memory
from agent.control.law import LawBase, Needs
from agent.control.primitives import bump, phi_alpha, sigma_grad, sigma_norm
from agent.exchange import SparseRound
from agent.mapping.active import attraction, confidence_bounds, distance_factor, repulsion
from agent.mapping.filters import cf_step, initial
from agent.mapping.fusion import fuse
from agent.mapping.params import CellObs, covered
from agent.mapping.weights import link_weights
from agent.protocol import RoundMsg, encode, register_round
from agent.control.flocking import alpha_term

__all__ = ["CF", "CfMsg", "MapMemory", "MAPPING_LAWS", "built_map", "map_digest"]

CF = "cf"


class CfMsg(RoundMsg):
    """One round of the consensus filters: per observed cell (round 0: ``cells``), values in
    the order of the sender's round-0 list. Round 0: ``aux`` = V; round 1: ``x``, ``y`` and
    ``aux`` = the sender's degree among each cell's observers; later rounds: ``x``, ``y``."""

    cells: list[int]
    x: list[float]
    y: list[float]
    aux: list[float]


register_round(CF, CfMsg)


class MapMemory(msgspec.Struct):
    """Per-row maps (rows [:n_out]) and counters of the mapping laws."""

    est: np.ndarray
    """(n, C) Ebar: each agent's built map."""
    conf: np.ndarray
    """(n, C) Wbar: its confidence map."""
    acc: np.ndarray
    """(n, C) weighted_literal's running sum W(0..t-1)."""
    avg: np.ndarray
    """(n, C) the normal (unweighted) average of E: the baseline map."""
    count: np.ndarray
    """(n, C) measurement steps in which the agent observed the cell."""
    wasted: np.ndarray
    """(n,) measurements of cells whose confidence was already above W_d^H."""
    sent_msgs: np.ndarray
    """(n,) cf messages sent."""
    sent_bytes: np.ndarray
    """(n,) msgpack bytes of those messages."""
    sent_cells: np.ndarray
    """(n,) per-cell entries in them."""
    steps: int = 0
    """Measurement steps so far."""
    rounds: int = 0
    """cf protocol rounds of the last measurement step (l_c + 1)."""
    nav: NavMemory | None = None
    """mapping_mia: Algorithm 3's memory."""
    d_factor: np.ndarray | None = None
    """active_distance: d_new / d of Algorithm 7 at the last tick."""

    @classmethod
    def fresh(cls, n: int, c: int) -> "MapMemory":
        z = lambda: np.zeros((n, c))  # noqa: E731
        return cls(z(), z(), z(), z(), np.zeros((n, c), dtype=np.int64), np.zeros(n, dtype=np.int64),
                   np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64))


def built_map(mem: MapMemory) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The network's map from the agents' own maps: per cell, the map of the agent with the
    highest confidence (ties: lowest id). (estimate, confidence, normal average, observed) (C,)."""
    best = np.argmax(mem.conf, axis=0)
    cols = np.arange(mem.conf.shape[1])
    seen = mem.count.sum(axis=0) > 0
    # a cell only one weighted_literal step observed has confidence 0 everywhere: take an observer
    best = np.where(mem.conf[best, cols] > 0, best, np.argmax(mem.count, axis=0))
    return mem.est[best, cols], mem.conf[best, cols], mem.avg[best, cols], seen


def map_digest(mem: MapMemory, row: int) -> dict[str, float]:
    """CRC32s of row ``row``'s map and confidence (exact floats: equal digests = equal maps)."""
    return {"map_crc": float(zlib.crc32(np.ascontiguousarray(mem.est[row]).tobytes())),
            "conf_crc": float(zlib.crc32(np.ascontiguousarray(mem.conf[row]).tobytes())),
            "cells_seen": float((mem.count[row] > 0).sum())}


def _neighbour_ids(x: LawInputs) -> list[list[int]]:
    n = x.n_out
    ids = [int(i) for i in x.ids]
    bounds = np.searchsorted(x.edges.i, np.arange(n + 1))
    return [[ids[j] for j in x.edges.j[bounds[i]:bounds[i + 1]].tolist()] for i in range(n)]


def _send(mem: MapMemory, out: list[CfMsg]) -> None:
    for i, msg in enumerate(out):
        mem.sent_msgs[i] += 1
        mem.sent_bytes[i] += len(encode(msg))
        mem.sent_cells[i] += len(msg.x) if msg.round else len(msg.cells)


def mapping_step(x: LawInputs, cfg, mem: MapMemory):
    """One measurement step of Algorithm 6 for the controlled rows (a generator of rounds)."""
    mp = cfg.mapping
    n, tick = x.n_out, x.tick
    ids = [int(i) for i in x.ids]
    obs: CellObs = x.cells if x.cells is not None else CellObs.empty()
    nbrs = _neighbour_ids(x)
    ob = np.searchsorted(obs.row, np.arange(n + 1))
    n_obs = len(obs)
    c1, c2 = mp.c1(cfg.n_agents), mp.c2()

    # round 0: observed cells and their variances
    out = [CfMsg(tick, ids[i], 0, obs.cell[ob[i]:ob[i + 1]].tolist(), [], [], obs.var[ob[i]:ob[i + 1]].tolist())
           for i in range(n)]
    _send(mem, out)
    got = yield SparseRound(CF, 0, out, nbrs)
    link_o, pairs, var_j, sizes = [], [], [], {}
    for i in range(n):
        own = obs.cell[ob[i]:ob[i + 1]]
        for jid in nbrs[i]:
            msg = got[i].get(jid)
            if msg is None or len(msg.aux) != len(msg.cells) or min(msg.aux, default=1.0) <= 0.0:
                continue  # missing, or not a round-0 list (a variance V is > 0): no pull on this link
            sizes[(i, jid)] = len(msg.cells)
            _, ia, ib = np.intersect1d(own, np.asarray(msg.cells, dtype=np.int64), assume_unique=True,
                                       return_indices=True)
            if len(ia):
                link_o.append(ob[i] + ia)
                pairs.append((i, jid, ib))
                var_j.append(np.asarray(msg.aux, dtype=float)[ib])
    if link_o:
        lo = np.concatenate(link_o)
        order = np.argsort(lo, kind="stable")
        lo = lo[order]
        v_j = np.concatenate(var_j)[order]
    else:
        lo, order, v_j = np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    deg = np.bincount(lo, minlength=n_obs)[:n_obs]
    w_self1, w_link1 = link_weights("wd1", obs.var, deg, lo, v_j, deg[lo], c1, c2) if mp.filter == "wd1" \
        else (None, None)
    x_val, y_val = initial(mp.filter, obs.value, obs.var, w_self1 if w_self1 is not None else np.ones(n_obs), c2)

    def gather(rnd_got, field: str, fallback: np.ndarray) -> np.ndarray:
        parts = []
        for (i, jid, ib) in pairs:
            msg = rnd_got[i].get(jid)
            vals = getattr(msg, field) if msg is not None else None
            if vals is None or len(vals) != sizes[(i, jid)]:
                parts.append(None)
            else:
                parts.append(np.asarray(vals, dtype=float)[ib])
        if not parts:
            return np.zeros(0)
        full = np.concatenate([p if p is not None else np.full(len(ib), np.nan) for p, (_, _, ib) in zip(parts, pairs)])
        full = full[order]
        return np.where(np.isnan(full), fallback, full)

    w1 = wm = None
    for r in range(1, mp.cf_rounds + 1):
        out = [CfMsg(tick, ids[i], r, [], x_val[ob[i]:ob[i + 1]].tolist(), y_val[ob[i]:ob[i + 1]].tolist(),
                     deg[ob[i]:ob[i + 1]].astype(float).tolist() if r == 1 else []) for i in range(n)]
        _send(mem, out)
        got = yield SparseRound(CF, r, out, nbrs)
        if r == 1:
            d_j = gather(got, "aux", deg[lo].astype(float))
            d_j = np.where(d_j >= 1.0, d_j, deg[lo])  # a sender's degree on a link it has is >= 1
            w1 = link_weights(mp.filter, obs.var, deg, lo, v_j, d_j, c1, c2)
            wm = link_weights("metropolis", obs.var, deg, lo, v_j, d_j, c1, c2)
        x_j = gather(got, "x", x_val[lo])
        y_j = gather(got, "y", y_val[lo])
        x_val = cf_step(x_val, x_j, w1[0], w1[1], lo)
        y_val = cf_step(y_val, y_j, wm[0], wm[1], lo)
    e = x_val / y_val if mp.filter == "ratio" else x_val
    before = mem.conf[obs.row, obs.cell]
    _, w_high = confidence_bounds(mem.conf, mp.confidence_low, mp.confidence_high, mp.confidence_scale)
    mem.wasted += np.bincount(obs.row[before > w_high[obs.row, 0]], minlength=n)[:n]
    fuse(mem, mp.fusion, obs.row, obs.cell, e, y_val)
    mem.steps += 1
    mem.rounds = mp.cf_rounds + 1
    return mem


def _alpha_term_d(q: np.ndarray, p: np.ndarray, e, n_out: int, prm: FlockingParams, d_rows: np.ndarray) -> np.ndarray:
    """f_i^alpha (2.22) with row i's own lattice distance d_rows[i] [m] (Algorithm 7)."""
    prm = prm.resolved
    z = q[e.j] - q[e.i]
    dist = np.sqrt(np.einsum("ek,ek->e", z, z))
    sn = sigma_norm(z, prm.eps)
    d_alpha = (np.sqrt(1.0 + prm.eps * d_rows[e.i] ** 2) - 1.0) / prm.eps
    grad = phi_alpha(sn, prm.r_alpha, d_alpha, prm.h_alpha, prm.a, prm.b)[:, None] * sigma_grad(z, prm.eps)
    a_ij = bump(sn / prm.r_alpha, prm.h_alpha)
    per_edge = prm.c1_alpha * grad + prm.c2_alpha * a_ij[:, None] * (p[e.j] - p[e.i])
    per_edge[dist > prm.r_m] = 0.0
    return row_sum(e.i, per_edge, n_out)


class _Mapping(LawBase):
    """Common part: Algorithm 6 in ``exchange``; the command in ``control`` (subclasses)."""

    needs = Needs(target=True)
    channels = (CF,)
    example = ("ch6_mapping", ("swarm.n=6", "sim.steps=40", "sim.record_every=20", "sensing.cf_rounds=3",
                               "sensing.measure_every=10"))

    def init_memory(self, n: int):
        return None

    def exchange(self, x: LawInputs, cfg, memory: MapMemory | None, rng):
        mem = memory if memory is not None else MapMemory.fresh(x.n_out, cfg.grid.n_cells)
        self.before(x, cfg, mem)
        if x.tick % cfg.mapping.measure_every == 0:
            mem = yield from mapping_step(x, cfg, mem)
        return mem

    def before(self, x: LawInputs, cfg, mem: MapMemory) -> None:
        """Per-tick memory updates of the flocking part (none by default)."""

    def _covered(self, x: LawInputs, cfg) -> tuple[np.ndarray, np.ndarray]:
        centers = cfg.grid.centers()
        return centers, covered(centers, x.q[:x.n_out], cfg.mapping.cell_range_m)

    def columns(self, memory: MapMemory | None) -> dict[str, float]:
        if memory is None:
            return {}
        seen = memory.count > 0
        conf = memory.conf[seen]
        return {"cells_seen_mean": float(seen.sum(axis=1).mean()),
                "confidence_mean_own": float(conf.mean()) if conf.size else 0.0,
                "cf_messages": float(memory.sent_msgs.sum())}

    def layers(self, memory: MapMemory | None) -> dict[str, np.ndarray]:
        if memory is None:
            return {}
        est, conf, _, seen = built_map(memory)
        return {"map": np.where(seen, est, np.nan), "confidence": np.where(seen, conf, np.nan)}

    def belief(self, memory: MapMemory | None, row: int = 0) -> dict[str, float]:
        if memory is None:
            return {}
        return map_digest(memory, row)


class _MappingMultiCom(_Mapping):
    name = "mapping_multi_com"
    equation = "Algorithm 6 + (6.40) (Multi-CoM, 2.43)"

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        return FLOCKING_LAWS["multi_com"](x, prm)


class _MappingMia(_Mapping):
    name = "mapping_mia"
    equation = "Algorithm 6 + Algorithm 3"
    example = ("ch6_mapping_mia", ("swarm.n=6", "sim.steps=40", "sim.record_every=20", "sensing.cf_rounds=3",
                                   "sensing.measure_every=10", "control.schedule=[]", "targets.0.disappear_s=0.001",
                                   "targets.1.appear_s=0.001"))

    def before(self, x: LawInputs, cfg, mem: MapMemory) -> None:
        mem.nav = nav_memory(x, mem.nav)

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        from dataclasses import replace

        return INFORMED_LAWS["mia"](replace(x, memory=x.memory.nav), prm)


def _tracking(x: LawInputs, prm: FlockingParams) -> np.ndarray:
    n = x.n_out
    return tracking_term(x.q[:n], x.p[:n], x.target_q, x.target_p, x.target_known, prm.c1_mt, prm.c2_mt)


class _ActiveDistance(_Mapping):
    name = "active_distance"
    equation = "Algorithm 6 + (6.40) with Algorithm 7 (distance controller)"
    example = ("ch6_active", ("swarm.n=6", "sim.steps=40", "sim.record_every=20", "sensing.cf_rounds=3",
                              "sensing.measure_every=10", "sensing.confidence_low=5.0"))

    def control(self, x: LawInputs, cfg) -> np.ndarray:
        prm = cfg.params.resolved
        mp = cfg.mapping
        n = x.n_out
        _, cov = self._covered(x, cfg)
        w_low, _ = confidence_bounds(x.memory.conf, mp.confidence_low, mp.confidence_high, mp.confidence_scale)
        c = w_low[:, 0] if mp.c_dist is None and mp.confidence_scale == "mean" else mp.distance_c()
        factor = distance_factor(x.memory.conf, cov, w_low, c)
        x.memory.d_factor = factor
        u = _alpha_term_d(x.q, x.p, x.edges, n, prm, factor * prm.d_m)
        u = u + _tracking(x, prm)
        q_c, p_c = local_com(x.q, x.p, x.edges, n, prm)
        return u + tracking_term(q_c, p_c, x.target_q, x.target_p, x.target_known, prm.c1_mc, prm.c2_mc)

    def columns(self, memory: MapMemory | None) -> dict[str, float]:
        out = super().columns(memory)
        if memory is not None and memory.d_factor is not None:
            out["d_factor_mean"] = float(memory.d_factor.mean())
        return out


class _ActivePotential(_Mapping):
    example = ("ch6_active", ("swarm.n=6", "sim.steps=40", "sim.record_every=20", "sensing.cf_rounds=3",
                              "sensing.measure_every=10", "sensing.confidence_low=5.0",
                              "sensing.confidence_high=20.0"))

    def __init__(self, name: str, repulse: bool, equation: str) -> None:
        self.name, self.repulse, self.equation = name, repulse, equation

    def control(self, x: LawInputs, cfg) -> np.ndarray:

        prm = cfg.params.resolved
        mp = cfg.mapping
        n = x.n_out
        centers, cov = self._covered(x, cfg)
        q = x.q[:n]
        u = alpha_term(x.q, x.p, x.edges, n, prm) + _tracking(x, prm)
        w_low, w_high = confidence_bounds(x.memory.conf, mp.confidence_low, mp.confidence_high, mp.confidence_scale)
        u = u + attraction(q, centers, x.memory.conf, cov, w_low, mp.c_att, mp.cell_range_m, prm.eps, mp.h_active)
        if self.repulse:
            u = u + repulsion(q, centers, x.memory.conf, cov, w_high, mp.c_rep, mp.cell_range_m, prm.eps, mp.h_active)
        return u


MAPPING_LAWS: dict[str, LawBase] = {
    "mapping_multi_com": _MappingMultiCom(),
    "mapping_mia": _MappingMia(),
    "active_distance": _ActiveDistance(),
    "active_attract": _ActivePotential("active_attract", False, "Algorithm 6 + (6.46) (Algorithm 8)"),
    "active_attract_repulse": _ActivePotential("active_attract_repulse", True,
                                               "Algorithm 6 + (6.48) (Algorithms 8 and 9)"),
}
