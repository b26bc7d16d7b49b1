"""The batch engine: every agent in one process, the same law code as the nodes.

Neighbour search with a compiled cell list (world/sim/radio.py); the laws' kernels compiled
(agent/control/kernel.py: the same bits as the nodes' interpreted run). Each tick runs the tick plan
(agent/tick.py) once with every agent as a row, and answers its exchanges by indexing: every
agent's message reaches exactly the agents whose link set holds it (``answer_batch``).
"""

from __future__ import annotations

import time

import numpy as np

from agent.control import kernel
from agent.control.decide import DecideConfig
from agent.exchange import DelayedStates, answer_batch
from agent.mapping.law import MapMemory, built_map
from agent.mapping.params import CellObs
from agent.partition.runtime import PartitionConfig
from agent.tick import Rows, Sensing, plan, run_sync
from world.scenario import Scenario
from world.sim.cf_reference import cf_test
from world.sim.field import map_summary
from world.sim.physics import initial_state, integrate, obstacle_arrays, target_paths
from world.sim.record import Observer, Progress, RunResult, law_layers, law_reports, make_recorder, partition_stats, record
from world.sim.sensors import Sensors
from world.to_agent import decide_config

__all__ = ["run_batch"]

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
            summary, arrays = cf_test(sc, initial_state(sc)[0] if q0 is None else q0)
            res.extra.setdefault("map_summary", {})["filters"] = summary.pop("filters")
            res.extra["map_summary"]["cf_test"] = summary
            res.extra["cf_test_arrays"] = arrays
    res.wall_s = time.perf_counter() - start
    return res


def _map_outputs(res: RunResult, sc: Scenario, sensors: Sensors, rows: Rows) -> None:
    """Chapter 6: the map metrics over the agents' final maps, and the arrays the plots draw."""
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
