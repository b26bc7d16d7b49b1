"""`swarm bench`: runtime throughput of both engines, as ratios measured side by side in one run.

Every module of the ``bench`` package that defines ``rows(quick, log) -> list[Row]`` is a part of
the suite, and a module's ``PARTS`` dict {name: rows function} adds several (``module.name``);
``ORDER`` sets their place (default 50): bench/batch.py (the batch engine against the plain
numpy reference, bench/reference.py), bench/runtime.py (``runtime.processes``, ``.apps``,
``.mocap``, ``.mavlink``), and whatever module is added next: a new part needs no edit here.

A ``Row`` is one figure. Its ratio is its value over a reference: a value measured alongside
(``reference``) or another row of the same run named by ``reference_key`` (so a processes row can
be divided by the transport floor's row of another module). ``goal`` (e.g. ``">= 1.0"``) is
checked against the ratio when there is one, else against the value.

Written, in ``--out``'s folder (default bench/results/): ``bench-<time>.json`` (every row and the
environment), ``bench-<time>.md`` (the table, also printed) and ``bench-<time>.png`` (ticks/s and
agent-steps/s against N, log-log, one line per series). docs/benchmarks.md explains how to read
them. Machines here are noisy: compare ratios taken in the same run, not absolute numbers across runs.
"""

from __future__ import annotations

import importlib
import json
import math
import operator
import os
import pkgutil
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable
import bench

__all__ = ["Row", "Log", "parts", "run_suite", "table", "plot", "main"]

Log = Callable[[str], None]


@dataclass
class Row:
    """One figure of the suite."""

    key: str
    """Unique in a run, ``part/what/n=...``: other rows name it as their ``reference_key``."""
    figure: str
    """What the table says, e.g. ``batch, agent-steps/s, N = 120 (Multi-CoM)``."""
    value: float | None
    """None: not measured this run (e.g. the mocap bridge saw no frame)."""
    unit: str
    reference: float | None = None
    """The reference's value measured alongside (None: see ``reference_key``, or none)."""
    reference_key: str | None = None
    """The row (of this run) whose value is the reference."""
    reference_name: str = ""
    """What the reference is, for the table (e.g. ``numpy + cKDTree``)."""
    goal: str | None = None
    """``">= 1.0"`` / ``"<= 20"``: on the ratio when there is one, else on the value."""
    n: int | None = None
    """Swarm size (the plot's x)."""
    series: str | None = None
    """Plot line this row belongs to (None: not plotted)."""
    ticks_per_s: float | None = None
    extra: dict = field(default_factory=dict)
    ratio: float | None = None
    """value / reference (filled by the suite)."""
    met: bool | None = None
    """Whether ``goal`` holds (filled by the suite; None: no goal, or no reference yet)."""


_OPS = {">=": operator.ge, "<=": operator.le, ">": operator.gt, "<": operator.lt}


def _check(goal: str, x: float) -> bool:
    op, _, bound = goal.partition(" ")
    return bool(_OPS[op](x, float(bound)))


def parts() -> list[tuple[str, Callable[[bool, Log], list[Row]]]]:
    """(name, rows function) of every part of the suite, in ``ORDER``: a module's ``rows`` is the
    part named after the module; a module's ``PARTS`` dict names several (``module.key``), each
    run and reported on its own (one failing does not lose the others' figures)."""

    found = []
    for info in pkgutil.iter_modules(bench.__path__):
        if info.name == "suite":
            continue
        module = importlib.import_module(f"bench.{info.name}")
        order = getattr(module, "ORDER", 50)
        if callable(getattr(module, "rows", None)):
            found.append((order, info.name, module.rows))
        for sub, fn in getattr(module, "PARTS", {}).items():
            found.append((order, f"{info.name}.{sub}", fn))
    return [(name, fn) for _, name, fn in sorted(found, key=lambda t: t[0])]


def _chosen(name: str, only: list[str] | None) -> bool:
    return not only or any(name == o or name.startswith(o + ".") for o in only)


def resolve(rows: list[Row]) -> None:
    """Fill every row's ratio and goal check (references by key across the run)."""
    by_key = {r.key: r for r in rows}
    for r in rows:
        ref = r.reference
        if ref is None and r.reference_key is not None and r.reference_key in by_key:
            ref = by_key[r.reference_key].value
            r.reference = ref
            r.reference_name = r.reference_name or by_key[r.reference_key].figure
        r.ratio = round(r.value / ref, 3) if ref and r.value is not None else None
        if r.goal is not None:
            x = r.ratio if (r.reference is not None or r.reference_key is not None) else r.value
            r.met = None if x is None else _check(r.goal, x)


def _part_rows(name: str, fn, quick: bool, log: Log, errors: dict[str, str]) -> list[Row]:
    """A part's rows; a part that fails is logged and reported (``errors``), the others still run."""
    try:
        return fn(quick, log)
    except Exception as exc:  # noqa: BLE001 - one broken part must not lose the others' figures
        errors[name] = f"{type(exc).__name__}: {exc}"
        log(f"  part {name} failed: {errors[name]}")
        return []


def run_suite(quick: bool = False, only: list[str] | None = None, log: Log = print) -> dict:
    rows: list[Row] = []
    seconds: dict[str, float] = {}
    errors: dict[str, str] = {}
    chosen = parts()
    unknown = sorted(o for o in (only or []) if not any(_chosen(name, [o]) for name, _ in chosen))
    if unknown:
        raise ValueError(f"--only: no bench part {', '.join(unknown)} (parts: {', '.join(n for n, _ in chosen)})")
    for name, fn in chosen:
        if not _chosen(name, only):
            continue
        log(f"[{name}]")
        t0 = time.perf_counter()
        got = _part_rows(name, fn, quick, log, errors)
        seconds[name] = round(time.perf_counter() - t0, 1)
        keys = {r.key for r in rows}
        for r in got:
            if r.key in keys:
                raise ValueError(f"bench part {name}: row key {r.key!r} used twice")
            keys.add(r.key)
        rows += got
    resolve(rows)
    return {"suite": "swarm bench", "quick": quick, "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "python": sys.version.split()[0], "machine": platform.machine(), "cpus": os.cpu_count(),
            "load_average": [round(x, 2) for x in os.getloadavg()], "seconds_per_part": seconds,
            "errors": errors, "rows": [asdict(r) for r in rows]}


def _fmt(x: float | None) -> str:
    if x is None:
        return "–"
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    if abs(x) >= 1000:
        return f"{x:,.0f}"
    return f"{x:.3g}"


def table(doc: dict) -> str:
    """The rows as a Markdown table: figure, value, reference, ratio, goal."""
    lines = ["| figure | swarmsense | reference (same run) | ratio | goal |", "|---|---|---|---|---|"]
    for r in doc["rows"]:
        name = r["reference_name"] or r["reference_key"]
        ref = "" if r["reference"] is None and not r["reference_key"] else \
            _fmt(r["reference"]) + (f" ({name})" if name else "")
        verdict = "met" if r["met"] else "NOT met" if r["met"] is False else "?"
        goal = "" if r["goal"] is None else f"{r['goal']} {verdict}"
        lines.append(f"| {r['figure']} | {_fmt(r['value'])} {r['unit']} | {ref} | {_fmt(r['ratio'])} | {goal} |")
    return "\n".join(lines) + "\n"


def plot(doc: dict, path: Path) -> bool:
    """ticks/s and agent-steps/s against N (log-log), one line per series; False: nothing to plot."""
    series: dict[str, list[tuple[int, float]]] = {}
    for r in doc["rows"]:
        if r["series"] and r["n"] and r["ticks_per_s"]:
            series.setdefault(r["series"], []).append((r["n"], r["ticks_per_s"]))
    if not series:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    for name, points in sorted(series.items()):
        points.sort()
        n = [p[0] for p in points]
        ticks = [p[1] for p in points]
        style = "--" if "reference" in name or "floor" in name else "-"
        axes[0].plot(n, ticks, style, marker="o", label=name)
        axes[1].plot(n, [a * b for a, b in zip(n, ticks)], style, marker="o", label=name)
    for ax, what in zip(axes, ("ticks/s", "agent-steps/s")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("N (agents)")
        ax.set_ylabel(what)
        ax.grid(True, which="both", alpha=0.3)
    axes[1].legend(fontsize=8)
    fig.suptitle(f"swarm bench{' --quick' if doc['quick'] else ''}, {doc['when']} ({doc['cpus']} CPUs, "
                 f"load {doc['load_average'][0]})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def main(quick: bool = False, out: Path | None = None, only: list[str] | None = None) -> int:
    print(f"swarm bench{' --quick' if quick else ''}: parts {', '.join(n for n, _ in parts())}"
          f"{'; only ' + ', '.join(only) if only else ''}")
    doc = run_suite(quick, only)
    out = out or Path("bench") / "results" / f"bench-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    text = table(doc)
    out.with_suffix(".md").write_text(text)
    print(text, end="")
    drew = plot(doc, out.with_suffix(".png"))
    print(f"written {out}, {out.with_suffix('.md')}" + (f", {out.with_suffix('.png')}" if drew else ""))
    for name, error in doc["errors"].items():
        print(f"swarm bench: part {name} failed: {error}", file=sys.stderr)
    return 1 if doc["errors"] else 0
