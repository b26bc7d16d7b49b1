"""`swarm learn`: Chapter 5's learning episodes on the batch engine.

Each episode is a fresh run of the scenario: a new random deployment, new random obstacles
(``[episodes] random_obstacles``) and a new predator spawn bearing, all drawn from
(seed, episode). What the agents learned (their Q tables, the law memory) carries over from
one episode to the next; the safe places, states and actions start afresh (the law resets
them when the episode number changes). One row of ``episodes.csv`` per episode.
"""

from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import msgspec
import numpy as np

from agent.learning.predator import agreement, learned_memory
from agent.learning.topology import topology_step
from world.batch import RunResult, run_batch
from world.radio import link_edges, neighbour_lists
from world.scenario import Obstacle, Scenario

__all__ = ["EpisodeRow", "LearnResult", "episode_scenario", "run_episodes", "write_learning_outputs"]

EPISODE_TAG = 0xE915


def episode_scenario(sc: Scenario, episode: int) -> Scenario:
    """The scenario of one episode: its own seed (deployment), and random obstacles if asked."""
    seed = int(np.random.SeedSequence([sc.seed, EPISODE_TAG, episode]).generate_state(1)[0])
    ep = sc.episodes
    obstacles = list(sc.obstacles)
    if ep.random_obstacles:
        rng = np.random.default_rng([sc.seed, EPISODE_TAG, episode, 1])
        center = (np.asarray(sc.swarm.box_min_m) + np.asarray(sc.swarm.box_max_m)) / 2.0
        obstacles = []
        for _ in range(ep.random_obstacles):
            ang = rng.uniform(0.0, 2.0 * np.pi)
            dist = rng.uniform(*ep.obstacle_distance_m)
            offset = np.zeros(sc.sim.dim)
            offset[0], offset[1] = np.cos(ang), np.sin(ang)
            obstacles.append(Obstacle(center_m=(center + dist * offset).tolist(),
                                      radius_m=float(rng.uniform(*ep.obstacle_radius_m))))
    return msgspec.structs.replace(sc, seed=seed, obstacles=obstacles)


@dataclass
class EpisodeRow:
    episode: int
    agreement: float
    """Largest share of the agents choosing one safe place at the end."""
    connectivity_final: float
    connectivity_min: float
    topology_T: int
    """Sum over the recorded steps after the predator appeared of 5.5.3's T."""
    reward_final: float
    """R = sum_i min(|N_i^alpha|, 6) at the end (true positions)."""
    dq_mean: float
    """Mean |Delta Q| over this episode's Q updates (all agents)."""
    q_abs_max: float
    diverged: bool
    maf_rounds: int
    episode_s: float


@dataclass
class LearnResult:
    scenario: Scenario
    rows: list[EpisodeRow] = field(default_factory=list)
    last: RunResult | None = None
    q: np.ndarray | None = None
    """(n, S, A) the agents' Q tables after the last episode."""


def _neighbour_sets(q: np.ndarray, r_m: float) -> list[set[int]]:
    """Each agent's alpha-neighbours (true positions, within r): the sets 5.5.3's T compares."""
    return [set(js) for js in neighbour_lists(link_edges(q, r_m), len(q))]


def _episode_row(e: int, res: RunResult, sc: Scenario, wall: float) -> EpisodeRow:
    mem = res.rows.memory.get("predator_avoidance") if res.rows is not None else None
    r_m = sc.r_m
    appear = min((p.appear_s for p in sc.predators), default=0.0)
    total_t, prev = 0, None
    for t, q in zip(res.t_s, res.positions):
        cur = _neighbour_sets(q, r_m)
        if prev is not None and t >= appear:
            total_t += topology_step(prev, cur)[0]
        prev = cur
    final_sets = _neighbour_sets(res.final_q, r_m)
    reward = float(sum(min(len(s), sc.learning.reward_cap) for s in final_sets))
    summary = res.recorder.summary()
    if mem is not None:
        agree = agreement(mem.action)
        dq = float(mem.dq_sum.sum() / max(1, int(mem.updates.sum())))
        qmax, div, rounds = mem.q_abs_max, mem.diverged, mem.maf_rounds
    else:
        agree, dq, qmax, div, rounds = 0.0, 0.0, 0.0, False, 0
    return EpisodeRow(e, agree, float(summary["connectivity_final"]), float(summary["connectivity_min"]),
                      int(total_t), reward, dq, float(qmax), bool(div), int(rounds), round(wall, 3))


def run_episodes(sc: Scenario, episodes: int, progress: Callable[[int, int], None] | None = None,
                 q0: np.ndarray | None = None) -> LearnResult:
    """Run ``episodes`` episodes; ``q0`` (n, S, A) starts from learned tables (--load-q)."""
    out = LearnResult(sc)
    rows = None
    if q0 is not None:
        from agent.tick import Rows

        rows = Rows.start(np.arange(sc.swarm.n), sc.sim.dim)
        try:
            rows.memory["predator_avoidance"] = learned_memory(q0, sc.sim.dim, sc.learning, sc.swarm.n)
        except ValueError as exc:
            raise ValueError(f"--load-q: {exc}") from None
    for e in range(episodes):
        sc_e = episode_scenario(sc, e)
        t0 = time.perf_counter()
        res = run_batch(sc_e, rows=rows, episode=e)
        rows = res.rows
        out.rows.append(_episode_row(e, res, sc_e, time.perf_counter() - t0))
        out.last = res
        if progress is not None:
            progress(e + 1, episodes)
    mem = rows.memory.get("predator_avoidance") if rows is not None else None
    out.q = None if mem is None else mem.q
    return out


def summary(rows: list[EpisodeRow]) -> dict[str, object]:
    last = rows[-10:]
    reached = next((r.episode for r in rows if r.agreement >= 1.0), None)
    return {
        "episodes": len(rows),
        "agreement_last10": float(np.mean([r.agreement for r in last])),
        "connectivity_final_last10": float(np.mean([r.connectivity_final for r in last])),
        "topology_T_last10": float(np.mean([r.topology_T for r in last])),
        "reward_final_last10": float(np.mean([r.reward_final for r in last])),
        "dq_mean_last10": float(np.mean([r.dq_mean for r in last])),
        "episodes_to_agreement": reached,
        "q_diverged": any(r.diverged for r in rows),
        "q_abs_max": max(r.q_abs_max for r in rows),
    }


def write_learning_outputs(res: LearnResult, out: Path, method: str, plots: bool = True) -> dict[str, object]:
    out.mkdir(parents=True, exist_ok=True)
    fields = list(EpisodeRow.__dataclass_fields__)
    with open(out / "episodes.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(fields)
        for r in res.rows:
            w.writerow([getattr(r, f) for f in fields])
    sc = res.scenario
    meta = {"scenario": sc.name, "engine": "batch", "method": method, "agents": sc.swarm.n,
            "steps_per_episode": sc.sim.steps, "dt": sc.sim.dt_s, "seed": sc.seed, "summary": summary(res.rows)}
    (out / "metrics.json").write_text(json.dumps(meta, indent=2) + "\n")
    if res.q is not None:
        qdir = out / "q"
        qdir.mkdir(exist_ok=True)
        for i, table in enumerate(res.q):
            np.save(qdir / f"agent-{i}.npy", table)
    if plots:
        from world.learn_plots import plot_learning

        plot_learning(res, out, method)
    return meta
