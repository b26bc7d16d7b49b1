"""`swarm report`: figures (PNG) and report.md comparing run folders with the claims of docs/claims.md.

``build_report(dirs, out)`` loads every run folder (metrics.json, timeseries.csv) found in or
under ``dirs``, runs each registered claim check (world/claims.py) and writes, for every
claim the runs cover: the claim, our figure, holds yes/no, and the figures.
``reproduce(out)`` first runs every scenario the claims need on the batch engine.
"""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path

from world.claims import CLAIMS, Run, RunSpec, load_run, run_specs

__all__ = ["build_report", "reproduce", "find_runs"]


def find_runs(dirs: list[Path]) -> list[Run]:
    """Every folder holding a metrics.json, in or below ``dirs`` (sorted, so 'last' is stable)."""
    found: list[Path] = []
    for d in dirs:
        d = Path(d)
        if (d / "metrics.json").exists():
            found.append(d)
        elif d.is_dir():
            found.extend(sorted(p.parent for p in d.rglob("metrics.json")))
    runs = []
    for p in dict.fromkeys(found):
        try:
            runs.append(load_run(p))
        except (OSError, ValueError) as exc:
            print(f"swarm report: skipping {p}: {exc}", file=sys.stderr)
    return runs


def reproduce(out: Path, quick: bool = False, quiet: bool = False, specs: list[RunSpec] | None = None) -> list[Path]:
    """Run every ``RunSpec`` the claims need on the batch engine into ``out/runs/<scenario>-<law>``."""
    from tqdm import tqdm

    from world.batch import run_batch
    from world.dashboard import open_dashboard
    from world.output import write_outputs
    from world.scenario import load_scenario

    specs = specs if specs is not None else run_specs()
    specs = [s for s in specs if not (quick and s.full_only)]
    scenarios = [load_scenario(s.scenario, [f"control.law={s.law!r}", *s.overrides,
                                            *(s.quick_overrides if quick else ())]) for s in specs]
    total = sum(sc.sim.steps * max(1, len(_seeds(s, quick)) * _episodes(s, quick)) for s, sc in zip(specs, scenarios))
    bar = None if quiet else tqdm(total=total, desc="swarm report --reproduce" + (" --quick" if quick else ""),
                                  unit="step", file=sys.stderr, dynamic_ncols=True, mininterval=0.5)
    dirs = []
    try:
        for spec, sc in zip(specs, scenarios):
            folder = out / "runs" / spec.folder
            if bar is not None:
                bar.set_postfix_str(spec.folder)
            last = [0]

            def progress(done: int, _total: int) -> None:
                if bar is not None and done > last[0]:
                    bar.update(done - last[0])
                    last[0] = done

            if spec.episodes:
                _reproduce_learning(spec, sc, folder, quick, progress, last)
                dirs.append(folder)
                continue
            dash = open_dashboard(sc, folder / "recording.rrd", say=lambda _m: None)
            try:
                res = run_batch(sc, progress=progress, observers=[dash])
            finally:
                dash.close()
            res.extra["reproduce"] = {"quick": quick, "overrides": list(spec.overrides)
                                      + list(spec.quick_overrides if quick else ())}
            write_outputs(res, folder, plots=True)
            dirs.append(folder)
    finally:
        if bar is not None:
            bar.close()
    return dirs


def _seeds(spec: RunSpec, quick: bool) -> tuple[int, ...]:
    return (spec.quick_seeds or spec.seeds) if quick else spec.seeds


def _episodes(spec: RunSpec, quick: bool) -> int:
    return (spec.quick_episodes or spec.episodes) if quick else spec.episodes


def _reproduce_learning(spec: RunSpec, sc, folder: Path, quick: bool, progress, last: list[int]) -> None:
    """A learning run per seed into ``folder/seed-<s>/``, and ``folder/metrics.json`` over the seeds."""
    import json
    import time as _time

    import msgspec

    from world.learn import run_episodes, summary, write_learning_outputs

    seeds, episodes = _seeds(spec, quick), _episodes(spec, quick)
    t0 = _time.perf_counter()
    per_seed: dict[str, object] = {}
    done = [last[0]]
    for k, seed in enumerate(seeds):
        sc_s = msgspec.structs.replace(sc, seed=seed)
        res = run_episodes(sc_s, episodes, progress=lambda e, _t: progress(done[0] + e * sc.sim.steps, 0))
        done[0] += episodes * sc.sim.steps
        write_learning_outputs(res, folder / f"seed-{seed}", sc.learning.method, plots=k == 0)
        s = summary(res.rows)
        s.update({key: [getattr(r, key) for r in res.rows]
                  for key in ("agreement", "connectivity_final", "largest_group_final", "topology_T", "reward_final",
                             "dq_mean", "q_abs_max")})
        per_seed[str(seed)] = s
    doc = {"scenario": sc.name, "law": sc.control.law, "method": sc.learning.method, "agents": sc.swarm.n,
           "steps": sc.sim.steps, "episodes": episodes, "seeds": list(seeds),
           "wall_s": round(_time.perf_counter() - t0, 1),
           "reproduce": {"quick": quick, "overrides": list(spec.overrides) + list(spec.quick_overrides if quick else ())},
           "learning": per_seed}
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")


def _rel(p: Path, base: Path) -> str:
    try:
        return str(p.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(p)


def build_report(dirs: list[Path], out: Path, quick: bool = False, wall_s: float | None = None) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    figdir = out / "figures"
    runs = find_runs(dirs)
    lines = ["# swarmsense: reproduction report", ""]
    if quick or any(r.doc.get("reproduce", {}).get("quick") for r in runs):
        lines += ["**Quick variant** (`swarm report --reproduce --quick`): runs shrunk for CI "
                  "(see the overrides per run below); numbers differ slightly from the full runs.", ""]
    lines += [f"Generated {time.strftime('%Y-%m-%d %H:%M:%S')} on {platform.node() or 'host'} "
              f"(Python {platform.python_version()}) from {len(runs)} run folder(s)"
              + (f" in {wall_s:.0f} s." if wall_s is not None else "."), "",
              "| claim | our figure | holds |", "|---|---|---|"]
    details: list[str] = []
    covered = 0
    for claim in CLAIMS.values():
        verdict = claim.check(runs, figdir)
        if verdict is None:
            continue
        covered += 1
        lines.append(f"| {claim.id} | {verdict.figure} | {'yes' if verdict.holds else 'no'} |")
        details += [f"## {claim.id}", "", f"**Claim.** {claim.text}", "", f"**Ours.** {verdict.figure}", "",
                    f"**Holds:** {'yes' if verdict.holds else 'no'}", ""]
        if verdict.note:
            details += [f"*Note.* {verdict.note}", ""]
        details += [f"![{claim.id}]({_rel(f, out)})" for f in verdict.figures] + [""]
    if not covered:
        lines.append("| - | the given folders cover no claim of docs/claims.md | - |")
    lines += ["", *details, "## Runs", "", "| folder | scenario | law | agents | steps | wall [s] | overrides |",
              "|---|---|---|---|---|---|---|"]
    for r in runs:
        ov = " ".join(r.doc.get("reproduce", {}).get("overrides", [])) or "-"
        lines.append(f"| {_rel(r.path, out)} | {r.scenario} | {r.law} | {r.doc.get('agents')} | {r.doc.get('steps')} "
                     f"| {r.doc.get('wall_s')} | {ov} |")
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path
