"""Chapter 6 figures (as Figures 6.14-6.33): heatmaps of the true map, the built map, its error
and its confidence, the error per cell in 1-D, measurements per cell, and the CF test's
convergence of every node. Written after the run, from ``RunResult.extra`` arrays."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["map_plots"]


def _heat(values: np.ndarray, a: dict, path: Path, title: str, label: str, positions=None, cmap="viridis") -> Path:
    nx, ny = a["cells"]
    lo, hi = a["min_m"], a["max_m"]
    fig, ax = plt.subplots(figsize=(5.4, 4.6))
    img = np.ma.masked_invalid(np.asarray(values, dtype=float).reshape(ny, nx))
    im = ax.imshow(img, origin="lower", extent=(lo[0], hi[0], lo[1], hi[1]), cmap=cmap, aspect="equal")
    fig.colorbar(im, ax=ax, label=label)
    if positions is not None:
        for q in positions:
            ax.plot(q[:, 0], q[:, 1], lw=0.4, color="white", alpha=0.5)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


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
        fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True, sharey=True)
        cells = np.arange(len(a["truth"]))
        for ax, (name, vals) in zip(axes, [("normal average", a["normal_average"]), ("centralized", a["central"]),
                                           ("Algorithm 6 (weighted)", a["estimate"])]):
            ax.plot(cells, np.where(seen, vals - a["truth"], np.nan), lw=0.6)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_ylabel("error")
            ax.set_title(name, fontsize=9)
        axes[-1].set_xlabel("cell index")
        fig.tight_layout()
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
