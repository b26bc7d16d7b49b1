"""``trajectory.npz`` in a run folder: the recorded steps' ground truth, for tools that replay a
run (``swarm export --mcap``). Written by ``swarm run`` / ``swarm demo`` next to metrics.json.

Arrays (K recorded steps, n agents, M targets, P predators, dim): ``step`` (K,), ``t_s`` (K,) [s],
``q`` (K, n, dim) positions [m; world frame], ``p`` (K, n, dim) velocities [m/s], ``targets``
(K, M, 2 dim) position then velocity, NaN while absent, ``predators`` (K, P, 2 dim) the same,
``groups`` (K, n) tracked target per agent (-1: not recorded).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from world.sim.record import Frame

__all__ = ["TRAJECTORY_FILE", "TrajectoryRecorder", "load_trajectory"]

TRAJECTORY_FILE = "trajectory.npz"


def _pairs(rows, count: int, dim: int) -> np.ndarray:
    out = np.full((count, 2 * dim), np.nan)
    for k, tr in enumerate(rows or []):
        if tr is not None:
            out[k] = np.concatenate([np.asarray(tr[0], float)[:dim], np.asarray(tr[1], float)[:dim]])
    return out


class TrajectoryRecorder:
    """An engine observer: keeps every recorded frame's truth."""

    def __init__(self) -> None:
        self.frames: list[Frame] = []

    def __call__(self, frame: Frame) -> None:
        self.frames.append(frame)

    def write(self, out: Path) -> Path | None:
        if not self.frames:
            return None
        fr = self.frames
        n, dim = np.asarray(fr[0].q).shape
        m = max(len(f.targets) for f in fr)
        pr = max(len(f.predators or []) for f in fr)
        path = Path(out) / TRAJECTORY_FILE
        np.savez_compressed(
            path, step=np.array([f.step for f in fr], np.int64), t_s=np.array([f.t_s for f in fr], float),
            q=np.stack([np.asarray(f.q, float) for f in fr]), p=np.stack([np.asarray(f.p, float) for f in fr]),
            targets=np.stack([_pairs(f.targets, m, dim) for f in fr]).reshape(len(fr), m, 2 * dim),
            predators=np.stack([_pairs(f.predators, pr, dim) for f in fr]).reshape(len(fr), pr, 2 * dim),
            groups=np.stack([np.asarray(f.groups, np.int64) if f.groups is not None else np.full(n, -1, np.int64)
                             for f in fr]))
        return path


def load_trajectory(run_dir: Path) -> dict[str, np.ndarray]:
    """The arrays of ``run_dir/trajectory.npz``; FileNotFoundError naming the file if absent."""
    path = Path(run_dir) / TRAJECTORY_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: not found (runs recorded before trajectory.npz existed cannot be exported; "
                                f"run the scenario again)")
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
