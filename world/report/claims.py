"""The claims framework: the claims of docs/claims.md as checks over run folders.

A `Claim` names the runs it needs (scenario, law, overrides) and a check: a function over
the loaded runs (and a folder for its figures) returning a `Verdict` -- our figure as text,
whether the claim holds, and the PNGs it drew -- or None when the runs do not cover it.
Each chapter module (ch2.py ... ch6.py) lists its own `Claim`s in ``CLAIMS``; registry.py
assembles them; `swarm report --reproduce` runs every `RunSpec`. The seed policy (how many
seeds a report runs, and which) lives here, once.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from itertools import count, islice
from pathlib import Path
from typing import Callable

import numpy as np

from world.runs.provenance import scenario_hash
from world.scenario import load_scenario

__all__ = ["Run", "RunSpec", "Verdict", "Claim", "load_run", "find", "match_runs", "plot_series", "spec_seeds", "FULL_SEEDS",
           "QUICK_SEEDS", "MATCHED", "MATCHED_TAG", "MIN_SEEDS", "seed_rule"]


@dataclass(frozen=True)
class RunSpec:
    """One run a claim needs: a bundled scenario under one law, plus overrides."""

    scenario: str
    law: str
    overrides: tuple[str, ...] = ()
    quick_overrides: tuple[str, ...] = ()
    """Extra overrides for ``--quick`` (fewer steps, agents or recorded frames)."""
    tag: str = ""
    """Tells apart runs of one scenario and law with different overrides (folder suffix)."""
    episodes: int = 0
    """> 0: a learning run (``swarm learn``) of this many episodes per seed, instead of one run."""
    seeds: tuple[int, ...] = ()
    """Learning runs: the seeds (each a separate learning history)."""
    quick_episodes: int = 0
    quick_seeds: tuple[int, ...] = ()
    """``--quick`` replacements (0 / empty: the same as the full run)."""
    full_only: bool = False
    """Skipped by ``--quick`` (e.g. the extra seeds of a claim checked over many seeds)."""
    seeded: bool = True
    """False: the run has no random state (the seed changes nothing): one run, whatever --seeds says."""

    def resolve(self, quick: bool = False, seed: int | None = None):
        """The Scenario this spec runs (``--quick`` form; at ``seed`` unless the overrides fix it)."""

        pinned = any(o.startswith("seed=") for o in self.overrides)
        return load_scenario(self.scenario, [f"control.law={self.law!r}", *self.overrides,
                                             *(self.quick_overrides if quick else ())],
                             seed=None if pinned or seed is None else seed)

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.scenario, self.law, self.tag)

    @property
    def folder(self) -> str:
        return f"{self.scenario}-{self.law}" + (f"-{self.tag}" if self.tag else "")


@dataclass
class Run:
    """A run folder: metrics.json and timeseries.csv."""

    path: Path
    doc: dict
    series: dict[str, np.ndarray]
    keys: set[tuple[str, str, str]] = field(default_factory=set)
    """(scenario, law, tag) of every RunSpec whose resolved scenario this run ran (``match_runs``)."""
    variant: str = ""
    """'full' or 'quick': which form of its RunSpec the run matched."""
    refused: str = ""
    """Why no claim uses this run (its scenario differs from every claim's, or no provenance)."""

    @property
    def seed(self) -> int | None:
        return self.doc.get("provenance", {}).get("seed", self.doc.get("seed"))

    @property
    def scenario(self) -> str:
        return self.doc.get("scenario", "")

    @property
    def law(self) -> str:
        return self.doc.get("law", "")

    @property
    def summary(self) -> dict:
        return self.doc.get("summary", {})


@dataclass
class Verdict:
    """One check of a claim over the runs of one seed (or, ``Claim.per_seed = False``, over all)."""

    figure: str
    """Our numbers, in words."""
    holds: bool
    figures: list[Path] = field(default_factory=list)
    note: str = ""
    parts: dict[str, bool] = field(default_factory=dict)
    """Each part of the claim (and each baseline beaten) -> whether it holds: some but not all
    holding makes the verdict 'partly'. The names go into the verdict's one-line reason."""
    numbers: dict[str, float | list[float]] = field(default_factory=dict)
    """The headline numbers, averaged (with their spread) over the seeds in the report (a list:
    one value per seed, for a check that covers every seed itself)."""


@dataclass(frozen=True)
class Claim:
    id: str
    text: str
    runs: tuple[RunSpec, ...]
    check: Callable[[list[Run], Path], Verdict | None]
    theirs: str = ""
    """The dissertation's figure for the claim, shown beside ours."""
    per_seed: bool = True
    """True: ``check`` judges one seed, the report calls it once per seed and counts "holds in k
    of n". False: ``check`` itself covers every seed (Chapters 5 and 6)."""
    variant_of: str = ""
    """A corrected variant: the id of the claim as written that it sits beside (its own row in the
    report's variants table; docs/claims.md says why). Empty: the method as written."""
    variant: str = ""
    """The variant's name: the law, partition method or option value that differs from the method
    as written (e.g. ``learning.alpha_schedule='visits'``)."""
    baseline: str = ""
    """What both the method as written and the variant are compared against, in words."""
    why: str = ""
    """One line: the cause of the shortfall the variant repairs (the table's reason column)."""

    @property
    def quoted(self) -> str:
        """The id of the claim whose text the brief states (the variant's as-written claim)."""
        return self.variant_of or self.id


MIN_SEEDS = 3
"""A claim "holds" only over at least this many seeds; over fewer its verdict is "not enough seeds"."""


def seed_rule(status: str, k: int, n: int) -> str:
    """The verdict after the seed rule: "holds" over fewer than MIN_SEEDS seeds becomes
    "not enough seeds (k of n)" (k: seeds where it holds; n: seeds judged). Other verdicts stand."""
    if status == "holds" and n < MIN_SEEDS:
        return f"not enough seeds ({k} of {n})"
    return status


FULL_SEEDS = 10
"""Seeds per run in the full report (``--seeds`` changes it)."""
QUICK_SEEDS = 1
"""Seeds per run in ``--quick`` (CI's budget): the scenario's own seed only; the report says so."""


def spec_seeds(spec: RunSpec, n: int) -> list[int | None]:
    """The seeds ``reproduce`` runs ``spec`` at: the scenario's own seed first, then 1, 2, ... (None:
    one run at the scenario's seed, for a spec that fixes its seed or has no random state)."""
    if spec.episodes or not spec.seeded or any(o.startswith("seed=") for o in spec.overrides):
        return [None]
    own = spec.resolve().seed
    return [own, *islice((s for s in count(1) if s != own), max(0, n - 1))]


MATCHED = ("control.c1_mt=6.0", f"control.c2_mt={4.0 * math.sqrt(3.0)!r}")
"""No-CoM with the total tracking gain of Multi-CoM / Single-CoM (c1_mt + c1_mc = 3 + 3, c2 = 2 sqrt 3
+ 2 sqrt 3): the fair baseline for the CoM terms (docs/claims.md, Chapter 2)."""
MATCHED_TAG = "matched"


def _num(x: str) -> float:
    try:
        return float(x)
    except ValueError:
        return math.nan


def load_run(path: Path) -> Run:
    doc = json.loads((path / "metrics.json").read_text())
    series: dict[str, np.ndarray] = {}
    ts = path / "timeseries.csv"
    if ts.exists():
        with ts.open() as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            series = {k: np.array([_num(r[k]) for r in rows]) for k in rows[0]}
    return Run(path, doc, series)


def find(runs: list[Run], scenario: str, law: str | None = None, tag: str | None = None) -> Run | None:
    """The last run in ``runs`` that ran the RunSpec (``scenario``, ``law``, ``tag``) (see ``match_runs``);
    ``law`` None: any law."""
    hits = [r for r in runs if any(k[0] == scenario and (law is None or k[1] == law) and k[2] == (tag or "")
                                   for k in r.keys)]
    return hits[-1] if hits else None


def match_runs(runs: list[Run], specs: list[RunSpec]) -> None:
    """Tie each run to the RunSpecs it ran: its provenance ``config_hash`` must equal the hash of the
    spec's resolved scenario (full or ``--quick`` form, at the run's seed). A run of a claim's
    scenario and law whose hash differs (other overrides, another version of the file) is refused
    with the reason in ``Run.refused``; so is a run without provenance (made before it was recorded)."""
    cache: dict[tuple, str] = {}

    def want(spec: RunSpec, quick: bool, seed: int | None) -> str:
        k = (spec.key, spec.overrides, quick, seed)
        if k not in cache:
            cache[k] = scenario_hash(spec.resolve(quick, seed))
        return cache[k]

    for r in runs:
        mine = [s for s in specs if s.scenario == r.scenario and s.law == r.law]
        if not mine:
            continue
        have = r.doc.get("provenance", {}).get("config_hash")
        if not have:
            r.refused = "no provenance in metrics.json (made before it was recorded): re-make the run"
            continue
        seed = None if r.doc.get("learning") else r.seed
        for s in mine:
            for quick in (False, True):
                if want(s, quick, seed) == have:
                    r.keys.add(s.key)
                    r.variant = r.variant or ("quick" if quick and s.quick_overrides else "full")
        if not r.keys:
            ov = r.doc.get("provenance", {}).get("overrides")
            r.refused = ("its scenario differs from every claim's run of " f"{r.scenario} under {r.law} (overrides: "
                         + (" ".join(ov) if ov else "none recorded" if ov is None else "none") + ")")


# --------------------------------------------------------------------------- figures

def plot_series(runs: dict[str, Run], key: str, path: Path, title: str, ylabel: str, log: bool = False,
                 shade: str | None = "near_obstacle") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7.5, 3.6), constrained_layout=True)
    shaded = False
    for label, run in runs.items():
        t, y = run.series.get("t"), run.series.get(key)
        if t is None or y is None:
            continue
        if shade and shade in run.series and not shaded:
            near = run.series[shade] > 0
            if near.any():
                ax.fill_between(t, 0, 1, where=near, transform=ax.get_xaxis_transform(), color="tab:orange",
                                alpha=0.12, lw=0, label="obstacle window")
                shaded = True
        ax.plot(t, y, lw=1.4, label=label)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


