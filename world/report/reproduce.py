"""`swarm report --reproduce`: every run the claims need, in this process or on a Dask cluster.

``reproduce(out)`` turns each RunSpec of the claims (world/report/claims.py) into tasks: one batch run
per seed (the scenario's own seed first, into ``out/runs/<folder>/`` with recording.rrd and plots;
the other seeds into ``.../seed-<s>/``, metrics and timeseries only), and one learning history per
seed for Chapter 5 (``.../seed-<s>/``, then ``<folder>/metrics.json`` over the seeds). A task is
``run_task`` of one picklable payload (the resolved scenario as msgpack, never a path), so the
same function runs here (``--serial``: a step progress bar) or on the workers of
world/runs/cluster.py (the default: a local cluster on 127.0.0.1, one worker per core; ``--cluster``:
any scheduler), which send the files back. Where a run ran changes no number: the files are the
serial run's, byte for byte but for wall times and the recording's id.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from world.report.claims import FULL_SEEDS, QUICK_SEEDS, RunSpec, spec_seeds
from world.report.registry import run_specs
from world.runs.single import run_task as single_task
from world.runs.cluster import folder_files
from world.scenario import Scenario
from world.runs.provenance import provenance
from world.runs.cluster import Where, failure_summary, run_tasks, write_files
from world.runs.learn import run_episodes, summary, write_learning_outputs

__all__ = ["reproduce", "run_task", "Task", "plan_tasks", "ReproduceFailed"]


class ReproduceFailed(RuntimeError):
    """Some runs failed: ``dirs`` are the ones made (the report can still be built on them)."""

    def __init__(self, message: str, dirs: list[Path]) -> None:
        super().__init__(message)
        self.dirs = dirs


@dataclass
class Task:
    """One run of a reproduce: where its files go and what the worker needs."""

    dest: Path
    label: str
    steps: int
    """Simulation steps it takes (episodes x steps for a learning history): the progress bar's unit."""
    payload: dict[str, Any]


def _learning_spec_seeds(spec: RunSpec, quick: bool) -> tuple[tuple[int, ...], int]:
    seeds = (spec.quick_seeds or spec.seeds) if quick else spec.seeds
    episodes = (spec.quick_episodes or spec.episodes) if quick else spec.episodes
    return seeds, episodes


def plan_tasks(out: Path, specs: list[RunSpec], quick: bool, n_seeds: int) -> list[Task]:
    """The tasks of ``specs``, in the order the serial run makes them."""
    import msgspec


    tasks = []
    for spec in specs:
        sc = spec.resolve(quick)
        folder = out / "runs" / spec.folder
        if spec.episodes:
            seeds, episodes = _learning_spec_seeds(spec, quick)
            for k, seed in enumerate(seeds):
                sc_s = msgspec.structs.replace(sc, seed=seed)
                tasks.append(Task(folder / f"seed-{seed}", f"{spec.folder} seed {seed}", episodes * sc.sim.steps,
                                  {"kind": "learn", "spec": msgspec.msgpack.encode(sc_s), "episodes": episodes,
                                   "plots": k == 0}))
            continue
        overrides = [f"control.law={spec.law!r}", *spec.overrides, *(spec.quick_overrides if quick else ())]
        for k, seed in enumerate(spec_seeds(spec, n_seeds)):
            sc_s = sc if seed is None else msgspec.structs.replace(sc, seed=seed)
            tasks.append(Task(folder if k == 0 else folder / f"seed-{seed}", f"{spec.folder} seed {sc_s.seed}",
                              sc.sim.steps,
                              {"kind": "run", "spec": msgspec.msgpack.encode(sc_s), "record": k == 0,
                               "quick": quick, "overrides": overrides}))
    return tasks


def run_task(payload: dict[str, Any], dest: Path | None = None,
             progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """One task (here or on a Dask worker). With ``dest`` the files are written there; without,
    into a temporary folder and returned as {"files": {relative path: bytes}} for the caller to
    write. A learning task also returns its per-seed ``summary``."""
    import msgspec


    sc = msgspec.msgpack.decode(payload["spec"], type=Scenario)
    if dest is None:
        with tempfile.TemporaryDirectory(prefix="swarm-reproduce-") as tmp:
            out = run_task(payload, Path(tmp), progress)
            out["files"] = folder_files(Path(tmp))
            return out
    t0 = time.perf_counter()
    if payload["kind"] == "learn":

        steps = sc.sim.steps
        res = run_episodes(sc, payload["episodes"],
                           progress=None if progress is None else (lambda e, _t: progress(e * steps, 0)))
        write_learning_outputs(res, dest, sc.learning.method, plots=payload["plots"])
        s = summary(res.rows)
        s.update({key: [getattr(r, key) for r in res.rows]
                  for key in ("agreement", "connectivity_final", "largest_group_final", "topology_T", "reward_final",
                             "dq_mean", "q_abs_max", "diverged")})
        return {"summary": s, "wall_s": time.perf_counter() - t0}
    return single_task({"spec": payload["spec"], "recording": payload["record"], "plots": payload["record"],
                        "overrides": payload["overrides"],
                        "extra": {"reproduce": {"quick": payload["quick"], "overrides": payload["overrides"][1:]}}},
                       dest, progress)


def _write_learning_summaries(out: Path, specs: list[RunSpec], tasks: list[Task], results: dict[Path, dict],
                              quick: bool) -> None:
    """``<folder>/metrics.json`` of each learning spec, over the seeds that finished."""

    for spec in specs:
        if not spec.episodes:
            continue
        sc = spec.resolve(quick)
        folder = out / "runs" / spec.folder
        seeds, episodes = _learning_spec_seeds(spec, quick)
        done = {seed: results[folder / f"seed-{seed}"] for seed in seeds if folder / f"seed-{seed}" in results}
        if not done:
            continue
        overrides = [*spec.overrides, *(spec.quick_overrides if quick else ())]
        doc = {"scenario": sc.name, "law": sc.control.law, "method": sc.learning.method, "agents": sc.swarm.n,
               "steps": sc.sim.steps, "episodes": episodes, "seeds": list(done),
               "wall_s": round(sum(r["wall_s"] for r in done.values()), 1),
               "reproduce": {"quick": quick, "overrides": overrides},
               "provenance": {**provenance(sc, "batch", [f"control.law={spec.law!r}", *overrides]),
                              "seeds": list(done)},
               "learning": {str(seed): r["summary"] for seed, r in done.items()}}
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")


def _serial(tasks: list[Task], quick: bool, quiet: bool) -> dict[Path, dict]:
    from tqdm import tqdm

    bar = None if quiet else tqdm(total=sum(t.steps for t in tasks),
                                  desc="swarm report --reproduce" + (" --quick" if quick else ""), unit="step",
                                  file=sys.stderr, dynamic_ncols=True, mininterval=0.5)
    results: dict[Path, dict] = {}
    try:
        for t in tasks:
            last = [0]

            def progress(done: int, _total: int) -> None:
                if bar is not None and done > last[0]:
                    bar.update(done - last[0])
                    last[0] = done

            if bar is not None:
                bar.set_postfix_str(t.label)
            results[t.dest] = run_task(t.payload, t.dest, progress)
            if bar is not None and last[0] < t.steps:
                bar.update(t.steps - last[0])
    finally:
        if bar is not None:
            bar.close()
    return results


def reproduce(out: Path, quick: bool = False, quiet: bool = False, specs: list[RunSpec] | None = None,
              seeds: int | None = None, where: Any = None) -> list[Path]:
    """Run every ``RunSpec`` the claims need on the batch engine into ``out/runs/`` (see the module
    docstring); ``where`` (world/runs/cluster.py ``Where``; None: in this process) says where the runs
    go. Returns the run folders made. On a cluster a run that fails is left out and the others
    are written; then ``ReproduceFailed`` names the failed ones and carries the folders made."""

    n_seeds = seeds or (QUICK_SEEDS if quick else FULL_SEEDS)
    specs = specs if specs is not None else run_specs()
    specs = [s for s in specs if not (quick and s.full_only)]
    tasks = plan_tasks(out, specs, quick, n_seeds)
    where = where or Where(serial=True)
    if where.in_process(len(tasks)):
        results = _serial(tasks, quick, quiet)
        failed: list[tuple[str, str]] = []
    else:
        outs = run_tasks(run_task, [t.payload for t in tasks], [t.label for t in tasks], where,
                         "swarm report --reproduce" + (" --quick" if quick else ""), quiet=quiet)
        results, failed = {}, []
        for t, o in zip(tasks, outs):
            if not o.ok:
                failed.append((t.label, o.error))
                continue
            write_files(o.value.pop("files"), t.dest)
            results[t.dest] = o.value
    _write_learning_summaries(out, specs, tasks, results, quick)
    dirs = []
    for spec in specs:
        folder = out / "runs" / spec.folder
        if spec.episodes:
            if (folder / "metrics.json").exists():
                dirs.append(folder)
        else:
            dirs += [t.dest for t in tasks if t.dest in results and (t.dest == folder or t.dest.parent == folder)]
    if failed:
        raise ReproduceFailed(failure_summary("swarm report --reproduce", len(tasks), failed), dirs)
    return dirs
