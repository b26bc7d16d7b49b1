"""`swarm sweep`: a grid of noise / radio settings x laws x repeats on the batch engine.

Each grid point runs every law from the same seeds (repeat r uses seed + r), so the laws
start from the same initial states. Runs go where ``world/runs/cluster.py`` says (a local Dask
cluster, a scheduler's workers, or this process), each with its resolved scenario; the
results are one CSV row per run (``runs.csv``), a table of means over the repeats
(``table.csv``, ``table.md``) and, per law, heatmaps of the fraction of time connected and
of the mean CoM error (``heatmap_<law>.png``: rows = all grid keys but the last, columns =
the last).

Grid keys are scenario keys (``radio.loss``, ``sensing.noise_bound_m``, ...) or these
sweep-only aliases, which are NOT scenario keys (a scenario or ``--set`` rejects them) and
each set several real keys (docs/scenarios.md, "Sweep-only aliases"):

* ``noise.sigma``: every Gaussian scale at once (own position and velocity, target position
  and velocity; the C4.1 setting is 1);
* ``noise.bound``: the bounded model with this ball radius on positions (own and target);
* ``radio.loss`` and ``radio.loss_exponent`` are plain scenario keys.
"""

from __future__ import annotations

import csv
import itertools
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import msgspec
import numpy as np

from world.runs.cluster import Where, failure_summary, run_tasks
from world.runs.single import run_task
from world.sim.netstats import noisy_summary
from world.scenario import ScenarioError, load_scenario
from agent.laws import LAW_NAMES

__all__ = ["SweepSpec", "parse_grid", "expand", "run_sweep", "heatmap_figure", "heatmap_scale", "ALIASES", "METRICS"]

ALIASES: dict[str, tuple[str, ...]] = {
    "noise.sigma": ("sensing.noise_model='gaussian'", "sensing.noise_pos_sigma_m", "sensing.noise_vel_sigma_mps",
                    "sensing.noise_target_sigma_m", "sensing.noise_target_vel_sigma_mps"),
    "noise.bound": ("sensing.noise_model='bounded'", "sensing.noise_bound_m"),
}
"""Alias -> scenario keys it sets (entries with '=' are fixed assignments)."""

METRICS = ("connected_fraction", "connected_fraction_after_first", "connected_from_s", "com_error_mean",
           "com_error_mean_late", "neighbours_true_late", "neighbours_est_late", "rms_radius_late")
"""Columns of the table (docs/metrics.md, world/sim/netstats.py)."""

HEATMAPS = (("connected_fraction", "fraction of time connected", "viridis"),
            ("com_error_mean", "mean CoM error [m]", "magma_r"))


@dataclass(frozen=True)
class SweepSpec:
    scenario: str
    grid: tuple[tuple[str, tuple[str, ...]], ...]
    """(key, raw values) in command-line order."""
    laws: tuple[str, ...]
    repeat: int = 1
    overrides: tuple[str, ...] = ()


def parse_grid(items: list[str]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """'noise.sigma=0,0.5,1' -> ('noise.sigma', ('0', '0.5', '1'))."""
    out = []
    for item in items:
        if "=" not in item:
            raise ScenarioError(f"--grid {item!r}: expected KEY=v1,v2,...")
        key, raw = item.split("=", 1)
        values = tuple(v.strip() for v in raw.split(",") if v.strip())
        if not values:
            raise ScenarioError(f"--grid {key}: no values")
        out.append((key.strip(), values))
    keys = [k for k, _ in out]
    for key in keys:
        if key.split(".")[0] == "noise" and key not in ALIASES:
            import difflib

            close = difflib.get_close_matches(key, list(ALIASES), n=1, cutoff=0.6)
            raise ScenarioError(f"--grid {key}: unknown key{'; did you mean ' + close[0] + '?' if close else ''} "
                                f"(the sweep aliases are {' and '.join(ALIASES)})")
    if len(set(keys)) != len(keys):
        raise ScenarioError("--grid: a key is given twice")
    return tuple(out)


def _assignments(key: str, value: str) -> list[str]:
    targets = ALIASES.get(key, (key,))
    return [t if "=" in t else f"{t}={value}" for t in targets]


def expand(spec: SweepSpec) -> list[dict]:
    """Every run: {point: {key: value}, law, repeat, seed, overrides, spec}; ``spec`` is the
    resolved scenario (msgpack bytes), what a worker runs: it reads no scenario file."""
    base = load_scenario(spec.scenario, list(spec.overrides))
    runs = []
    keys = [k for k, _ in spec.grid]
    for values in itertools.product(*(v for _, v in spec.grid)):
        point = dict(zip(keys, values))
        sets = [a for k, v in point.items() for a in _assignments(k, v)]
        for law in spec.laws:
            ov = [*spec.overrides, *sets, f"control.law='{law}'"]
            load_scenario(spec.scenario, ov)  # fail here, with the key's name, not in a worker
            for r in range(spec.repeat):
                sc = load_scenario(spec.scenario, ov, seed=base.seed + r)
                runs.append({"point": point, "law": law, "repeat": r, "seed": base.seed + r, "overrides": ov,
                             "spec": msgspec.msgpack.encode(sc)})
    return runs


def _label(run: dict) -> str:
    return " ".join([run["law"], *(f"{k}={v}" for k, v in run["point"].items()), f"seed={run['seed']}"])


def _one(run: dict) -> dict:
    """Task (in this process or on a Dask worker): one batch run -> its Chapter 4 numbers."""
    res = run_task({"spec": run["spec"], "outputs": False})["result"]
    return {**{k: v for k, v in run.items() if k not in ("overrides", "spec")}, **noisy_summary(res),
            "wall_s": res.wall_s}


def _mean(vals: list) -> float:
    xs = [float(v) for v in vals if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(xs)) if xs else math.nan


def _table(spec: SweepSpec, results: list[dict]) -> list[dict]:
    keys = [k for k, _ in spec.grid]
    rows = []
    for values in itertools.product(*(v for _, v in spec.grid)):
        point = dict(zip(keys, values))
        for law in spec.laws:
            mine = [r for r in results if r["law"] == law and r["point"] == point]
            row = {**point, "law": law, "runs": len(mine)}
            for m in METRICS:
                row[m] = _mean([r.get(m) for r in mine])
            row["never_connected_runs"] = sum(r["connected_from_step"] is None for r in mine)
            rows.append(row)
    return rows


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.3g}"
    return str(v)


def _write_tables(out: Path, spec: SweepSpec, results: list[dict], rows: list[dict]) -> None:
    keys = [k for k, _ in spec.grid]
    with (out / "runs.csv").open("w", newline="") as fh:
        cols = [*keys, "law", "repeat", "seed", *[c for c in results[0] if c not in ("point", "law", "repeat", "seed")]]
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in sorted(results, key=lambda r: (r["law"], tuple(r["point"].values()), r["repeat"])):
            w.writerow({**r["point"], **{k: v for k, v in r.items() if k != "point"}})
    cols = list(rows[0])
    with (out / "table.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    lines = [f"# Sweep of `{spec.scenario}`: means over {spec.repeat} repeat(s) per cell", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r[c]) for c in cols) + " |" for r in rows]
    (out / "table.md").write_text("\n".join(lines) + "\n")


TINY_SPREAD = 0.05
"""A heatmap whose cells differ by less than this share of the largest |value| gets a colour
scale from 0 (so the colours are nearly equal, as the values are) and says so in its title."""


def heatmap_scale(metric: str, grid: np.ndarray) -> tuple[float | None, float | None, str]:
    """Colour limits (None: matplotlib's own) and a note for the title.

    ``connected_fraction`` is always 0..1. Otherwise, when the spread is tiny (below
    ``TINY_SPREAD`` of the largest |value|), the scale starts at 0 instead of stretching a
    0.2 m spread over the whole colour map, and the note gives the spread."""
    if metric == "connected_fraction":
        return 0.0, 1.0, ""
    ok = grid[np.isfinite(grid)]
    if ok.size < 2:
        return None, None, ""
    lo, hi = float(ok.min()), float(ok.max())
    top = float(np.abs(ok).max())
    if top > 0 and hi - lo < TINY_SPREAD * top:
        unit = " m" if metric.startswith("com_error") else ""
        return min(0.0, lo), max(0.0, hi), f"all cells within {hi - lo:.3g}{unit} ({100 * (hi - lo) / top:.2g} %)"
    return None, None, ""


def _cell_text(v: float, grid: np.ndarray) -> str:
    """The value with enough digits that cells that differ read differently."""
    ok = grid[np.isfinite(grid)]
    if not np.isfinite(v) or ok.size < 2 or ok.max() == ok.min():
        return _fmt(float(v))
    digits = max(3, int(math.ceil(math.log10(max(abs(ok).max(), 1e-12) / (ok.max() - ok.min())))) + 2)
    return f"{v:.{min(digits, 8)}g}"


def heatmap_figure(spec: SweepSpec, rows: list[dict], law: str):
    """One law's heatmaps (a matplotlib Figure): rows = all grid keys but the last, columns = the last."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [k for k, _ in spec.grid]
    col_key, col_vals = spec.grid[-1]
    row_keys = keys[:-1]
    row_points = list(itertools.product(*(v for _, v in spec.grid[:-1])))
    fig, axes = plt.subplots(1, len(HEATMAPS), figsize=(5.2 * len(HEATMAPS), 1.4 + 0.6 * max(2, len(row_points))))
    for ax, (metric, label, cmap) in zip(np.atleast_1d(axes), HEATMAPS):
        grid = np.full((len(row_points), len(col_vals)), np.nan)
        for a, rp in enumerate(row_points):
            for b, cv in enumerate(col_vals):
                want = {**dict(zip(row_keys, rp)), col_key: cv}
                hit = [r for r in rows if r["law"] == law and all(r[k] == v for k, v in want.items())]
                grid[a, b] = hit[0][metric] if hit else np.nan
        vmin, vmax, note = heatmap_scale(metric, grid)
        im = ax.imshow(grid, cmap=cmap, aspect="auto", vmin=vmin, vmax=vmax)
        for (a, b), v in np.ndenumerate(grid):
            rgb = im.cmap(im.norm(v))[:3] if np.isfinite(v) else (1.0, 1.0, 1.0)
            dark = 0.299 * rgb[0] + 0.587 * rgb[1] + 0.114 * rgb[2] < 0.5
            ax.text(b, a, _cell_text(float(v), grid), ha="center", va="center", fontsize=8,
                    color="white" if dark else "black")
        ax.set_xticks(range(len(col_vals)), col_vals)
        ax.set_xlabel(col_key)
        ax.set_yticks(range(len(row_points)), [", ".join(p) if p else "" for p in row_points])
        ax.set_ylabel(", ".join(row_keys))
        ax.set_title(f"{label}\n{note}" if note else label, fontsize=10)
        fig.colorbar(im, ax=ax)
    fig.suptitle(f"{spec.scenario}: {law} ({spec.repeat} repeat(s))")
    fig.tight_layout()
    return fig


def _heatmaps(out: Path, spec: SweepSpec, rows: list[dict]) -> list[Path]:
    import matplotlib.pyplot as plt

    paths = []
    for law in spec.laws:
        fig = heatmap_figure(spec, rows, law)
        path = out / f"heatmap_{law}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def run_sweep(spec: SweepSpec, out: Path, where: Where = Where(), quiet: bool = False) -> tuple[list[dict], list[dict]]:
    """Run the grid (``where``: world/runs/cluster.py); write runs.csv, table.*, heatmaps and, when runs
    failed, failed.csv. -> (table rows, failed runs with their ``error``). The table averages the
    runs that finished."""
    if spec.repeat < 1:
        raise ScenarioError("--repeat: must be >= 1")
    where.check()
    runs = expand(spec)
    outs = run_tasks(_one, runs, [_label(r) for r in runs], where, f"sweep {spec.scenario}", quiet=quiet)
    out.mkdir(parents=True, exist_ok=True)
    results = [o.value for o in outs if o.ok]
    failed = [{**{k: v for k, v in run.items() if k not in ("overrides", "spec")}, "error": o.error}
              for run, o in zip(runs, outs) if not o.ok]
    if failed:
        _write_failed(out, spec, failed)
    if not results:
        return [], failed
    rows = _table(spec, results)
    _write_tables(out, spec, results, rows)
    _heatmaps(out, spec, rows)
    return rows, failed


def _write_failed(out: Path, spec: SweepSpec, failed: list[dict]) -> None:
    keys = [k for k, _ in spec.grid]
    with (out / "failed.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=[*keys, "law", "repeat", "seed", "error"])
        w.writeheader()
        for f in failed:
            w.writerow({**f["point"], **{k: v for k, v in f.items() if k != "point"}})


def main(args) -> int:
    """The CLI verb (world/cli/swarm.py)."""
    import time


    laws = tuple(x.strip() for x in args.laws.split(",") if x.strip())
    bad = [law for law in laws if law not in LAW_NAMES]
    if bad:
        raise ScenarioError(f"--laws: unknown {bad}; known: {', '.join(LAW_NAMES)}")
    spec = SweepSpec(args.scenario, parse_grid(args.grid), laws, args.repeat, tuple(args.overrides))
    out = args.out or Path("runs") / f"sweep-{Path(args.scenario).stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    where = Where(cluster=args.cluster, workers=args.workers, serial=args.serial)
    rows, failed = run_sweep(spec, out, where=where, quiet=args.quiet)
    if rows:
        print((out / "table.md").read_text())
        print(f"swarm sweep: results in {out}/ (runs.csv, table.csv, table.md, heatmap_<law>.png"
              f"{', failed.csv' if failed else ''})")
    if failed:
        total = len(failed) + sum(r["runs"] for r in rows)
        print(failure_summary("swarm sweep", total, [(_label(f), f["error"]) for f in failed]), file=sys.stderr)
        return 1
    return 0
