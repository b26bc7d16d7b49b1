"""Run outputs (contract): metrics.json, timeseries.csv, plots/*.png in the run folder."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from agent.laws import EQUATION
from agent.mapping.law import MAPPING_LAWS
from world.sim.record import RunResult
from world.runs.provenance import provenance
from world.sim.groups import informed_summary
from world.sim.groups import group_summary
from world.viz.plots import make_plots

__all__ = ["metrics_document", "write_outputs", "HEADLINE_UNITS", "headline_keys", "headline_line"]

HEADLINE_UNITS = {"com_error_mean": "m", "com_error_final": "m", "com_error_obstacle_mean": "m",
                  "connectivity_min": "", "connectivity_final": "", "connected_fraction": "",
                  "min_inter_agent_distance": "m", "collisions": "pairs", "past_gap_final": "agents",
                  "past_gap_obstacle_mean": "agents", "map_rmse": "F", "map_rmse_centralized": "F",
                  "cells_unobserved": "cells", "confidence_min": ""}
"""Units of the summary keys a run's line can name (docs/metrics.md's; "" for a share or ratio)."""


def headline_keys(doc: dict[str, Any]) -> list[str]:
    """The summary numbers a run is about, by what it ran: a map's error for the mapping laws,
    the CoM error and agents past the gap at the end where a gate is set (the demo; the README
    quotes them), the CoM error and connectivity otherwise; collisions always."""
    s, law = doc["summary"], doc.get("law")
    if law in MAPPING_LAWS:
        keys = ["map_rmse", "map_rmse_centralized", "cells_unobserved", "confidence_min", "connectivity_min"]
    elif "past_gap_final" in s:
        keys = ["com_error_final", "past_gap_final", "com_error_obstacle_mean", "past_gap_obstacle_mean",
                "connectivity_min"]
    else:
        keys = ["com_error_final", "com_error_mean", "connectivity_min", "connected_fraction"]
    return [k for k in [*keys, "collisions"] if k in s]


def _number(x: Any) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return str(x)
    return f"{x:,}" if isinstance(x, int) else f"{x:.3g}"


def headline_line(doc: dict[str, Any]) -> str:
    """'demo [processes, multi_com]: com_error_final 5.1 m, past_gap_final 30 agents, ...'."""
    s = doc["summary"]
    parts = []
    for k in headline_keys(doc):
        unit = HEADLINE_UNITS.get(k, "")
        unit = "(units of F)" if unit == "F" else unit
        parts.append(f"{k} {_number(s[k])}" + (f" {unit}" if unit and s[k] is not None else ""))
    return f"{doc['scenario']} [{doc['engine']}, {doc['law']}]: {', '.join(parts)}"


def _clean(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def metrics_document(res: RunResult) -> dict[str, Any]:
    sc = res.scenario
    doc: dict[str, Any] = {
        "scenario": sc.name,
        "engine": res.engine,
        "agents": sc.swarm.n,
        "steps": sc.sim.steps,
        "dt": sc.sim.dt_s,
        "seed": sc.seed,
        "wall_s": round(res.wall_s, 3),
        "law": sc.control.law,
        "equation": EQUATION.get(sc.control.law),
        "summary": res.recorder.summary(),
        "groups": [],
        "complete": True,  # False, with "reason" and "steps_done": an interrupted run (world/runs/partial.py)
    }
    doc.update({k: v for k, v in res.extra.items() if k not in ("informed", "partition", "map_summary", "map_arrays", "law_final", "cf_test_arrays", "overrides")})
    doc["provenance"] = provenance(sc, res.engine, res.extra.get("overrides"))  # world/runs/provenance.py
    doc["summary"].update(res.extra.get("map_summary", {}))  # Chapter 6 keys (docs/metrics.md)
    informed = res.extra.get("informed")
    if informed:

        k = next((i for i, t in enumerate(sc.targets) if t.sensed_by == "informed"), 0)
        doc["informed"] = informed_summary(res.t_s, res.positions, res.targets, list(informed), k)
    if res.groups and any(len(set(g.tolist())) > 1 for g in res.groups):

        # Groups are measured from the end of the split: the first recorded step after the first
        # appearing target's partition finished (appear time + the protocol's rounds).
        appear = min((t.appear_s for t in sc.targets if t.appear_s > 0), default=0.0)
        done_t = appear + res.extra.get("partition", {}).get("rounds", 0) * sc.sim.dt_s
        split = next((k for k, t in enumerate(res.t_s) if t > done_t + 1e-9), len(res.t_s) - 1)
        prm = sc.control
        doc["groups"] = group_summary(res.t_s, res.positions, res.targets, res.groups, prm.k * prm.d_m,
                                      sc.metrics.tracking_threshold_m, sc.metrics.formation_threshold_m2, split)
        doc["partition"] = {**res.extra.get("partition", {}), "split_t_s": res.t_s[split]}
    return _clean(doc)


def write_outputs(res: RunResult, out: Path, plots: bool = True) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    doc = metrics_document(res)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n")
    rows = res.recorder.rows
    if rows:
        cols = list(dict.fromkeys(k for r in rows for k in r))  # columns some rows add later
        with (out / "timeseries.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()})
    if plots:

        make_plots(res, out / "plots")
    return doc
