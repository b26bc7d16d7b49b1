"""`swarm run --repeat R`: one scenario R times with one key varied (seed, or e.g.
partition.rs_seed for the random-selection average of Table 3.1), and the mean and spread of
every number in metrics.json."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Callable

import msgspec
import numpy as np

from world.runs.cluster import Where, run_tasks, write_files
from world.runs.single import run_task

__all__ = ["aggregate", "mean_spread"]


def mean_spread(values: list[Any]) -> dict[str, Any] | None:
    """{"mean", "std", "min", "max", "n", "missing"} over the finite numbers; None if none."""
    nums = [float(v) for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)
            and math.isfinite(float(v))]
    missing = len(values) - len(nums)
    if not nums:
        return {"mean": None, "std": None, "min": None, "max": None, "n": 0, "missing": missing}
    a = np.asarray(nums)
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if len(a) > 1 else 0.0,
            "min": float(a.min()), "max": float(a.max()), "n": len(nums), "missing": missing}


def aggregate(docs: list[dict[str, Any]], key: str, values: list[Any], dirs: list[Path]) -> dict[str, Any]:
    """The repeat's metrics.json: per summary key and per group field, the mean and spread."""
    first = docs[0]
    summary = {k: mean_spread([d["summary"].get(k) for d in docs])
               for k in first["summary"] if isinstance(first["summary"][k], (int, float, type(None)))}
    groups = []
    n_groups = max(len(d.get("groups", [])) for d in docs)
    for g in range(n_groups):
        rows = [d["groups"][g] for d in docs if len(d.get("groups", [])) > g]
        groups.append({"id": g, **{f: mean_spread([r.get(f) for r in rows])
                                   for f in ("tracking_time_s", "formation_time_s", "travel_distance", "size")}})
    return {"scenario": first["scenario"], "engine": first["engine"], "agents": first["agents"],
            "steps": first["steps"], "dt": first["dt"], "law": first.get("law"), "repeat": len(docs),
            "repeat_key": key, "repeat_values": values, "runs": [str(p) for p in dirs],
            "summary": summary, "groups": groups}


def run_repeat(load: Callable[[list[str]], Any], base_overrides: list[str], key: str, start: int, count: int,
               engine: str, out: Path, where: Any = None, quiet: bool = False) -> dict[str, Any]:
    """``count`` runs with ``key`` = start, start + 1, ...; each in ``out/run-<i>``, and their
    mean and spread in ``out/metrics.json`` (with ``failed``: the runs that did not finish and
    why). The batch engine's runs go where ``where`` says (world/runs/cluster.py); the processes and
    vehicles engines run one after the other here: each run is many OS processes of its own.
    Raises RuntimeError when no run finished."""
    where = where or Where()
    if engine != "batch":
        where = Where(serial=True)
    values = [start + i for i in range(count)]
    tasks = [{"spec": msgspec.msgpack.encode(load(base_overrides + [f"{key}={v}"])), "engine": engine,
              "overrides": [*base_overrides, f"{key}={v}"]} for v in values]
    dirs = [out / f"run-{i:03d}" for i in range(count)]
    outs = run_tasks(run_task, tasks, [f"{key}={v}" for v in values], where, f"repeat {key}", quiet=quiet)
    docs, kept_dirs, kept_values, failed = [], [], [], []
    for o, d, v in zip(outs, dirs, values):
        if not o.ok:
            failed.append({"value": v, "run": str(d), "error": o.error})
            continue
        write_files(o.value["files"], d)
        docs.append(o.value["doc"])
        kept_dirs.append(d)
        kept_values.append(v)
    if not docs:
        raise RuntimeError(f"all {count} runs failed; the first: {key}={failed[0]['value']}: {failed[0]['error']}")
    doc = aggregate(docs, key, kept_values, kept_dirs)
    doc["failed"] = failed
    doc["overrides"] = list(base_overrides)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")
    return doc
