"""`swarm learn`: Chapter 5's learning episodes, on the batch or the processes engine.

Each episode is a fresh run of the scenario: a new random deployment, new random obstacles
(``[episodes] random_obstacles``) and a new predator spawn bearing, all drawn from
(seed, episode) by the world. The agents keep running with the run's own configuration: what
they learned (their Q tables, the law memory) carries over from one episode to the next; the
safe places, states and actions start afresh (the law resets them when the episode number
changes). Tick numbers continue across episodes (episode e's step k is tick
``episode_tick0(sc, e) + k``), so a message of one episode can never be taken for one of the
next. One row of ``episodes.csv`` per episode.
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

from agent.learning.predator import episode_summary, learned_memory
from agent.learning.topology import topology_step
from world.sim.record import RunResult
from world.to_agent import decide_config
from world.engines.batch import run_batch
from world.sim.radio import link_edges, neighbour_lists
from world.scenario import Obstacle, Scenario
from agent.laws import get_law
from world.engines.launch import launch
from world.runs.provenance import provenance
from agent.tick import Rows
from world.viz.learn_plots import plot_learning
from world.words import plural

__all__ = ["EpisodeRow", "LearnResult", "LAST_EPISODES", "summary_line", "episode_scenario", "episode_tick0", "episode_row", "run_episodes",
           "run_episodes_processes", "write_learning_outputs"]

EPISODE_TAG = 0xE915


def episode_tick0(sc: Scenario, episode: int) -> int:
    """The agents' tick number of episode ``episode``'s first step; the tick before it is that
    episode's handshake on the processes engine (tick -1 for episode 0)."""
    return episode * (sc.sim.steps + 1)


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
    largest_group_final: float
    """Share of the agents in the largest connected group at the end (true positions, links
    within r): unlike C = (n - k)/(n - 1), it says how much of the swarm stayed together."""
    topology_T: int
    """Sum over the recorded steps after the predator appeared of 5.5.3's T."""
    reward_final: float
    """R = sum_i min(|N_i^alpha|, 6) at the end (true positions)."""
    dq_mean: float
    """Mean |Delta Q| over this episode's Q updates (all agents)."""
    q_abs_max: float
    diverged: bool
    """Some agent's |Q| passed ``learning.divergence_bound`` (or went non-finite) in this episode."""
    maf_rounds: int
    episode_s: float


@dataclass
class LearnResult:
    scenario: Scenario
    rows: list[EpisodeRow] = field(default_factory=list)
    last: RunResult | None = None
    q: np.ndarray | None = None
    """(n, S, A) the agents' Q tables after the last episode."""
    last_reports: list[dict[str, float]] = field(default_factory=list)
    """Every agent's ``belief`` report at the end of the last episode (actions, safe places)."""
    engine: str = "batch"
    extra: dict[str, object] = field(default_factory=dict)
    """Processes engine: message counts, drops, start-up time of the whole run."""


def _neighbour_sets(q: np.ndarray, r_m: float) -> list[set[int]]:
    """Each agent's alpha-neighbours (true positions, within r): the sets 5.5.3's T compares."""
    return [set(js) for js in neighbour_lists(link_edges(q, r_m), len(q))]


def _largest_group(q: np.ndarray, r_m: float) -> float:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(q)
    e = link_edges(q, r_m)
    _, labels = connected_components(coo_matrix((np.ones(len(e.i)), (e.i, e.j)), shape=(n, n)), directed=False)
    return float(np.bincount(labels).max() / n)


def episode_row(e: int, res: RunResult, sc: Scenario, wall: float, reports: list[dict[str, float]]) -> EpisodeRow:
    """Episode ``e``'s row from the world's recording ``res`` and every agent's report of it
    (``LawBase.belief``: from the batch engine's rows, or from the agents' ``Stats``)."""
    r_m = sc.r_m
    appear = min((p.appear_s for p in sc.predators), default=0.0)
    total_t, prev = 0, None
    for t, q in zip(res.t_s, res.positions):
        cur = _neighbour_sets(q, r_m)
        if prev is not None and t >= appear:
            total_t += topology_step(prev, cur)[0]
        prev = cur
    final_sets = _neighbour_sets(res.final_q, r_m)
    largest = _largest_group(res.final_q, r_m)
    reward = float(sum(min(len(s), sc.learning.reward_cap) for s in final_sets))
    summary = res.recorder.summary()
    ep = episode_summary(reports)
    return EpisodeRow(e, ep["agreement"], float(summary["connectivity_final"]), float(summary["connectivity_min"]),
                      largest, int(total_t), reward, ep["dq_mean"], ep["q_abs_max"], bool(ep["diverged"]),
                      int(ep["maf_rounds"]), round(wall, 3))


def batch_reports(rows) -> list[dict[str, float]]:
    """Every agent's report of the episode its law memory holds (the batch engine's rows)."""

    law = get_law("predator_avoidance")
    mem = rows.memory.get(law.name) if rows is not None else None
    return [law.belief(mem, i) for i in range(len(rows.ids))] if mem is not None else []


def run_episodes(sc: Scenario, episodes: int, progress: Callable[[int, int], None] | None = None,
                 q0: np.ndarray | None = None) -> LearnResult:
    """Run ``episodes`` episodes; ``q0`` (n, S, A) starts from learned tables (--load-q)."""
    out = LearnResult(sc)
    rows = None
    if q0 is not None:

        rows = Rows.start(np.arange(sc.swarm.n), sc.sim.dim)
        try:
            rows.memory["predator_avoidance"] = learned_memory(q0, sc.sim.dim, sc.learning, sc.swarm.n)
        except ValueError as exc:
            raise ValueError(f"--load-q: {exc}") from None
    cfg = decide_config(sc)
    for e in range(episodes):
        sc_e = episode_scenario(sc, e)
        t0 = time.perf_counter()
        res = run_batch(sc_e, rows=rows, episode=e, tick0=episode_tick0(sc, e), cfg=cfg)
        rows = res.rows
        out.last_reports = batch_reports(rows)
        out.rows.append(episode_row(e, res, sc_e, time.perf_counter() - t0, out.last_reports))
        out.last = res
        if progress is not None:
            progress(e + 1, episodes)
    mem = rows.memory.get("predator_avoidance") if rows is not None else None
    out.q = None if mem is None else mem.q
    return out


def run_episodes_processes(sc: Scenario, episodes: int, progress: Callable[[int, int], None] | None = None,
                           q0_dir: Path | None = None, log: Callable[[str], None] | None = None,
                           agents_per_process: int | None = None) -> LearnResult:
    """The same episodes with every agent its own node over Zenoh (world/engines/launch.py).

    The agent processes run through all episodes: the world runs one episode after the other
    (``WorldServer.run`` with each episode's scenario and tick numbers), each started by a
    handshake at which every agent reports the episode that just ended (``Stats.law``); the
    last episode is reported at the stop. The agents write their tables at the stop
    (``swarm-agent --save-q``) and start from ``q0_dir`` (``--q-table``) when given.
    """
    import tempfile


    out = LearnResult(sc, engine="processes")
    with tempfile.TemporaryDirectory(prefix="swarm-learn-") as tmp:
        qdir = Path(tmp) / "q"
        extra = ["--save-q", str(qdir)] + (["--q-table", str(q0_dir)] if q0_dir is not None else [])
        runs: list[tuple[int, RunResult, Scenario, float]] = []
        held = {}

        async def body(world):
            held["world"] = world
            for e in range(episodes):
                sc_e = episode_scenario(sc, e)
                t0 = time.perf_counter()
                res = await world.run(sc_e, episode=e, tick0=episode_tick0(sc, e))
                runs.append((e, res, sc_e, time.perf_counter() - t0))
                if progress is not None:
                    progress(e + 1, episodes)
            return None

        launch(sc, body, log=log, agents_per_process=agents_per_process, extra_agent_args=extra)
        world = held["world"]
        for e, res, sc_e, wall in runs:
            got = world.reports.get(e, {})
            if len(got) < sc.swarm.n:
                missing = sorted(set(range(sc.swarm.n)) - set(got))
                log_warn = log or (lambda m: None)
                log_warn(f"swarm learn: episode {e}: no report from agents {missing[:20]}")
            reports = [got[i] for i in sorted(got)]
            out.rows.append(episode_row(e, res, sc_e, wall, reports))
            out.last, out.last_reports = res, reports
        out.extra = world.message_counts()
        files = sorted(qdir.glob("agent-*.npy"), key=lambda f: int(f.stem.split("-")[1]))
        if len(files) == sc.swarm.n:
            out.q = np.stack([np.load(f) for f in files])
    return out


LAST_EPISODES = 10
"""The ``*_last10`` summary keys average over this many last episodes (all of them when fewer)."""


def summary(rows: list[EpisodeRow]) -> dict[str, object]:
    last = rows[-LAST_EPISODES:]
    reached = next((r.episode for r in rows if r.agreement >= 1.0), None)
    return {
        "episodes": len(rows),
        "last_episodes": len(last),
        "agreement_last10": float(np.mean([r.agreement for r in last])),
        "connectivity_final_last10": float(np.mean([r.connectivity_final for r in last])),
        "largest_group_final_last10": float(np.mean([r.largest_group_final for r in last])),
        "topology_T_last10": float(np.mean([r.topology_T for r in last])),
        "reward_final_last10": float(np.mean([r.reward_final for r in last])),
        "dq_mean_last10": float(np.mean([r.dq_mean for r in last])),
        "episodes_to_agreement": reached,
        "q_diverged": any(r.diverged for r in rows),
        "q_diverged_episode": next((r.episode for r in rows if r.diverged), None),
        "q_abs_max": max(r.q_abs_max for r in rows),
    }


def summary_line(s: dict[str, object], method: str, divergence_bound: float | None = None) -> str:
    """The line ``swarm learn`` prints: the averages say over how many episodes they are."""
    k = s["last_episodes"]
    over = "1 episode" if k == 1 else f"last {k}"
    return (f"swarm learn: {plural(s['episodes'], 'episode')}, method {method}: agreement ({over}) "
            f"{s['agreement_last10']:.2f}, final connectivity ({over}) {s['connectivity_final_last10']:.2f}, "
            f"first full agreement at episode {s['episodes_to_agreement']}, Q diverged: "
            + (f"yes, in episode {s.get('q_diverged_episode')}"
               + (f" (|Q| > {divergence_bound:.3g})" if divergence_bound is not None else "")
               if s["q_diverged"] else "no"))


def write_learning_outputs(res: LearnResult, out: Path, method: str, plots: bool = True,
                           overrides: list[str] | None = None) -> dict[str, object]:
    """episodes.csv, metrics.json (``overrides``: the --set words as typed, for the provenance),
    q/agent-<i>.npy and plots/."""

    out.mkdir(parents=True, exist_ok=True)
    fields = list(EpisodeRow.__dataclass_fields__)
    with open(out / "episodes.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(fields)
        for r in res.rows:
            w.writerow([getattr(r, f) for f in fields])
    sc = res.scenario
    meta = {"scenario": sc.name, "engine": res.engine, "method": method, "agents": sc.swarm.n,
            "steps_per_episode": sc.sim.steps, "dt": sc.sim.dt_s, "seed": sc.seed, "summary": summary(res.rows),
            "provenance": provenance(sc, res.engine, overrides), **res.extra}
    (out / "metrics.json").write_text(json.dumps(meta, indent=2) + "\n")
    if res.q is not None:
        qdir = out / "q"
        qdir.mkdir(exist_ok=True)
        for i, table in enumerate(res.q):
            np.save(qdir / f"agent-{i}.npy", table)
    if plots:

        plot_learning(res, out, method)
    return meta
