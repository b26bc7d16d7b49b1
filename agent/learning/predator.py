"""Chapter 5: flocking prey that learn where to escape a predator, as one law of the registry.

``predator_avoidance`` is No-CoM flocking (2.38) whose gamma target is the safe place the agent
chose (before it chose one: the scenario's target, the flock's rally point in free space), plus
the beta term (2.30) for obstacles and for predators inside R1 = r' (point obstacles). The agent learns which of the 4 safe places to choose (Section 5.3.2). Per tick:

1. **Alert** (channel ``alert``, one dense round every tick). An agent that senses a predator
   (within R2) and knows no safe places yet, or that has reached its chosen place while the
   predator still comes, computes 4 safe places from its local CoM estimate (2.44) and the
   predator's heading (agent/learning/safe_places.py) and stamps them with the tick and its
   id. Each round every agent sends [stamp, source, places]; it adopts the freshest set it
   hears (largest stamp, then smallest source): the alert floods one hop per tick. The world
   never hands out safe places (our choice for the issue's open point; documented in
   docs/scenarios.md).
2. **Learning** (every ``learning.learn_every_s``, for agents that know safe places): the state
   s_i = [n_p, |N_i^alpha|] (5.2), reward r_i = min(|N_i^alpha|, 6). The first time, a random
   action (Algorithm 5's initialisation); afterwards the agent keeps its action until its state
   changes, then the Q update (5.3) and, by ``learning.method``:

   * ``independent``: greedy/exploring choice on Q_i(s_i', .) alone;
   * ``independent_maf``: the same, then MAF (the ablation: no Q sharing);
   * ``cooperative_literal``: (5.4) written back into Q_i (Algorithm 5 as printed), then MAF;
   * ``cooperative_average``: Q_i(s_i, a_i) <- the mean over {i} u N_i (a convex write-back), then MAF;
   * ``cooperative_sum``: choose on Q_i(s_i', .) + sum_j Q_j(s_j', .) (not written back), then MAF.

   Q values travel only on channel ``q`` (one dense round: [has action, Q_i(s_i, a_i),
   Q_i(s_i', .)]); exploration draws come from the agent's seeded stream (``Needs.rng``).
3. **MAF** (channel ``maf``, Algorithm 4): sparse rounds with a local stop. Every agent sends
   its action and whether it will send again; it waits only for the neighbours that said so,
   adopts the majority of its inclusive neighbourhood (ties keep its own), and stops after a
   round in which neither it nor any neighbour changed, or at ``learning.maf_max_rounds``.

Q persists across episodes (unless ``learning.reset_each_episode``); the safe places, the
state and the action start afresh with each episode (``LawInputs.episode``).
"""

from __future__ import annotations

import logging

import msgspec
import numpy as np

from agent.core.graph import Edges
from agent.control.flocking import LawInputs, alpha_neighbours, alpha_term, beta_term, local_com, tracking_term
from agent.control.law import LawBase, Needs
from agent.exchange import DenseRound, SparseRound
from agent.learning.maf import maf_round
from agent.learning.qlearning import (
    N_DRAWS, coop_average, coop_literal, coop_sum_table, divergence, learning_rates, n_states, q_update, reward,
    select_actions, state_index,
)
from agent.learning.safe_places import safe_places
from agent.protocol import MAX_ABS_PHYS, RoundMsg, Values, register_round

__all__ = ["AlertValues", "QValues", "MafMsg", "LearningMemory", "fresh_memory", "learned_memory", "agreement",
           "episode_summary", "reported_places", "speed_cap", "PREDATOR_LAWS", "ALERT", "Q", "MAF"]

log = logging.getLogger("swarm.learning")

ALERT, Q, MAF = "alert", "q", "maf"
NO_STAMP = -1
NO_ACTION = -1


class AlertValues(Values):
    """The sender's safe places: [stamp tick, source id, 4 x dim coordinates] (stamp -1: none)."""


class QValues(Values):
    """What (5.4) needs from the sender: [has action (0/1), Q(s, a), Q(s', 0..A-1)]."""


class MafMsg(RoundMsg):
    """One MAF round: the sender's action (-1: none yet) and whether it sends next round."""

    action: int
    more: bool


register_round(ALERT, AlertValues)
register_round(Q, QValues)
register_round(MAF, MafMsg)


class LearningMemory(msgspec.Struct):
    """Per-row state of the learning agents (rows [:n_out])."""

    q: np.ndarray
    """(n, S, A) Q tables; kept across episodes."""
    visits: np.ndarray
    """(n, S, A) int64: (5.3) updates of each Q_i(s, a) so far (``alpha_schedule = "visits"``);
    kept and reset with ``q``."""
    episode: int
    state: np.ndarray
    """(n,) current state index s_i (-1: not learning yet)."""
    action: np.ndarray
    """(n,) chosen safe place a_i (-1: none)."""
    places: np.ndarray
    """(n, A, dim) the safe places the row knows [m]."""
    stamp: np.ndarray
    """(n,) tick at which those places were generated (-1: none)."""
    source: np.ndarray
    """(n,) id of the agent that generated them."""
    dq_sum: np.ndarray
    """(n,) sum of |Delta Q| over this episode's updates."""
    updates: np.ndarray
    """(n,) Q updates this episode."""
    maf_rounds: int = 0
    """MAF rounds of the last learning tick (the most any controlled row took)."""
    q_abs_max: float = 0.0
    diverged: bool = False
    """Some controlled row's |Q| passed ``learning.divergence_bound`` (or went non-finite) in this episode."""
    diverged_tick: int = -1
    """The first tick of this episode at which it did (-1: not yet)."""


def fresh_memory(n: int, dim: int, lp, q: np.ndarray | None, episode: int, max_nbrs: int,
                 visits: np.ndarray | None = None) -> LearningMemory:
    shape = (n, n_states(lp.max_predators, max_nbrs), lp.n_actions)
    if q is None or q.shape != shape or lp.reset_each_episode:
        q, visits = np.zeros(shape), None
    if visits is None or visits.shape != shape:
        visits = np.zeros(shape, dtype=np.int64)
    return LearningMemory(q=q, visits=visits, episode=episode, state=np.full(n, -1, dtype=np.int64),
                          action=np.full(n, -1, dtype=np.int64), places=np.zeros((n, lp.n_actions, dim)),
                          stamp=np.full(n, NO_STAMP, dtype=np.int64), source=np.full(n, -1, dtype=np.int64),
                          dq_sum=np.zeros(n), updates=np.zeros(n, dtype=np.int64))


def learned_memory(q: np.ndarray, dim: int, lp, n_agents: int) -> LearningMemory:
    """Memory that starts from learned tables ``q`` (n, S, A); the per-episode state starts afresh
    at the first tick (episode -1 never matches). ValueError if the tables do not fit ``lp``."""
    mem = fresh_memory(len(q), dim, lp, None, -1, lp.max_neighbours_for(n_agents))
    if mem.q.shape != q.shape:
        raise ValueError(f"Q tables of shape {q.shape}; this configuration needs {mem.q.shape}")
    return msgspec.structs.replace(mem, q=np.array(q, dtype=float))


def agreement(action: np.ndarray) -> float:
    """Largest share of the agents (all of them counted) that chose one safe place; 0 if none chose."""
    chosen = action[action >= 0]
    return float(np.bincount(chosen).max() / len(action)) if chosen.size else 0.0


def speed_cap(u: np.ndarray, p: np.ndarray, v_max: float, dt_s: float) -> np.ndarray:
    """The command closest to ``u`` along the same new velocity direction whose velocity after one
    step (p + u dt) has norm <= ``v_max``: rows already within the cap are returned unchanged."""
    v = p + u * dt_s
    speed = np.linalg.norm(v, axis=1, keepdims=True)
    over = speed[:, 0] > v_max
    if not over.any():
        return u
    out = u.copy()
    out[over] = (v[over] * (v_max / speed[over]) - p[over]) / dt_s
    return out


def reported_places(report: dict[str, float]) -> np.ndarray | None:
    """(A, dim) the safe places in a ``belief`` report, None when the agent knows none."""
    if report.get("places_stamp", -1) < 0:
        return None
    rows = []
    while f"place{len(rows)}_x" in report:
        a = len(rows)
        rows.append([report[f"place{a}_{c}"] for c in "xyz" if f"place{a}_{c}" in report])
    return np.array(rows, dtype=float)


def episode_summary(reports: list[dict[str, float]]) -> dict[str, float | bool | int]:
    """One episode of the swarm from every agent's ``belief`` report (either engine):
    agreement, mean |Delta Q| per update, max |Q|, whether Q diverged and the first tick it did
    (-1: it did not), the most MAF rounds."""
    if not reports or any("action" not in r for r in reports):
        return {"agreement": 0.0, "dq_mean": 0.0, "q_abs_max": 0.0, "diverged": False, "diverged_tick": -1,
                "maf_rounds": 0}
    ticks = [int(r["diverged_tick"]) for r in reports if r.get("diverged_tick", -1) >= 0]
    updates = sum(r["updates"] for r in reports)
    return {"agreement": agreement(np.array([int(r["action"]) for r in reports], dtype=np.int64)),
            "dq_mean": float(sum(r["dq_sum"] for r in reports) / max(1.0, updates)),
            "q_abs_max": float(max(r["q_abs_max"] for r in reports)),
            "diverged": any(r["diverged"] > 0 for r in reports),
            "diverged_tick": min(ticks, default=-1),
            "maf_rounds": int(max(r["maf_rounds"] for r in reports))}


class _PredatorAvoidance(LawBase):
    name = "predator_avoidance"
    equation = "2.38 + Algorithms 4-5, (5.2)-(5.4)"
    needs = Needs(target=False, rng=True)
    channels = (ALERT, Q, MAF)
    example = ("ch5_predator", ("swarm.n=10", "sim.steps=150", "sim.record_every=50", "predators.0.appear_s=0.02",
                                "predators.0.spawn_distance_m=55.0", "learning.learn_every_s=0.01"))

    # ------------------------------------------------------------------ rounds
    def exchange(self, x: LawInputs, cfg, memory: LearningMemory | None, rng):
        lp = cfg.learning
        prm = cfg.params.resolved
        n, dim = x.n_out, x.q.shape[1]
        max_nbrs = lp.max_neighbours_for(cfg.n_agents)
        if memory is None or memory.episode != x.episode:
            memory = fresh_memory(n, dim, lp, None if memory is None else memory.q, x.episode, max_nbrs,
                                  None if memory is None else memory.visits)
        mem = memory
        sensed = x.predators.mask if x.predators is not None else np.zeros((n, 0), dtype=bool)
        n_p = sensed.sum(axis=1)
        ae = alpha_neighbours(x.q, x.edges, prm)
        deg = np.bincount(ae.i, minlength=n)[:n]

        # 1. alert: generate where needed, then adopt the freshest set heard (one hop per tick)
        places, stamp, source = mem.places.copy(), mem.stamp.copy(), mem.source.copy()
        com_q, _ = local_com(x.q, x.p, x.edges, n, prm)
        rows = np.arange(n)
        has_act = mem.action >= 0
        reached = np.zeros(n, dtype=bool)
        if has_act.any():
            goal = places[rows, np.maximum(mem.action, 0)]
            reached = has_act & (np.linalg.norm(x.q[:n] - goal, axis=1) <= lp.reach_m)
        for i in np.flatnonzero((n_p > 0) & ((stamp == NO_STAMP) | reached)):
            k = int(np.flatnonzero(sensed[i])[np.argmin(np.linalg.norm(x.predators.pos_m[i, sensed[i]] - x.q[i],
                                                                         axis=1))])
            heading = x.predators.vel_mps[i, k]
            if not np.any(heading):
                heading = com_q[i] - x.predators.pos_m[i, k]
            if not np.any(heading):
                continue
            places[i] = safe_places(com_q[i], heading, lp.safe_distance_m)
            stamp[i], source[i] = x.tick, int(x.ids[i])
        sent = np.concatenate([stamp[:, None].astype(float), source[:, None].astype(float),
                               places.reshape(n, -1)], axis=1)
        got = yield DenseRound(ALERT, 0, sent, AlertValues)
        for e in range(len(x.edges.i)):
            i, j = int(x.edges.i[e]), int(x.edges.j[e])
            s_j, src_j = int(got[j, 0]), int(got[j, 1])
            if not (NO_STAMP <= s_j <= x.tick and 0 <= src_j < cfg.n_agents
                    and np.abs(got[j, 2:]).max(initial=0.0) <= MAX_ABS_PHYS):
                continue  # a stamp from the future, a source outside the run, no positions: a bad payload
            if s_j > stamp[i] or (s_j == stamp[i] and s_j != NO_STAMP and src_j < source[i]):
                stamp[i], source[i] = s_j, src_j
                places[i] = got[j, 2:].reshape(lp.n_actions, dim)
        mem = msgspec.structs.replace(mem, places=places, stamp=stamp, source=source)

        # 2. learning, on learning ticks, for rows that know safe places
        every = max(1, int(round(lp.learn_every_s / cfg.dt_s)))
        if x.tick % every:
            return mem
        active = stamp != NO_STAMP
        s_new = state_index(n_p, deg, lp.max_predators, max_nbrs)
        r = reward(deg, lp.reward_cap)
        first = active & (mem.action < 0)
        upd = active & (mem.action >= 0) & (s_new != mem.state)
        s_old, a_old = np.maximum(mem.state, 0), np.maximum(mem.action, 0)
        rate, visits = learning_rates(mem.visits, s_old, a_old, lp.alpha, lp.alpha_schedule, upd)
        q, dq = q_update(mem.q, s_old, a_old, r, s_new, rate, lp.gamma, upd)
        method = lp.method
        table = q[rows, s_new]
        if method.startswith("cooperative"):
            sent = np.concatenate([(mem.action >= 0)[:, None].astype(float), q[rows, s_old, a_old][:, None],
                                   table], axis=1)
            got = yield DenseRound(Q, 0, sent, QValues)
            valid = got[:, 0] > 0.5
            keep = valid[ae.j]
            qe = Edges(ae.i[keep], ae.j[keep])
            if method == "cooperative_literal":
                q, dq2 = coop_literal(q, s_old, a_old, got[:, 1], qe, n, upd)
            elif method == "cooperative_average":
                q, dq2 = coop_average(q, s_old, a_old, got[:, 1], qe, n, upd)
            else:
                dq2 = np.zeros(n)
                table = coop_sum_table(got[:, 2:], qe, n)
            dq = dq + dq2
            if method != "cooperative_sum":
                table = q[rows, s_new]
        draws = np.array([g.random(N_DRAWS + 1) for g in rng.generators(x.tick)]).reshape(n, N_DRAWS + 1)
        chosen = select_actions(table, lp.exploration, lp.epsilon, lp.temperature, draws[:, :N_DRAWS])
        initial = np.minimum((draws[:, N_DRAWS] * lp.n_actions).astype(np.int64), lp.n_actions - 1)
        action = np.where(first, initial, np.where(upd, chosen, mem.action))
        state = np.where(active, s_new, mem.state)
        q_abs_max, diverged = divergence(q, lp.divergence_bound)
        if diverged and not mem.diverged:
            log.warning("learning: Q diverged in episode %d (max |Q| = %.3g > %.3g = %g r_max / (1 - gamma)), "
                        "method %s", x.episode, q_abs_max, lp.divergence_bound, lp.divergence_k, method)
        rounds = 0
        if lp.uses_maf:
            action, rounds = yield from self._maf(x, ae, action, lp)
        return msgspec.structs.replace(
            mem, q=q, visits=visits, state=state, action=action, dq_sum=mem.dq_sum + dq, updates=mem.updates + upd,
            maf_rounds=rounds, q_abs_max=q_abs_max, diverged=mem.diverged or diverged,
            diverged_tick=mem.diverged_tick if mem.diverged or not diverged else x.tick)

    def _maf(self, x: LawInputs, ae: Edges, action: np.ndarray, lp):
        """Algorithm 4 as sparse rounds with a local stop (see the module docstring)."""
        n = x.n_out
        ids = [int(i) for i in x.ids]
        nbrs = [[] for _ in range(n)]
        for i, j in zip(ae.i.tolist(), ae.j.tolist()):
            nbrs[i].append(ids[j])
        act = action.copy()
        latest: list[dict[int, int]] = [{} for _ in range(n)]
        peers = [set(nb) for nb in nbrs]
        sending = np.ones(n, dtype=bool)
        more = np.ones(n, dtype=bool)
        rounds = np.zeros(n, dtype=np.int64)
        r = 0
        while sending.any():
            more = sending & more & (r + 1 < lp.maf_max_rounds)
            out = [MafMsg(x.tick, ids[i], r, int(act[i]), bool(more[i])) if sending[i] else None for i in range(n)]
            expect = [sorted(peers[i]) if sending[i] and more[i] else None for i in range(n)]
            got = yield SparseRound(MAF, r, out, expect)
            nxt = np.ones(n, dtype=bool)
            for i in range(n):
                if not sending[i]:
                    continue
                rounds[i] = r + 1
                if not more[i]:
                    sending[i] = False
                    continue
                changed_nbr = False
                for j, msg in got[i].items():
                    if not NO_ACTION <= msg.action < lp.n_actions:
                        continue  # not an action of this configuration: a bad payload, ignored
                    if latest[i].get(j, msg.action) != msg.action:
                        changed_nbr = True
                    latest[i][j] = msg.action
                    if not msg.more:
                        peers[i].discard(j)
                changed = False
                if act[i] >= 0:
                    others = [a for a in latest[i].values() if a >= 0]
                    new, flag = maf_round(np.array([act[i], *others], dtype=np.int64),
                                          Edges.star(len(others)), 1, lp.n_actions)
                    changed = bool(flag[0])
                    act[i] = int(new[0])
                nxt[i] = changed or changed_nbr or r == 0
            more = nxt
            r += 1
        return act, int(rounds.max(initial=0))

    # ------------------------------------------------------------------ control
    def control(self, x: LawInputs, cfg) -> np.ndarray:
        prm = cfg.params.resolved
        n = x.n_out
        qo, po = x.q[:n], x.p[:n]
        u = alpha_term(x.q, x.p, x.edges, n, prm)
        centers, radii = x.obstacle_centers, x.obstacle_radii
        if x.predators is not None and x.predators.mask.any():
            # predators as point obstacles: each one any controlled row senses, in index order (a row
            # that does not sense it is farther than R2 >= R1 = r' and gets exactly 0 from it)
            seen = x.predators.mask.any(axis=0)
            first = np.argmax(x.predators.mask, axis=0)
            pos = x.predators.pos_m[first[seen], np.flatnonzero(seen)]
            centers = np.concatenate([centers, pos], axis=0)
            radii = np.concatenate([radii, np.zeros(len(pos))])
        u = u + beta_term(qo, po, centers, radii, prm)
        # gamma target: the chosen safe place; before that, the scenario's target if the row knows
        # one (the flock's rally point in free space, 2.38)
        goal, goal_p, known = x.target_q.copy(), x.target_p.copy(), x.target_known.copy()
        mem: LearningMemory | None = x.memory
        if mem is not None:
            fleeing = mem.action >= 0
            goal[fleeing] = mem.places[np.flatnonzero(fleeing), mem.action[fleeing]]
            goal_p[fleeing] = 0.0
            known = known | fleeing
        u = u + tracking_term(qo, po, goal, goal_p, known, prm.c1_mt, prm.c2_mt)
        lp = cfg.learning
        return u if lp is None or lp.speed_max_mps is None else speed_cap(u, po, lp.speed_max_mps, cfg.dt_s)

    def columns(self, memory: LearningMemory | None) -> dict[str, float]:
        if memory is None:
            return {}
        return {"agreement": agreement(memory.action), "q_abs_max": memory.q_abs_max, "maf_rounds": float(memory.maf_rounds)}

    def belief(self, memory: LearningMemory | None, row: int = 0) -> dict[str, float]:
        """Row ``row``'s episode so far (``episode_summary`` combines the rows of a swarm)."""
        if memory is None:
            return {}
        q_abs_max, _ = divergence(memory.q[row], np.inf)
        out = {"action": float(memory.action[row]), "q_abs_max": q_abs_max,
               "dq_sum": float(memory.dq_sum[row]), "updates": float(memory.updates[row]),
               "maf_rounds": float(memory.maf_rounds), "diverged": float(memory.diverged),
               "diverged_tick": float(memory.diverged_tick),
               "episode": float(memory.episode), "places_stamp": float(memory.stamp[row]),
               "places_source": float(memory.source[row])}
        if memory.stamp[row] >= 0:
            for a, place in enumerate(memory.places[row]):
                out.update({f"place{a}_{'xyz'[k]}": float(v) for k, v in enumerate(place)})
        return out


PREDATOR_LAWS = {"predator_avoidance": _PredatorAvoidance()}
