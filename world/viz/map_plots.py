"""Chapter 6 figures (as Figures 6.14-6.33): heatmaps of the true map, the built map, its error
and its confidence, the error per cell in 1-D, measurements per cell, and the CF test's
convergence of every node. Written after the run, from ``RunResult.extra`` arrays."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

__all__ = ["map_plots", "heat_figure", "error_cells_figure", "UNOBSERVED_COLOUR"]


UNOBSERVED_COLOUR = "0.82"
"""Cells no agent measured: drawn in this grey, and named in the legend with their count."""


def _heat(values: np.ndarray, a: dict, path: Path, title: str, label: str, positions=None, cmap="viridis") -> Path:
    fig = heat_figure(values, a, title, label, positions, cmap)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def heat_figure(values: np.ndarray, a: dict, title: str, label: str, positions=None, cmap="viridis") -> "plt.Figure":
    """One map over the grid ``a`` (``map_arrays``); NaN cells are unobserved, drawn grey and named."""
    nx, ny = a["cells"]
    lo, hi = a["min_m"], a["max_m"]
    fig, ax = plt.subplots(figsize=(5.4, 4.6))
    img = np.ma.masked_invalid(np.asarray(values, dtype=float).reshape(ny, nx))
    colours = plt.get_cmap(cmap).with_extremes(bad=UNOBSERVED_COLOUR)
    im = ax.imshow(img, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), cmap=colours, aspect="equal")
    fig.colorbar(im, ax=ax, label=label)
    if (hidden := int(np.ma.count_masked(img))):
        ax.legend(handles=[Patch(facecolor=UNOBSERVED_COLOUR, edgecolor="0.5",
                                 label=f"unobserved ({hidden} of {img.size} cells)")],
                  loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize=8, frameon=False)
    if positions is not None:
        for q in positions:
            ax.plot(q[:, 0], q[:, 1], lw=0.4, color="white", alpha=0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def error_cells_figure(result) -> "plt.Figure":
    """map_error_cells.png: built - true per cell for the normal average, the centralized fusion
    and Algorithm 6, each titled with its RMSE (metrics.json's ``map_rmse*``); unobserved cells are gaps."""
    a = result.extra["map_arrays"]
    seen = np.asarray(a["observed"], dtype=bool)
    fig, axes = plt.subplots(3, 1, figsize=(8, 6.4), sharex=True, sharey=True)
    cells = np.arange(len(a["truth"]))
    summary = result.extra.get("map_summary") or {}
    for ax, (name, vals, key) in zip(axes, [
            ("normal average", a["normal_average"], "map_rmse_normal_average"),
            ("centralized", a["central"], "map_rmse_centralized"),
            ("Algorithm 6 (weighted)", a["estimate"], "map_rmse")]):
        e = np.where(seen, vals - a["truth"], np.nan)
        rmse = summary.get(key)
        if rmse is None and np.isfinite(e).any():
            rmse = float(np.sqrt(np.nanmean(e ** 2)))
        ax.plot(cells, e, lw=0.6)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_ylabel("error")
        ax.set_title(f"{name}: RMSE {rmse:.3g}" if rmse is not None else f"{name}: no cell observed", fontsize=9)
    axes[-1].set_xlabel("cell index")
    fig.suptitle(f"{result.scenario.name}: error per cell, built - true "
                 f"({int((~seen).sum())} of {len(cells)} cells unobserved, left out as gaps)", fontsize=10)
    fig.tight_layout()
    return fig


def map_plots(result, plots_dir: Path) -> list[Path]:
    out: list[Path] = []
    a = result.extra.get("map_arrays")
    if a is not None:
        seen = a["observed"]
        est = np.where(seen, a["estimate"], np.nan)
        err = np.where(seen, a["estimate"] - a["truth"], np.nan)
        traj = np.stack(result.positions, axis=1) if result.positions else None  # (n, T, dim)
        out.append(_heat(a["truth"], a, plots_dir / "map_true.png", "true map F (6.1)", "F"))
        out.append(_heat(est, a, plots_dir / "map_built.png", "built map (Algorithm 6)", "Ebar", traj))
        out.append(_heat(err, a, plots_dir / "map_error.png", "built - true", "error", cmap="coolwarm"))
        out.append(_heat(np.where(seen, a["confidence"], np.nan), a, plots_dir / "map_confidence.png",
                         "confidence Wbar", "Wbar", traj, cmap="magma"))
        out.append(_heat(a["measurements"], a, plots_dir / "map_measurements.png", "measurements per cell",
                         "count", cmap="cividis"))
        fig = error_cells_figure(result)
        fig.savefig(plots_dir / "map_error_cells.png", dpi=110)
        plt.close(fig)
        out.append(plots_dir / "map_error_cells.png")
    cf = result.extra.get("cf_test_arrays")
    if cf is not None:
        names = [k for k in cf if k != "ids"]
        fig, axes = plt.subplots(len(names), 1, figsize=(7, 2.2 * len(names)))
        for ax, name in zip(np.atleast_1d(axes), names):
            err = np.abs(cf[name]["error"])
            for col, node in enumerate(cf["ids"]):
                ax.semilogy(np.maximum(err[:, col], 1e-16), lw=0.8, label=f"node {node}")
            ax.set_title(f"{name}: |x_i(l) - limit|", fontsize=9)
            ax.set_ylabel("error")
        np.atleast_1d(axes)[-1].set_xlabel("iteration l")
        np.atleast_1d(axes)[0].legend(fontsize=6, ncol=5)
        fig.tight_layout()
        fig.savefig(plots_dir / "cf_test_convergence.png", dpi=110)
        plt.close(fig)
        out.append(plots_dir / "cf_test_convergence.png")
    return out
