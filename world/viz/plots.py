"""Figures of a finished run (Chapter 2 style), drawn after the engine has stopped.

Nothing here runs inside a simulation loop: every function takes a finished
:class:`world.sim.record.RunResult` (or several) and writes PNG files with matplotlib's
Agg backend (no display needed).

* ``snapshots.png``  — Figure 2.6: initial, forming (~1/4 of the run), in the obstacle
  window, final. Agents as dots, alpha-links (pairs within r = k d) as thin lines,
  obstacles as filled circles, the target's trail and its current position.
  The centre of mass (black X) in every panel; a target that stops is ringed from then on.
* ``com_error.png``  — Figure 2.7: ||q_bar - q_t|| against t, obstacle window shaded (the
  steps with an agent within r' of an obstacle; gaps under 10% of the run bridged).
* ``connectivity.png`` — C(t) and, if the scenario has a gate, the agents past the gap.
* single agent (n = 1): ``tracking.png`` (Figure 2.2) and ``com_error.png`` as the
  tracking error against iteration (Figure 2.3).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection, PatchCollection  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

from world.sim.metrics import obstacle_clearance  # noqa: E402
from world.sim.physics import obstacle_arrays  # noqa: E402
from world.viz.map_plots import map_plots

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from world.sim.record import RunResult

__all__ = ["make_plots", "compare_plot", "snapshot_indices", "snapshot_titles", "snapshots_figure", "group_label",
           "target_stops", "merge_spans", "obstacle_spans", "WINDOW_GAP_FRACTION"]

_DPI = 110


def _series(result: "RunResult", key: str) -> np.ndarray:
    return np.array([float(r.get(key, math.nan)) for r in result.recorder.rows], dtype=float)


def _windows(t: np.ndarray, flag: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous spans [t_start, t_end] where ``flag`` is set."""
    spans: list[tuple[float, float]] = []
    start = None
    for k, on in enumerate(flag):
        if on and start is None:
            start = k
        if not on and start is not None:
            spans.append((float(t[start]), float(t[k - 1])))
            start = None
    if start is not None:
        spans.append((float(t[start]), float(t[-1])))
    return spans


def merge_spans(spans: list[tuple[float, float]], gap: float) -> list[tuple[float, float]]:
    """Join spans whose gap is shorter than ``gap``: an agent leaving r' of an obstacle for a few
    steps does not end the obstacle window (the demo's 15 stripes are one passage)."""
    out: list[tuple[float, float]] = []
    for a, b in spans:
        if out and a - out[-1][1] < gap:
            out[-1] = (out[-1][0], b)
        else:
            out.append((a, b))
    return out


WINDOW_GAP_FRACTION = 0.1
"""Obstacle-window gaps shorter than this share of the run are bridged in the figures."""


def obstacle_spans(result: "RunResult", x: np.ndarray) -> list[tuple[float, float]]:
    """The shaded obstacle windows on axis ``x``: the steps with an agent within r' of an
    obstacle (metrics' ``near_obstacle``), gaps under WINDOW_GAP_FRACTION of the run bridged."""
    spans = _windows(x, _series(result, "near_obstacle") > 0)
    finite = x[np.isfinite(x)]
    span = float(finite.max() - finite.min()) if len(finite) else 0.0
    return merge_spans(spans, WINDOW_GAP_FRACTION * span)


def _shade(ax: "Axes", spans: list[tuple[float, float]], label: str = "obstacle window") -> None:
    for k, (a, b) in enumerate(spans):
        ax.axvspan(a, b, color="tab:orange", alpha=0.15, lw=0, label=label if k == 0 else None)


def _target_trails(result: "RunResult") -> list[np.ndarray]:
    """Per target: (m, 2) recorded positions (x, y) while present (NaN rows where absent)."""
    if not result.targets:
        return []
    n_targets = max(len(ts) for ts in result.targets)
    trails = []
    for k in range(n_targets):
        pts = [ts[k][:2] if k < len(ts) and ts[k] is not None else [math.nan, math.nan] for ts in result.targets]
        trails.append(np.asarray(pts, dtype=float))
    return trails


def _obstacle_panel(result: "RunResult") -> tuple[int, bool]:
    """(recorded-step index of the third panel, whether any agent came within r' of an obstacle)."""
    last = len(result.positions) - 1
    sc = result.scenario
    centers, radii = obstacle_arrays(sc)
    r_prime = sc.control.r_prime_ratio * sc.r_m
    if len(radii):
        counts = np.array([int(np.sum(obstacle_clearance(q, centers, radii) <= r_prime)) for q in result.positions])
        if counts.max() > 0:
            return int(np.argmax(counts)), True
    return last // 2, False


def snapshot_indices(result: "RunResult") -> list[int]:
    """Recorded-step indices of the four Figure 2.6 panels: start, ~1/4, obstacle window, end.

    The obstacle panel is the recorded step with the most agents within r' of an obstacle
    boundary (the recorder's ``near_obstacle`` rule, counted per agent); the middle of the
    run if no agent ever comes that close.
    """
    m = len(result.positions)
    if m == 0:
        return []
    last = m - 1
    return [0, round(last / 4), _obstacle_panel(result)[0], last]


def snapshot_titles(result: "RunResult") -> list[str]:
    """The panels' names: the third says when no agent reached an obstacle (it is then the middle)."""
    _, radii = obstacle_arrays(result.scenario)
    if not len(radii):
        third = "middle"
    elif _obstacle_panel(result)[1]:
        third = "obstacle window"
    else:
        third = "middle (no agent reached an obstacle)"
    return ["initial", "forming", third, "final"]


def group_label(g: int) -> str:
    """A group as people read it: numbered from 1, like the targets (group 1 tracks target 1).
    The files number from 0 (metrics.json ``groups[].id``, ``com_error_g<k>``): group_label(0) is
    "group 1 (target 1)"."""
    return f"group {g + 1} (target {g + 1})"


def _scene_limits(result: "RunResult", centers: np.ndarray, radii: np.ndarray) -> tuple[tuple[float, float], tuple[float, float]]:
    pts = [np.concatenate([q[:, :2] for q in result.positions])]
    for tr in _target_trails(result):
        ok = np.isfinite(tr).all(axis=1)
        if ok.any():
            pts.append(tr[ok])
    if len(radii):
        pts.append(centers[:, :2] - radii[:, None])
        pts.append(centers[:, :2] + radii[:, None])
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.05 * float(max(hi - lo)) + 1.0
    return (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)


def target_stops(result: "RunResult") -> list[tuple[int, float, np.ndarray]]:
    """Per target that stops before the run ends and stays put: (recorded-step index of the stop,
    its time [s], its position [m]). A target that moves to the end (or never moves) has none."""
    stops = []
    for tr in _target_trails(result):
        ok = np.isfinite(tr).all(axis=1)
        if ok.sum() < 3 or not ok[-1]:
            continue
        moved = np.flatnonzero(np.linalg.norm(np.diff(tr, axis=0), axis=1) > 1e-9)
        if not len(moved) or moved[-1] + 1 >= len(tr) - 1:
            continue
        k = int(moved[-1] + 1)
        stops.append((k, float(result.t_s[k]) if k < len(result.t_s) else math.nan, tr[k].copy()))
    return stops


def _figure_size(xlim: tuple[float, float], ylim: tuple[float, float], panels: int,
                 panel_w_in: float = 4.0) -> tuple[float, float]:
    """A row of equal-aspect panels sized to the scene, so the figure is not mostly margin."""
    aspect = (ylim[1] - ylim[0]) / max(xlim[1] - xlim[0], 1e-9)
    aspect = min(max(aspect, 0.3), 2.5)
    return panels * panel_w_in, panel_w_in * aspect + 1.35  # titles, axis labels, legend, the figure's title


def _draw_obstacles(ax: "Axes", centers: np.ndarray, radii: np.ndarray) -> None:
    if len(radii):
        patches = [Circle((c[0], c[1]), r) for c, r in zip(centers, radii)]
        ax.add_collection(PatchCollection(patches, facecolor="0.55", edgecolor="0.3", lw=0.6, zorder=1))


_GROUP_COLOURS = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink")


def snapshots_figure(result: "RunResult") -> "plt.Figure":
    """Figure 2.6's four panels; one legend (on the first panel) for everything any panel shows."""
    sc = result.scenario
    centers, radii = obstacle_arrays(sc)
    idx = snapshot_indices(result)
    titles = snapshot_titles(result)
    xlim, ylim = _scene_limits(result, centers, radii)
    trails = _target_trails(result)
    r = sc.r_m
    shown = [result.groups[k] for k in idx if k < len(result.groups)]
    multi = any(len(set(g.tolist())) > 1 for g in shown)  # then every panel names its groups
    stops = target_stops(result)
    fig, axes = plt.subplots(1, 4, figsize=_figure_size(xlim, ylim, 4), constrained_layout=True)
    for ax, k, title in zip(axes, idx, titles):
        q = result.positions[k][:, :2]
        if len(q) > 1:
            pairs = cKDTree(q).query_pairs(r, output_type="ndarray")
            if len(pairs):
                ax.add_collection(LineCollection(q[pairs], colors="tab:blue", linewidths=0.5, alpha=0.6, zorder=2))
        _draw_obstacles(ax, centers, radii)
        groups = result.groups[k] if k < len(result.groups) else np.zeros(len(q), dtype=int)
        informed = np.zeros(len(q), dtype=bool)
        informed[list(result.extra.get("informed") or [])] = True
        for g in sorted(set(groups.tolist())):
            sel = (groups == g) & ~informed
            label = group_label(g) if multi else "agents"
            ax.scatter(q[sel, 0], q[sel, 1], s=9, color=_GROUP_COLOURS[g % len(_GROUP_COLOURS)],
                       edgecolors="none", zorder=3, label=label)
        if informed.any():
            ax.scatter(q[informed, 0], q[informed, 1], s=30, marker="s", color="tab:orange", edgecolors="k",
                       linewidths=0.5, zorder=4, label="informed")
        for j, tr in enumerate(trails):
            ax.plot(tr[: k + 1, 0], tr[: k + 1, 1], color="tab:red", lw=1.0, zorder=2, label="target trail" if j == 0 else None)
            if np.isfinite(tr[k]).all():
                ax.plot(tr[k, 0], tr[k, 1], marker="*", ms=11, color="tab:red", mec="k", mew=0.5, ls="none", zorder=4,
                        label="target" if j == 0 else None)
        for k_stop, t_stop, pos in stops:
            if k >= k_stop:
                ax.plot(pos[0], pos[1], marker="o", ms=15, mfc="none", mec="tab:red", mew=1.2, ls="none",
                        zorder=4, label=f"target stopped (t = {t_stop:.2f} s)")
        com = q.mean(axis=0)
        ax.plot(com[0], com[1], marker="X", ms=9, color="k", mec="w", mew=0.6, ls="none", zorder=5,
                label="centre of mass")
        t = result.t_s[k] if k < len(result.t_s) else math.nan
        ax.set_title(f"{title}, t = {t:.2f} s")
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
    axes[0].set_ylabel("y [m]")
    seen: dict[str, object] = {}  # every label of every panel once (a later panel may show more groups)
    for ax in axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    fig.legend(list(seen.values()), list(seen), loc="outside lower center", ncol=min(len(seen), 6), fontsize=8,
               frameon=False)  # below the panels: on a panel it hid agents or an obstacle
    fig.suptitle(f"{sc.name} ({sc.control.law}, n = {sc.swarm.n}): snapshots")
    return fig


def _snapshots(result: "RunResult", path: Path) -> Path:
    fig = snapshots_figure(result)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def _time_axis(result: "RunResult", single: bool) -> tuple[np.ndarray, str]:
    if single:
        return _series(result, "step"), "iteration"
    return _series(result, "t"), "t [s]"


def _com_error(result: "RunResult", path: Path, single: bool) -> Path:
    x, xlabel = _time_axis(result, single)
    err = _series(result, "com_error")
    fig, ax = plt.subplots(figsize=(7, 3.6), constrained_layout=True)
    _shade(ax, obstacle_spans(result, x))
    label = "tracking error ||q_mt - q_r||" if single else "CoM error ||q_bar - q_t||"
    ax.plot(x, err, color="tab:blue", lw=1.3, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(("tracking error" if single else "CoM-to-target error") + " [m]")
    ax.set_title(f"{result.scenario.name} ({result.scenario.control.law}): {'tracking' if single else 'CoM'} error")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def _connectivity(result: "RunResult", path: Path) -> Path:
    t = _series(result, "t")
    fig, ax = plt.subplots(figsize=(7, 3.6), constrained_layout=True)
    _shade(ax, obstacle_spans(result, t))
    ax.plot(t, _series(result, "connectivity"), color="tab:green", lw=1.3, label="C(t)")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("connectivity C(t) = rank(L)/(n-1)")
    handles, labels = ax.get_legend_handles_labels()
    if any("past_gap" in r for r in result.recorder.rows):
        ax2 = ax.twinx()
        ax2.plot(t, _series(result, "past_gap"), color="tab:purple", lw=1.1, ls="--", label="agents past the gap")
        ax2.set_ylabel("agents past the gap")
        ax2.set_ylim(bottom=0)
        h2, l2 = ax2.get_legend_handles_labels()
        handles, labels = handles + h2, labels + l2
    ax.legend(handles, labels, fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    ax.set_title(f"{result.scenario.name} ({result.scenario.control.law}): connectivity")
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def _tracking(result: "RunResult", path: Path) -> Path:
    sc = result.scenario
    centers, radii = obstacle_arrays(sc)
    q = np.array([qq[0, :2] for qq in result.positions])
    fig, ax = plt.subplots(figsize=(6, 5), constrained_layout=True)
    _draw_obstacles(ax, centers, radii)
    for j, tr in enumerate(_target_trails(result)):
        ax.plot(tr[:, 0], tr[:, 1], color="tab:red", lw=1.3, label="target" if j == 0 else None)
        ax.plot(tr[0, 0], tr[0, 1], "o", color="tab:red", ms=5)
    ax.plot(q[:, 0], q[:, 1], color="tab:blue", lw=1.0, marker=".", ms=3, label="mobile sensor")
    ax.plot(q[0, 0], q[0, 1], "s", color="tab:blue", ms=5, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{sc.name}: sensor and target trajectories")
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def make_plots(result: "RunResult", plots_dir: Path) -> list[Path]:
    """Write the run's figures into ``plots_dir`` (created if needed); return their paths."""
    plots_dir = Path(plots_dir)
    plots_dir.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    if not result.recorder.rows:
        return out
    single = bool(result.positions) and result.positions[0].shape[0] == 1
    if single:
        out.append(_tracking(result, plots_dir / "tracking.png"))
        out.append(_com_error(result, plots_dir / "com_error.png", single=True))
        return out
    if result.positions:
        out.append(_snapshots(result, plots_dir / "snapshots.png"))
    out.append(_com_error(result, plots_dir / "com_error.png", single=False))
    out.append(_connectivity(result, plots_dir / "connectivity.png"))
    if "map_arrays" in result.extra or "cf_test_arrays" in result.extra:

        out.extend(map_plots(result, plots_dir))
    return out


def compare_plot(results: dict[str, "RunResult"], path: Path, key: str = "com_error",
                 ylabel: str | None = None) -> Path:
    """Overlay ``key``'s time series of several runs (e.g. no_com / single_com / multi_com).

    The obstacle window of each run is shaded lightly (they mostly coincide).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7.5, 3.8), constrained_layout=True)
    shaded = False
    for name, res in results.items():
        t = _series(res, "t")
        spans = obstacle_spans(res, t)
        for a, b in spans:
            ax.axvspan(a, b, color="tab:orange", alpha=0.08, lw=0, label=None if shaded else "obstacle window")
            shaded = True
        ax.plot(t, _series(res, key), lw=1.3, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel or key)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    names: Sequence[str] = list(results)
    if names:
        ax.set_title(f"{next(iter(results.values())).scenario.name}: {key}")
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path
