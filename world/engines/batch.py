"""The batch engine: every agent in one process, the same law code as the nodes.

Neighbour search with a compiled cell list (world/sim/radio.py); the laws' kernels compiled
(agent/control/kernel.py: the same bits as the nodes' interpreted run). Each tick runs the tick plan
(agent/tick.py) once with every agent as a row, and answers its exchanges by indexing: every
agent's message reaches exactly the agents whose link set holds it (``answer_batch``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from agent.control import kernel
from agent.control.decide import DecideConfig
from agent.exchange import DelayedStates, answer_batch
from agent.partition.runtime import PartitionConfig, Partitioner
from agent.mapping.params import CellObs
from agent.tick import Rows, Sensing, plan, run_sync
from world.sim.metrics import Recorder
from world.sim.sensors import Sensors, target_truth
from world.sim.physics import TargetPath, initial_state, integrate, obstacle_arrays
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
    """The metrics row of this step (world/sim/metrics.py Recorder)."""
    groups: np.ndarray | None = None
    """(n,) target/group index per agent, when groups exist."""
    predators: list[tuple[np.ndarray, np.ndarray] | None] | None = None
    """(q, p) per predator, None while absent (Chapter 5; None: the scenario has none)."""
    law: list[dict[str, float]] | None = None
    """Each agent's report of its law state (``LawBase.belief``: e.g. Chapter 5's chosen safe
    place and the safe places it knows), when the engine has them (None: it has not)."""
    layers: dict[str, np.ndarray] | None = None
    """Per-cell pictures of the law state (``LawBase.layers``: Chapter 6's built map and its
    confidence), when the engine has them."""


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
    rows: Rows | None = None
    """Batch engine: the agents' state after the last tick (law memories, beliefs)."""
    predators: list[list[list[float] | None]] = field(default_factory=list)
    """Recorded predator positions per recorded step (None: absent); empty without predators."""

    def __post_init__(self) -> None:
        for obs in self.observers:  # an observer that wants the result itself (world/runs/partial.py Capture)
            bind = getattr(obs, "bind_result", None)
            if bind is not None:
                bind(self)


def decide_config(sc: Scenario) -> DecideConfig:
    """The nodes' own DecideConfig (agent/config.py via world/to_agent.py): one mapping for both engines."""
    from agent.config import decide_config as from_agent_config
    from world.to_agent import agent_config

    return from_agent_config(agent_config(sc))


def target_paths(sc: Scenario) -> list[TargetPath]:
    from world.sim.field import resolve_boustrophedon

    return [TargetPath(resolve_boustrophedon(sc, t) if t.kind == "boustrophedon" else t, sc.sim.dim, sc.sim.dt_s)
            for t in sc.targets]


def make_recorder(sc: Scenario) -> Recorder:
    centers, radii = obstacle_arrays(sc)
    prm = flocking_params(sc)
    gate = tuple(sc.metrics.gate.obstacles) if sc.metrics.gate is not None else None
    return Recorder(r_m=prm.r_m, d_m=prm.d_m, r_prime_m=prm.r_prime_m, collision_m=sc.metrics.collision_distance_m,
                    centers=centers, radii=radii, gate=gate,
                    gate_after_s=sc.metrics.gate.after_s if sc.metrics.gate is not None else 1.0,
                    from_s=sc.metrics.from_s)


def record(res: RunResult, step: int, t_s: float, q: np.ndarray, p: np.ndarray, paths: list[TargetPath],
           extra: dict[str, float] | None = None, groups: np.ndarray | None = None,
           predators: list[tuple[np.ndarray, np.ndarray] | None] | None = None,
           law: Callable[[], list[dict[str, float]] | None] | None = None,
           layers: Callable[[], dict[str, np.ndarray] | None] | None = None) -> None:
    """Record one step; ``law`` / ``layers``: each agent's law report and the law's per-cell
    pictures, asked only when observers listen."""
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
    if predators is not None:
        res.predators.append([None if tr is None else tr[0].tolist() for tr in predators])
    if res.observers:
        frame = Frame(step, t_s, q.copy(), p.copy(), truth, row, None if groups is None else np.asarray(groups).copy(),
                      predators, law() if law is not None else None, layers() if layers is not None else None)
        for obs in res.observers:
            obs(frame)


def law_reports(cfg: DecideConfig, rows: Rows, tick: int) -> Callable[[], list[dict[str, float]] | None]:
    """Every row's report of the law that runs at ``tick`` (for observers: the dashboard)."""
    from agent.laws import get_law

    def reports() -> list[dict[str, float]] | None:
        name = cfg.law_at(max(tick, 0))
        memory = rows.memory.get(name)
        if memory is None:
            return None
        law = get_law(name)
        return [law.belief(memory, i) for i in range(len(rows.ids))]

    return reports


def law_layers(cfg: DecideConfig, rows: Rows, tick: int) -> Callable[[], dict[str, np.ndarray] | None]:
    """The per-cell pictures of the law that runs at ``tick`` (for observers: the dashboard)."""
    from agent.laws import get_law

    def layers() -> dict[str, np.ndarray] | None:
        name = cfg.law_at(max(tick, 0))
        return get_law(name).layers(rows.memory.get(name)) or None

    return layers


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
        "seeds": sorted(a.id for a in agents if a.is_seed),
        "rejected": sum(p.rejected for p in parts),
        "selected": sorted(p.id for p in parts if p.joined_events),
    }


def run_batch(sc: Scenario, progress: Progress | None = None, record_steps: bool = True,
              q0: np.ndarray | None = None, p0: np.ndarray | None = None,
              observers: list[Observer] = (), rows: Rows | None = None, episode: int = 0,
              tick0: int = 0, cfg: DecideConfig | None = None) -> RunResult:
    """Run ``sc.sim.steps`` lockstep ticks; record every ``sim.record_every`` and the last.

    ``rows``: the agents' state to start from (e.g. learned Q tables from a previous episode);
    ``episode``: the learning episode (Chapter 5: the predators' spawn bearings, the law's reset);
    ``tick0``: the agents' tick number of step 0 (episodes continue the numbering, as on the
    wire); ``cfg``: the agents' configuration when it is not ``sc``'s own (episodes: the agents
    keep the run's configuration while the world draws each episode anew).
    The agents' final state is ``RunResult.rows``.
    """
    start = time.perf_counter()
    kernel.compile()  # the laws' kernels as machine code (agent/control/kernel.py; cached after the first run)
    cfg = cfg or decide_config(sc)
    paths = target_paths(sc)
    sensors = Sensors(sc, paths, episode=episode)
    centers, radii = obstacle_arrays(sc)
    q, p = initial_state(sc)
    if q0 is not None:
        q, p = q0.copy(), p0.copy()
    n, dim = q.shape
    dt, steps = sc.sim.dt_s, sc.sim.steps
    if rows is None:
        rows = Rows.start(np.arange(n), dim, PartitionConfig(sc.partition.method, n, sc.partition.rs_seed))
    res = RunResult(scenario=sc, engine="batch", wall_s=0.0, recorder=make_recorder(sc), observers=list(observers))
    delayed = DelayedStates(cfg.seed, cfg.delay_ticks, cfg.delay_jitter_ticks, tick0) \
        if cfg.delay_ticks + cfg.delay_jitter_ticks else None
    for k in range(steps):
        t = k * dt
        if record_steps and k % sc.sim.record_every == 0:
            record(res, k, t, q, p, paths, rows.columns() or None, rows.group,
                   sensors.predator_truth() if sc.predators else None, law_reports(cfg, rows, tick0 + k),
                   law_layers(cfg, rows, tick0 + k))
        obs = sensors.observe(q, p, t)
        sensing = Sensing(tick0 + k, obs.q, obs.p, obs.sensed, centers, radii, obs.predators, episode,
                          obs.cells if obs.cells is not None or cfg.grid is None else CellObs.empty())
        if delayed is None:
            decision = run_sync(plan(cfg, rows, sensing), lambda ex: answer_batch(ex, obs.edges))
        else:
            decision = run_sync(plan(cfg, rows, sensing), lambda ex: delayed.answer(ex, obs.edges, tick0 + k))
        q, p = integrate(q, p, decision.u, dt)
        if progress is not None:
            progress(k + 1, steps)
    if record_steps:
        record(res, steps, steps * dt, q, p, paths, rows.columns() or None, rows.group,
               sensors.predator_truth() if sc.predators else None, law_reports(cfg, rows, tick0 + steps),
               law_layers(cfg, rows, tick0 + steps))
    if rows.partitioners:
        res.extra["partition"] = partition_stats(rows.partitioners)
        if rows.partition_events:
            res.extra["partition_events"] = {str(m): k for m, k in rows.partition_events.items()}
    res.final_q, res.final_p = q, p
    res.rows = rows
    res.extra["informed"] = np.flatnonzero(sensors.informed_agents()).tolist()
    if sensors.field_model is not None:
        _map_outputs(res, sc, sensors, rows)
        if sc.metrics.cf_test_iterations:
            from world.sim.cf_reference import cf_test

            summary, arrays = cf_test(sc, initial_state(sc)[0] if q0 is None else q0)
            res.extra.setdefault("map_summary", {})["filters"] = summary.pop("filters")
            res.extra["map_summary"]["cf_test"] = summary
            res.extra["cf_test_arrays"] = arrays
    res.wall_s = time.perf_counter() - start
    return res


def _map_outputs(res: RunResult, sc: Scenario, sensors: Sensors, rows: Rows) -> None:
    """Chapter 6: the map metrics over the agents' final maps, and the arrays the plots draw."""
    from agent.mapping.law import MapMemory, built_map
    from world.sim.field import map_summary

    mem = next((m for m in rows.memory.values() if isinstance(m, MapMemory)), None)
    if mem is None:
        return
    res.extra["map_summary"] = map_summary(sensors.field_model, mem, sensors.central, sc.sensing, sc.sim.steps,
                                           sc.swarm.n)
    est, conf, avg, seen = built_map(mem)
    res.extra["map_arrays"] = {"truth": sensors.field_model.truth, "estimate": est, "confidence": conf,
                               "normal_average": avg, "observed": seen, "central": sensors.central.estimate(),
                               "measurements": mem.count.sum(axis=0), "cells": tuple(sc.field.cells),
                               "min_m": tuple(sc.field.min_m), "max_m": tuple(sc.field.max_m)}
