"""``swarm export RUN_DIR --mcap FILE``: a run folder as a ROS 2 MCAP file (bridges/ros2/mcap_out.py).

What goes in: the recorded ground truth (trajectory.npz) as PoseArray ``/swarm/poses``, per agent
Odometry ``/swarm/agent<i>/odom``, MarkerArray ``/swarm/markers`` (agents coloured by group,
links within the radio range, CoM, targets, predators, the scenario's obstacles) and ``/tf``; each
timeseries.csv row as a DiagnosticArray on ``/diagnostics``. What a run folder does not hold is not
in the file: the agents' obs and beliefs (Zenoh messages no engine records).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from bridges.ros2.convert import Snapshot
from bridges.ros2.mcap_out import write_run
from world.runs.trajectory import load_trajectory
from world.scenario import ScenarioError, load_scenario

__all__ = ["export_mcap", "run_snapshots"]


def run_snapshots(tr: dict[str, np.ndarray]) -> list[Snapshot]:
    dim = tr["q"].shape[2]
    ids = list(range(tr["q"].shape[1]))

    def rows(a: np.ndarray):
        return [None if np.isnan(r).any() else (r[:dim], r[dim:]) for r in a]

    return [Snapshot(float(tr["t_s"][k]), int(tr["step"][k]), ids, tr["q"][k], tr["p"][k], rows(tr["targets"][k]),
                     rows(tr["predators"][k]), {i: int(g) for i, g in enumerate(tr["groups"][k]) if g >= 0})
            for k in range(len(tr["t_s"]))]


def _metric_rows(run_dir: Path) -> list[tuple[float, dict[str, float]]]:
    path = run_dir / "timeseries.csv"
    if not path.is_file():
        return []
    out = []
    with path.open(newline="") as fh:
        for r in csv.DictReader(fh):
            vals = {}
            for k, v in r.items():
                try:
                    f = float(v)
                except (TypeError, ValueError):
                    continue
                if math.isfinite(f):
                    vals[k] = f
            if "t" in vals:
                out.append((vals["t"], vals))
    return out


def export_mcap(run_dir: Path, mcap_path: Path) -> dict[str, int]:
    """Write ``mcap_path`` from ``run_dir``; the message count per topic. ValueError (one line)
    for a folder that is not a run folder."""
    run_dir = Path(run_dir)
    meta = run_dir / "metrics.json"
    if not meta.is_file():
        raise ValueError(f"{run_dir}: not a run folder (no metrics.json)")
    try:
        doc = json.loads(meta.read_text())
        tr = load_trajectory(run_dir)
    except (OSError, ValueError) as exc:
        raise ValueError(str(exc)) from None
    obstacles, r_m, size = [], 0.0, 0.5
    prov = doc.get("provenance") or {}
    try:
        sc = load_scenario(prov.get("scenario") or doc["scenario"], prov.get("overrides") or [], seed=doc.get("seed"))
        obstacles = [(list(o.center_m), float(o.radius_m)) for o in sc.obstacles]
        r_m, size = float(sc.control.k * sc.control.d_m), 0.24 * float(sc.control.d_m)
    except (ScenarioError, KeyError, AttributeError):
        pass  # a scenario file no longer at hand: no obstacles, no links
    return write_run(mcap_path, run_snapshots(tr), _metric_rows(run_dir), agent_size_m=size, link_range_m=r_m,
                     obstacles=obstacles, name=f"swarmsense {doc.get('scenario', '')}".strip())
