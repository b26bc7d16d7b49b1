"""Figures of ``swarm learn`` (Figures 5.15-5.18 over episodes, and the last episode's escape)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from agent.learning.predator import reported_places  # noqa: E402

__all__ = ["plot_learning", "closest_approach", "escape_figure"]

_ACTION_COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:purple"]


def _episodes_figure(rows, path: Path, method: str) -> None:
    ep = [r.episode for r in rows]
    panels = [
        ("agreement", "agreement (largest share of one action)", (0.0, 1.05)),
        ("connectivity_final", "connectivity C at the end (Fig. 5.15)", (0.0, 1.05)),
        ("topology_T", "topology T, summed over the escape (Fig. 5.16)", None),
        ("dq_mean", "mean |Delta Q| per update (Fig. 5.17)", None),
        ("reward_final", "global reward R at the end (Fig. 5.18)", None),
    ]
    fig, axes = plt.subplots(len(panels), 1, figsize=(7.0, 2.0 * len(panels)), sharex=True)
    for ax, (key, label, ylim) in zip(axes, panels):
        ax.plot(ep, [getattr(r, key) for r in rows], marker="o", ms=3, lw=1)
        ax.set_ylabel(key)
        ax.set_title(label, fontsize=9)
        if ylim is not None:
            ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("episode")
    axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle(f"swarm learn, method {method}: one point per episode", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _predator_track(res) -> np.ndarray:
    """(T, 2) the first predator's recorded positions [m]; NaN where it is absent."""
    return np.array([p[0][:2] if p and p[0] is not None else [np.nan, np.nan] for p in res.predators or []],
                    dtype=float).reshape(-1, 2)


def closest_approach(res) -> tuple[float, float] | None:
    """(distance [m], time [s]) of the predator's closest approach to any prey over the
    recorded steps; None without a predator. The model has no capture (Section 5.3.1: the
    predator heads for the centroid and no prey is ever removed), so this is how near it came."""
    track = _predator_track(res)
    best: tuple[float, float] | None = None
    for k, (pt, q) in enumerate(zip(track, res.positions)):
        if np.isfinite(pt).all():
            d = float(np.min(np.linalg.norm(np.asarray(q)[:, :2] - pt, axis=1)))
            if best is None or d < best[0]:
                best = (d, float(res.t_s[k]) if k < len(res.t_s) else float("nan"))
    return best


def escape_figure(res, sc, episode: int, reports: list[dict[str, float]]) -> "plt.Figure":
    """The last episode: prey paths, the predator's path, the safe places, each agent's action
    (``reports``: every agent's ``belief`` report at the end, from either engine)."""
    fig, ax = plt.subplots(figsize=(6.5, 7.0))
    traj = np.array(res.positions)
    for i in range(traj.shape[1]):
        ax.plot(traj[:, i, 0], traj[:, i, 1], color="0.75", lw=0.6, zorder=1, label="prey paths" if i == 0 else None)
    approach = closest_approach(res)
    if res.predators:
        track = _predator_track(res)
        ax.plot(track[:, 0], track[:, 1], color="red", lw=1.2, label="predator path", zorder=2)
        last = track[~np.isnan(track[:, 0])]
        if len(last):
            ax.plot(*last[-1], marker="o", ms=12, mfc="none", mec="red", mew=1.5, ls="none", zorder=3,
                    label="predator at the end")
    for o in sc.obstacles:
        ax.add_patch(Circle(o.center_m[:2], o.radius_m, color="0.4", alpha=0.6, zorder=2))
    if reports:
        known = [r for r in reports if reported_places(r) is not None]
        if known:  # the places most agents hold (the same source's)
            src = np.bincount([int(r["places_source"]) for r in known]).argmax()
            places = reported_places(next(r for r in known if int(r["places_source"]) == src))
            for a, pl in enumerate(places):
                ax.scatter(*pl[:2], marker="*", s=180, color=_ACTION_COLOURS[a % 4], edgecolor="k", zorder=4)
                ax.annotate(f"safe place {a}", pl[:2], textcoords="offset points", xytext=(6, 6), fontsize=8)
        colours = ["0.2" if r["action"] < 0 else _ACTION_COLOURS[int(r["action"]) % 4] for r in reports]
        ax.scatter(res.final_q[:, 0], res.final_q[:, 1], c=colours, s=28, edgecolor="k", zorder=5,
                   label="prey at the end (colour: chosen safe place)")
    ax.set_aspect("equal")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=8, frameon=False)
    if approach is None:
        caught = "no predator"
    else:
        caught = (f"no prey caught (the model has no capture)\nthe predator's closest approach to a prey: "
                  f"{approach[0]:.1f} m at t = {approach[1]:.2f} s")
    ax.set_title(f"episode {episode}: the escape\n{caught}", fontsize=9)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.tight_layout()
    return fig


def plot_learning(result, out: Path, method: str) -> list[Path]:
    plots = out / "plots"
    plots.mkdir(parents=True, exist_ok=True)
    paths = [plots / "episodes.png"]
    _episodes_figure(result.rows, paths[0], method)
    if result.last is not None:
        paths.append(plots / "escape_last_episode.png")
        fig = escape_figure(result.last, result.last.scenario, result.rows[-1].episode, result.last_reports)
        fig.savefig(paths[1], dpi=110)
        plt.close(fig)
    return paths
