"""The batch engine: every agent in one process, the same law code as the nodes.

Neighbour search with scipy's cKDTree (world/radio.py); each tick builds one global view
(all agents, the radio's edge list) and calls ``agent.control.decide.decide`` on it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from agent.control.decide import DecideConfig, View, decide, global_com, pre_exchange, round_values
from agent.control.registry import NEEDS_GLOBAL_COM
from agent.control.target_info import TargetBeliefs
from agent.partition.runtime import PartitionConfig, Partitioner, alpha_neighbour_lists, update_group
from world.metrics import Recorder
from world.observe import Sensors, target_truth
from world.physics import TargetPath, initial_state, integrate, obstacle_arrays
from world.scenario import Scenario, flocking_params

__all__ = ["RunResult", "Frame", "Observer", "run_batch", "decide_config", "make_recorder", "target_paths", "record"]

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Frame:
    """One recorded step, handed to observers (dashboard, recorders) by either engine."""

    step: int
    t_s: float
    q: np.ndarray
    """(n, dim) ground-truth positions [m]."""
    p: np.ndarray
    """(n, dim) ground-truth velocities [m/s]."""
    targets: list[tuple[np.ndarray, np.ndarray] | None]
    """(q, p) per target, None while absent."""
    row: dict[str, float]
    """The metrics row of this step (world/metrics.py Recorder)."""
    groups: np.ndarray | None = None
    """(n,) target/group index per agent, when groups exist."""


Observer = Callable[[Frame], None]


@dataclass
class RunResult:
    scenario: Scenario
    engine: str
    wall_s: float
    recorder: Recorder
    t_s: list[float] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    """Recorded ground-truth positions, one (n, dim) array per recorded step."""
    targets: list[list[list[float] | None]] = field(default_factory=list)
    """Recorded target positions per recorded step (None: absent)."""
    final_q: np.ndarray | None = None
    final_p: np.ndarray | None = None
    extra: dict[str, object] = field(default_factory=dict)
    observers: list[Observer] = field(default_factory=list)
    """Called at every recorded step (outside the control loop's maths)."""
    groups: list[np.ndarray] = field(default_factory=list)
    """Recorded group (tracked target index) per agent, one (n,) array per recorded step."""


def decide_config(sc: Scenario) -> DecideConfig:
    """The nodes' own DecideConfig (agent/config.py via world/to_agent.py): one mapping for both engines."""
    from agent.config import decide_config as from_agent_config
    from world.to_agent import agent_config

    return from_agent_config(agent_config(sc))


def target_paths(sc: Scenario) -> list[TargetPath]:
    return [TargetPath(t, sc.sim.dim, sc.sim.dt_s) for t in sc.targets]


def make_recorder(sc: Scenario) -> Recorder:
    centers, radii = obstacle_arrays(sc)
    prm = flocking_params(sc)
    gate = tuple(sc.metrics.gate.obstacles) if sc.metrics.gate is not None else None
    return Recorder(r_m=prm.r_m, d_m=prm.d_m, r_prime_m=prm.r_prime_m, collision_m=sc.metrics.collision_distance_m,
                    centers=centers, radii=radii, gate=gate,
                    gate_after_s=sc.metrics.gate.after_s if sc.metrics.gate is not None else 1.0,
                    from_s=sc.metrics.from_s)


def record(res: RunResult, step: int, t_s: float, q: np.ndarray, p: np.ndarray, paths: list[TargetPath],
           extra: dict[str, float] | None = None, groups: np.ndarray | None = None) -> None:
    truth = target_truth(paths, t_s)
    active = [tr for tr in truth if tr is not None]
    tq = active[0][0] if active else None  # CoM error against the lowest-index present target
    if groups is not None and len(paths) > 1:
        extra = dict(extra or {})
        for g, tr in enumerate(truth):
            members = np.asarray(groups) == g
            extra[f"size_g{g}"] = float(members.sum())
            extra[f"com_error_g{g}"] = (float(np.linalg.norm(q[members].mean(axis=0) - tr[0]))
                                        if tr is not None and members.any() else float("nan"))
    row = res.recorder.observe(step, t_s, q, p, tq, extra)
    res.t_s.append(t_s)
    res.positions.append(q.copy())
    res.targets.append([tr[0].tolist() if tr is not None else None for tr in truth])
    if groups is not None:
        res.groups.append(np.asarray(groups).copy())
    if res.observers:
        frame = Frame(step, t_s, q.copy(), p.copy(), truth, row, None if groups is None else np.asarray(groups).copy())
        for obs in res.observers:
            obs(frame)


def _partition_round(k: int, parts: list[Partitioner], obs, group: np.ndarray, assigned: np.ndarray, r_m: float,
                     res: RunResult) -> None:
    """One partition round for every agent, exactly as each node runs it (in id order)."""
    n = len(parts)
    mask = obs.sensed.mask
    nbrs = alpha_neighbour_lists(obs.q, obs.edges.i, obs.edges.j, n, r_m)
    for i, part in enumerate(parts):
        m = part.new_target(mask[i])
        if m is not None:
            dist = float(np.linalg.norm(obs.q[i] - obs.sensed.pos_m[i, m]))
            part.start(m, int(mask[i].sum()), dist, nbrs[i])
            res.extra.setdefault("partition_events", {}).setdefault(str(m), k)
    payloads = {i: part.outgoing(k) for i, part in enumerate(parts) if part.active}
    for i, part in enumerate(parts):
        if part.active:
            part.incoming({j: payloads[j] for j in part.expected() if j in payloads})
    for i, part in enumerate(parts):
        group[i], assigned[i] = update_group(part, int(group[i]), bool(assigned[i]), mask[i])


def partition_stats(parts: list[Partitioner]) -> dict[str, object]:
    """Cost of the partition protocol (a distributed algorithm's cost is part of its result)."""
    agents = [p.agent for p in parts if p.agent is not None]
    return {
        "method": parts[0].cfg.method,
        "events": max(p.events_started for p in parts),
        "rounds": max((p.rounds for p in parts), default=0),
        "messages": sum(p.messages for p in parts),
        "messages_by_kind": {k: sum(a.sent_by_kind.get(k, 0) for a in agents)
                             for k in sorted({k for a in agents for k in a.sent_by_kind})},
        "seed": next((a.id for a in agents if a.is_seed), None),
        "selected": sorted(p.id for p in parts if p.joined_events),
    }


def _memory_columns(memory: dict[str, np.ndarray]) -> dict[str, float] | None:
    """Law state worth a timeseries column (batch engine only: it sees every agent's memory)."""
    if "agreed" not in memory:
        return None
    d = memory["agreed"][:, 0]
    return {"d_alpha_mean": float(d.mean()), "d_alpha_min": float(d.min())}


def run_batch(sc: Scenario, progress: Progress | None = None, record_steps: bool = True,
              q0: np.ndarray | None = None, p0: np.ndarray | None = None,
              observers: list[Observer] = ()) -> RunResult:
    """Run ``sc.sim.steps`` lockstep ticks; record every ``sim.record_every`` and the last."""
    start = time.perf_counter()
    cfg = decide_config(sc)
    paths = target_paths(sc)
    sensors = Sensors(sc, paths)
    centers, radii = obstacle_arrays(sc)
    q, p = initial_state(sc)
    if q0 is not None:
        q, p = q0.copy(), p0.copy()
    n, dim = q.shape
    dt, steps = sc.sim.dt_s, sc.sim.steps
    ids = np.arange(n)
    beliefs = TargetBeliefs.empty(n, dim)
    group = np.zeros(n, dtype=np.int64)
    assigned = np.zeros(n, dtype=bool)
    memory: dict[str, np.ndarray] = {}
    pcfg = PartitionConfig(sc.partition.method, n, sc.partition.rs_seed)
    parts = [Partitioner(i, pcfg) for i in range(n)] if pcfg.method != "none" else []
    res = RunResult(scenario=sc, engine="batch", wall_s=0.0, recorder=make_recorder(sc), observers=list(observers))
    for k in range(steps):
        t = k * dt
        if record_steps and k % sc.sim.record_every == 0:
            record(res, k, t, q, p, paths, _memory_columns(memory), group)
        obs = sensors.observe(q, p, t)
        sent, group = pre_exchange(k, ids, beliefs, group, assigned, obs.sensed)
        if parts:
            _partition_round(k, parts, obs, group, assigned, cfg.params.r_m, res)
        gcom = global_com(obs.q, obs.p) if cfg.law_at(k) in NEEDS_GLOBAL_COM else None
        view = View(tick=k, q=obs.q, p=obs.p, edges=obs.edges, n_out=n, sent=sent,
                    obstacle_centers=centers, obstacle_radii=radii, global_com=gcom, group=group)
        rounds = round_values(cfg, view, memory)
        if rounds:
            view = replace(view, rounds=rounds)
        u, beliefs, memory = decide(cfg, view, memory)
        q, p = integrate(q, p, u, dt)
        if progress is not None:
            progress(k + 1, steps)
    if record_steps:
        record(res, steps, steps * dt, q, p, paths, _memory_columns(memory), group)
    if parts:
        res.extra["partition"] = partition_stats(parts)
    res.final_q, res.final_p = q, p
    res.extra["informed"] = np.flatnonzero(sensors.informed_agents()).tolist()
    res.wall_s = time.perf_counter() - start
    return res
