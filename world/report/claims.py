"""The claims of docs/claims.md as checks over run folders: a registry that chapters extend.

A `Claim` names the runs it needs (scenario, law, overrides) and a check: a function over
the loaded runs (and a folder for its figures) returning a `Verdict` -- our figure as text,
whether the claim holds, and the PNGs it drew -- or None when the runs do not cover it.
Add a chapter by registering more `Claim`s; `swarm report --reproduce` runs every `RunSpec`.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["Run", "RunSpec", "Verdict", "Claim", "CLAIMS", "register", "load_run", "find", "match_runs", "run_specs"]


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
        from world.scenario import load_scenario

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


CLAIMS: dict[str, Claim] = {}


def register(claim: Claim) -> Claim:
    if claim.id in CLAIMS:
        raise ValueError(f"claim {claim.id} registered twice")
    CLAIMS[claim.id] = claim
    return claim


def run_specs() -> list[RunSpec]:
    """Every run the registered claims need, each once, in registry order."""
    seen: dict[tuple, RunSpec] = {}
    for c in CLAIMS.values():
        for s in c.runs:
            seen.setdefault((s.scenario, s.law, s.overrides, s.tag), s)
    return list(seen.values())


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


def match_runs(runs: list[Run]) -> None:
    """Tie each run to the RunSpecs it ran: its provenance ``config_hash`` must equal the hash of the
    spec's resolved scenario (full or ``--quick`` form, at the run's seed). A run of a claim's
    scenario and law whose hash differs (other overrides, another version of the file) is refused
    with the reason in ``Run.refused``; so is a run without provenance (made before it was recorded)."""
    from world.runs.provenance import scenario_hash

    cache: dict[tuple, str] = {}

    def want(spec: RunSpec, quick: bool, seed: int | None) -> str:
        k = (spec.key, spec.overrides, quick, seed)
        if k not in cache:
            cache[k] = scenario_hash(spec.resolve(quick, seed))
        return cache[k]

    specs = run_specs()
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

def _plot_series(runs: dict[str, Run], key: str, path: Path, title: str, ylabel: str, log: bool = False,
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


# --------------------------------------------------------------------------- chapter 2

_C22_LAWS = ("no_com", "single_com", "multi_com")
_LATTICE_D_M = 7.5
_MATCHED = ("control.c1_mt=6.0", f"control.c2_mt={4.0 * math.sqrt(3.0)!r}")
"""No-CoM with the total tracking gain of Multi-CoM / Single-CoM (c1_mt + c1_mc = 3 + 3, c2 = 2 sqrt 3
+ 2 sqrt 3): the fair baseline for the CoM terms (CLAIMS.md, Chapter 2 "Checked here")."""
_MATCHED_TAG = "matched"


def _catch_up(run: Run) -> tuple[int | None, float]:
    """(first recorded iteration from which the tracking error stays below 10 m, max error afterwards)."""
    err, steps = run.series["com_error"], run.series["step"]
    small = err < 10.0
    settle = next((i for i in range(len(err)) if small[i:].all()), None)
    return (None, math.nan) if settle is None else (int(steps[settle]), float(err[settle:].max()))


def _floor(run: Run, from_iteration: int) -> float:
    """Mean tracking error from ``from_iteration`` on (the error floor once caught up)."""
    keep = run.series["step"] >= from_iteration
    return float(np.mean(run.series["com_error"][keep]))


def _c21(runs: list[Run], figdir: Path) -> Verdict | None:
    run = find(runs, "ch2_single_sensor")
    if run is None or "com_error" not in run.series:
        return None
    err, steps = run.series["com_error"], run.series["step"]
    exact = find(runs, "ch2_single_sensor", "potential_field", "exact")
    curves = {"potential field, literal (u = (p_r - p) / dt)": run}
    if exact is not None and "com_error" in exact.series:
        curves["potential field, exact velocity command"] = exact
    fig = _plot_series(curves, "com_error", figdir / "c2_1_tracking_error.png",
                       "C2.1 single sensor: tracking error", "error [m]", log=True, shade=None)
    at33 = float(err[np.argmin(abs(steps - 33))]) if len(err) else math.nan
    it, after = _catch_up(run)
    if it is None:
        return Verdict(f"error never stays below 10 m (final {err[-1]:.1f} m)", False, [fig],
                       parts={"small and stays small": False, "after ~33 iterations": False})
    parts = {"small (< 10 m) and stays small": after < 10.0, "after ~33 iterations (<= 36)": it <= 36}
    text = (f"literal command: error < 10 m for good from iteration {it} (t = {run.series['t'][steps == it][0]:.1f} s), "
            f"max afterwards {after:.1f} m, mean afterwards {_floor(run, it):.2f} m; at iteration 33: {at33:.1f} m")
    numbers = {"catch-up iteration": it, "mean error afterwards [m]": _floor(run, it)}
    if exact is not None and "com_error" in exact.series:
        ie, ae = _catch_up(exact)
        text += (f"; exact command (control.velocity_command = 'exact'): "
                 + (f"from iteration {ie}, max afterwards {ae:.1f} m, mean afterwards {_floor(exact, ie):.2f} m"
                    if ie is not None else "never below 10 m for good"))
        numbers["catch-up iteration, exact"] = ie if ie is not None else math.nan
        numbers["mean error afterwards, exact [m]"] = _floor(exact, ie) if ie is not None else math.nan
    return Verdict(text, all(parts.values()), [fig],
                   "the velocity cap ||p_max|| = 77.8 m/s vs the target's 70 m/s sets the catch-up "
                   "(~41 iterations at dt = 0.1 s, see ch2_single_sensor.toml); the literal command u = (p_r - p)/dt on "
                   "a zero-order hold acts half a step late, which leaves the error floor; the exact command does not",
                   parts=parts, numbers=numbers)


def _c22(runs: list[Run], figdir: Path) -> Verdict | None:
    parts: dict[str, bool] = {}
    text, figs, numbers, covered = [], [], {}, False

    def part(name: str, ok: bool) -> None:
        parts[name] = parts.get(name, True) and bool(ok)

    for name in ("ch2_sine", "ch2_circle"):
        got = {law: find(runs, name, law) for law in _C22_LAWS}
        if any(r is None for r in got.values()):
            continue
        covered = True
        matched = find(runs, name, "no_com", _MATCHED_TAG)
        s = {law: r.summary for law, r in got.items()}
        err = {law: s[law].get("com_error_obstacle_mean") for law in _C22_LAWS}
        gap = {law: s[law].get("past_gap_after_target") for law in _C22_LAWS}
        short = name.removeprefix("ch2_")
        if None in err.values() or None in gap.values():
            text.append(f"{name}: obstacle window or gap crossing not reached")
            part("obstacle window reached", False)
            continue
        part("Single < 0.7 x No-CoM error", err["single_com"] < 0.7 * err["no_com"])
        part("Multi < 0.85 x No-CoM error", err["multi_com"] < 0.85 * err["no_com"])
        part("more agents past the gap", gap["single_com"] > gap["no_com"] and gap["multi_com"] > gap["no_com"])
        coll = {law: s[law].get("collisions") for law in _C22_LAWS}
        dev = {law: s[law].get("deviation_energy_final") for law in _C22_LAWS}
        part("no collisions", all(c == 0 for c in coll.values()))
        part("alpha-lattice", all(d is not None and d < 0.01 * _LATTICE_D_M**2 for d in dev.values()))
        line = (f"{name}: CoM error in the obstacle window No/Single/Multi "
                f"{err['no_com']:.1f} / {err['single_com']:.1f} / {err['multi_com']:.1f} m; "
                f"agents past the gap 1 s after the target {gap['no_com']} / {gap['single_com']} / {gap['multi_com']}; "
                f"collisions {'/'.join(str(coll[k]) for k in _C22_LAWS)}; final lattice deviation energy "
                f"{' / '.join(f'{dev[k]:.3f}' for k in _C22_LAWS)} m^2")
        numbers.update({f"{short} error No-CoM": err["no_com"], f"{short} Single": err["single_com"],
                        f"{short} Multi": err["multi_com"]})
        labels = {"No-CoM (2.38)": got["no_com"], "Single-CoM (2.42)": got["single_com"],
                  "Multi-CoM (2.43)": got["multi_com"]}
        if matched is not None:
            em, gm = matched.summary.get("com_error_obstacle_mean"), matched.summary.get("past_gap_after_target")
            # The two halves of "beats" apart, so the reason says which one fails (and on which target).
            for law, who in (("single_com", "Single"), ("multi_com", "Multi")):
                part(f"{who}: smaller error than gain-matched No-CoM", em is not None and err[law] < em)
                part(f"{who}: as many past the gap as gain-matched No-CoM ({short})",
                     gm is None or gap[law] >= gm)
            line += (f"; gain-matched No-CoM (c1_mt = 6, c2_mt = 4 sqrt 3): error {em:.1f} m, {gm} past the gap"
                     if em is not None and gm is not None else "; gain-matched No-CoM: window not reached")
            numbers[f"{short} matched No-CoM"] = em if em is not None else math.nan
            labels["No-CoM, gain-matched"] = matched
        text.append(line)
        figs.append(_plot_series(labels, "com_error", figdir / f"c2_2_{name}_com_error.png",
                                 f"C2.2 {name}: CoM-to-target error", "CoM error [m]"))
        if all("past_gap" in r.series for r in labels.values()):
            figs.append(_plot_series(labels, "past_gap", figdir / f"c2_2_{name}_past_gap.png",
                                     f"C2.2 {name}: agents past the gap", "agents", shade=None))
    if not covered:
        return None
    return Verdict("; ".join(text), all(parts.values()), figs,
                   "'clearly smaller': Single < 0.7 x No-CoM and Multi < 0.85 x No-CoM; lattice: deviation "
                   "energy < 0.01 d^2; 'beats the gain-matched No-CoM': a smaller obstacle-window error and at least "
                   "as many agents past the gap as No-CoM with c1_mt = 6, c2_mt = 4 sqrt 3 (the CoM laws' total gain)",
                   parts=parts, numbers=numbers)


def _c23(runs: list[Run], figdir: Path) -> Verdict | None:
    run = find(runs, "ch2_free_space", "single_com")
    if run is None or "com_error" not in run.series:
        return None
    err = run.series["com_error"]
    e0, ef = float(err[0]), float(err[-1])
    half = len(err) // 2
    # exponential: log error falls roughly linearly; report the fitted rate over the first half
    t = run.series["t"]
    ok = np.isfinite(err[:half]) & (err[:half] > 0)
    rate = float(-np.polyfit(t[:half][ok], np.log(err[:half][ok]), 1)[0]) if ok.sum() > 2 else math.nan
    fig = _plot_series({"Single-CoM (2.42)": run}, "com_error", figdir / "c2_3_free_space_com_error.png",
                       "C2.3 free space: CoM error (log scale)", "CoM error [m]", log=True, shade=None)
    parts = {"converges (< 2% of the initial error)": ef < 0.02 * e0, "exponential (fitted rate > 0)": rate > 0}
    return Verdict(f"CoM error {e0:.1f} m -> {ef:.3f} m after {t[-1]:.1f} s ({ef / e0:.2%} of the initial); "
                   f"fitted decay rate {rate:.2f} 1/s", all(parts.values()), [fig], parts=parts,
                   numbers={"final / initial error": ef / e0, "decay rate [1/s]": rate})


_C21_EXACT = ("control.velocity_command='exact'",)

register(Claim("C2.1", "Single sensor with the potential field (2.6)-(2.11), circle target, lambda1 = 9: the "
               "tracking error becomes small after ~33 iterations and stays small.",
               (RunSpec("ch2_single_sensor", "potential_field", seeded=False),
                RunSpec("ch2_single_sensor", "potential_field", _C21_EXACT, tag="exact", seeded=False)), _c21,
               theirs="error small after ~33 iterations (Figures 2.2-2.3)"))
register(Claim("C2.2", "120 agents, sine and circle targets, two obstacles with a narrow gap: the CoM-to-target "
               "error of Single-CoM (2.42) and Multi-CoM (2.43) is clearly smaller than No-CoM's (2.38) in "
               "the obstacle space, more agents pass the gap at the same time; all form an alpha-lattice, "
               "no collisions. Baseline beside it: No-CoM with the same total tracking gain.",
               tuple(RunSpec(name, law, quick_overrides=("sim.record_every=20",))
                     for name in ("ch2_sine", "ch2_circle") for law in _C22_LAWS)
               + tuple(RunSpec(name, "no_com", _MATCHED, ("sim.record_every=20",), tag=_MATCHED_TAG)
                       for name in ("ch2_sine", "ch2_circle")), _c22,
               theirs="Single/Multi-CoM clearly smaller error than No-CoM near obstacles, more agents through the gap "
                      "(Figures 2.6-2.7, no numbers)"))
register(Claim("C2.3", "In free space the CoM of Single-CoM converges exponentially to the target (Theorem 2).",
               (RunSpec("ch2_free_space", "single_com", quick_overrides=("sim.record_every=20",)),), _c23,
               theirs="exponential convergence (Theorem 2)"))


# --------------------------------------------------------------------------- Chapter 3

def _c31(runs: list[Run], figdir: Path) -> Verdict | None:
    base, mia, nodamp = (find(runs, "ch3_mia", "informed_baseline"), find(runs, "ch3_mia", "mia"),
                         find(runs, "ch3_mia", "mia", "nodamp"))
    if base is None or mia is None:
        return None
    sb, sm = base.summary, mia.summary
    parts = {"Algorithm 3 keeps C = 1": sm.get("connectivity_min_from") == 1.0,
             "(3.1) breaks the network": (sb.get("connectivity_min_from") or 1.0) < 1.0}
    numbers = {"min C (3.1)": sb.get("connectivity_min_from", math.nan),
               "min C Algorithm 3": sm.get("connectivity_min_from", math.nan)}
    text = (f"after the rendezvous: (3.1) connected {sb.get('connected_fraction_from', 0):.0%} of the time "
            f"(min C = {sb.get('connectivity_min_from', 0):.2f}), Algorithm 3 {sm.get('connected_fraction_from', 0):.0%} "
            f"(min C = {sm.get('connectivity_min_from', 0):.2f})")
    note = "connectivity holds in a band of tracking gain (c1_t = 3 here; from c1_t = 5 Algorithm 3 also breaks, then reconnects)"
    if nodamp is not None and mia.doc.get("informed") and nodamp.doc.get("informed"):
        od, om = nodamp.doc["informed"]["overshoot_ratio"], mia.doc["informed"]["overshoot_ratio"]
        text += f"; informed agents' overshoot {od:.2f} x the initial distance without damping, {om:.2f} with it"
        parts["damping removes the overshoot (< 0.1 x)"] = om < 0.1
        numbers.update({"overshoot, no damping": od, "overshoot, damping": om})
        note += "; the overshoot is not '(almost) gone' with the damping term (Algorithm 2 damps absolute velocity)"
    figs = [_plot_series({"(3.1)": base, "Algorithm 3": mia}, "connectivity", figdir / "c3_1_connectivity.png",
                         "C3.1: connectivity C(t), 2 of 50 informed", "C(t)", shade=None)]
    return Verdict(text, all(parts.values()), figs, note, parts=parts, numbers=numbers)


_C32_MATCHED = ("control.c1_mt=6.0",)
"""The regular law with the adaptive law's boosted tracking gain c1_mt' = 2 c1_mt (its c2 = 2 sqrt 6)."""


def _c32(runs: list[Run], figdir: Path) -> Verdict | None:
    ada, reg = find(runs, "ch3_adaptive", "adaptive"), find(runs, "ch3_adaptive", "no_com")
    if ada is None or reg is None:
        return None
    matched = find(runs, "ch3_adaptive", "no_com", _MATCHED_TAG)
    sa, sr = ada.summary, reg.summary
    parts = {"adaptive stays connected": sa["connectivity_final"] == 1.0,
             "regular (2.38) fragments": sr["connectivity_final"] < 1.0,
             "adaptive error < 0.3 x regular": sa["com_error_final"] < 0.3 * sr["com_error_final"]}
    shrink = ""
    if "d_alpha_min" in ada.series:
        d = ada.series["d_alpha_min"]
        shrink = f"; smallest d_i^alpha {np.nanmin(d):.2f} vs {np.nanmax(d):.2f} (sigma-norm units), recovered at the end"
    numbers = {"final C adaptive": sa["connectivity_final"], "final C regular": sr["connectivity_final"],
               "final error adaptive [m]": sa["com_error_final"], "final error regular [m]": sr["com_error_final"]}
    curves = {"adaptive (3.12)": ada, "regular (2.38)": reg}
    extra = ""
    if matched is not None:
        sm = matched.summary
        parts["adaptive beats the regular law at c1_mt' = 2 c1_mt"] = (
            sa["connectivity_final"] >= sm["connectivity_final"] and sa["com_error_final"] < sm["com_error_final"])
        numbers["final error regular, c1_mt = 6 [m]"] = sm["com_error_final"]
        extra = (f"; regular law with the adaptive law's gain (c1_mt = 6): final C {sm['connectivity_final']:.2f}, "
                 f"final error {sm['com_error_final']:.1f} m, {sm.get('past_gap_final')} past the gap")
        curves["regular (2.38), c1_mt = 6"] = matched
    figs = [_plot_series(curves, "com_error", figdir / "c3_2_com_error.png",
                         "C3.2: CoM error through an 18 m gap", "CoM error [m]")]
    return Verdict(f"final C = {sa['connectivity_final']:.2f} (adaptive) vs {sr['connectivity_final']:.2f} (regular); "
                   f"final CoM error {sa['com_error_final']:.1f} vs {sr['com_error_final']:.1f} m; agents past the gap "
                   f"{sa.get('past_gap_final')} vs {sr.get('past_gap_final')}{shrink}{extra}", all(parts.values()), figs,
                   "gap layout ours (18 m, ~2.6 d): with 12 m both laws leave agents stuck, with 24 m both pass. "
                   "Where the adaptive law fragments (seed 21: final C 0.65, 135 m) it is the law as written, not a "
                   "bug: agents squeezed into the gap drop below 3 alpha-neighbours and switch to the weak gains "
                   "(3.7)-(3.8), half the cohesion (c1_alpha' = c1_alpha / 2, our choice of the unspecified value) and "
                   "twice the tracking gain; the 15 agents through first race after the 130 m/s target while 35 stay "
                   "jammed in front of the obstacles for ~1.2 s. With c1_alpha' = c1_alpha seed 21 passes whole "
                   "(C 1.00, 13.8 m) but seeds 4 and 27 get worse (45 and 42 m), so no corrected variant is offered",
                   parts=parts, numbers=numbers)


def _group_line(doc: dict) -> str:
    def fmt(x: float | None, unit: str = " s") -> str:
        return "never" if x is None else f"{x:.2f}{unit}"

    return "; ".join(f"G{g['id'] + 1}: n = {g['size']}, t_T = {fmt(g['tracking_time_s'])}, t_F = "
                     f"{fmt(g['formation_time_s'])}, D_tt as summed path / per-agent path / CoM path / summed "
                     f"distance to the target at the split = {fmt(g['travel_distance'], '')} / "
                     f"{fmt(g.get('travel_distance_mean'), '')} / {fmt(g.get('travel_distance_com'), '')} / "
                     f"{fmt(g.get('target_distance_sum'), ' m')}"
                     for g in doc.get("groups", []))


_DTT_READINGS = (("travel_distance", "summed path"), ("travel_distance_mean", "per-agent path"),
                 ("travel_distance_com", "CoM path"), ("target_distance_sum", "summed distance to target"))
"""The readings of Table 3.1's D_tt (world/sim/groups.py group_summary): each is reported, none is chosen."""


def _dtt_total(doc: dict, key: str) -> float | None:
    """D_SGGP^t = D_tt^G1 + D_tt^G2 under one reading (None if a group has no value)."""
    vals = [g.get(key) for g in doc.get("groups", [])]
    return float(sum(vals)) if vals and all(v is not None for v in vals) else None


_C33_ITER840 = ("targets.1.appear_s=1.68",)
"""Target 2 at "iteration 840" (1.68 s at dt = 0.002), the dissertation's other statement of the time."""


def _split_line(run: Run, when: str) -> tuple[bool, str]:
    """Whether SGGP selected exactly n/2, and one line: how many, and why not (components)."""
    part, gs = run.doc.get("partition", {}), run.doc.get("groups", [])
    seeds = part.get("seeds") or ([part["seed"]] if part.get("seed") is not None else [])
    n = len(part.get("selected", []))
    exact = [g["size"] for g in gs] == [60, 60]
    line = f"target 2 at {when}: SGGP selected {n}"
    if len(seeds) > 1:
        line += (f" (the protocol graph had {len(seeds)} components when target 2 appeared: each elects its own "
                 f"seed, and a component smaller than Theta_S joins whole)")
    return exact, line


def _c33(runs: list[Run], figdir: Path) -> Verdict | None:
    sg, rs = find(runs, "ch3_sggp", "no_com"), find(runs, "ch3_sggp", "no_com", "rs")
    if sg is None or rs is None:
        return None
    gs = sg.doc.get("groups", [])
    part = sg.doc.get("partition", {})
    exact, split = _split_line(sg, "1.26 s")
    late = find(runs, "ch3_sggp", "no_com", "iter840")
    formed = all(g["formation_time_s"] == 0.0 for g in gs)
    t_sggp = sum(max(g["tracking_time_s"] or math.inf, g["formation_time_s"] or 0.0) for g in gs)
    t_rs = sum(max(g["tracking_time_s"] or math.inf, g["formation_time_s"] or math.inf) for g in rs.doc.get("groups", []))
    parts = {"exactly n/2 by message passing": exact, "t_F = 0 for both groups": formed,
             "SGGP faster than RS (sum of max(t_T, t_F))": t_sggp < t_rs}
    if late is not None:
        exact_late, split_late = _split_line(late, "iteration 840 (1.68 s)")
        split += "; " + split_late
        parts["ours: exactly n/2 with target 2 at iteration 840"] = exact_late
        parts["ours: t_F = 0 for both groups at iteration 840"] = all(g["formation_time_s"] == 0.0
                                                                       for g in late.doc.get("groups", []))
    totals = []
    for key, what in _DTT_READINGS:
        a, b = _dtt_total(sg.doc, key), _dtt_total(rs.doc, key)
        if a is not None and b is not None and b > 0:
            totals.append(f"{what} {a:.0f} vs {b:.0f} ("
                          + (f"{1.0 - a / b:.0%} shorter)" if a <= b else f"{a / b - 1.0:.0%} longer)"))
            parts[f"ours: total D_tt ({what}) SGGP < RS"] = a < b
        else:
            totals.append(f"{what}: {'RS gives none (it never tracks within the run)' if a is not None else 'none'}")
    rs_dtt = "total D_tt SGGP vs RS (Table 3.1: 14311.6 vs 15378.7, 7% shorter): " + "; ".join(totals)
    figs = [_plot_series({"SGGP": sg, "RS (one draw)": rs}, "com_error_g1", figdir / "c3_3_group2_error.png",
                         "C3.3: group 2's CoM error to target 2", "error [m]", shade=None)]
    numbers = {f"G{g['id'] + 1} t_T [s]": g["tracking_time_s"] if g["tracking_time_s"] is not None else math.nan
               for g in gs}
    numbers["SGGP selected"] = len(part.get("selected", []))
    if late is not None:
        numbers["SGGP selected, iteration 840"] = len(late.doc.get("partition", {}).get("selected", []))
    for key, what in _DTT_READINGS:  # Table 3.1's G1: 1185.6
        numbers[f"G1 D_tt as {what}"] = gs[0].get(key) if gs and gs[0].get(key) is not None else math.nan
    return Verdict(f"{split}; SGGP ({part.get('rounds')} rounds, {part.get('messages')} messages): {_group_line(sg.doc)}; "
                   f"RS: {_group_line(rs.doc)}; sum of max(t_T, t_F): SGGP {t_sggp:.2f} s vs RS "
                   f"{'not reached in the run' if math.isinf(t_rs) else f'{t_rs:.2f} s'}; {rs_dtt}",
                   all(v for k, v in parts.items() if not k.startswith("ours:")), figs,
                   "Theta_T = 40 m, Theta_F = 1 m^2 (ours); RS here is one draw (swarm run --repeat 50 "
                   "--repeat-key partition.rs_seed averages it): its random halves stay interleaved, held by the "
                   "alpha cohesion, so Table 3.1's finite RS times do not reproduce. D_tt four ways: the members' summed "
                   "path (what Table 3.1's 1185.6 cannot be: 60 agents x ~36 m/s x 1.2 s > 2,600 m), per agent, the "
                   "CoM's own path, and the members' summed distance to the target at the split (Table 3.1's wording: "
                   "'the total travel distance between all sensors in the each group and its target'). The text puts "
                   "target 2's appearance at t = 1.26 s and at iteration 840 (1.68 s at dt = 0.002): ch3_sggp.toml "
                   "uses the time; SGGP assumes a connected network, and at 1.26 s the swarm (random start at t = 0) "
                   "may still have stragglers, each its own component; the run at iteration 840 is beside it. SGGP keeps the "
                   "selected group connected, not the rest: at iteration 840 group 1 (the agents left) falls into 3-5 "
                   "pieces in seeds 1-3 (0.3 s after the split), so its t_F, which needs a connected group, never comes",
                   parts=parts, numbers=numbers)


def _window(run: Run, key: str) -> float:
    near = run.series.get("near_obstacle")
    vals = run.series.get(key)
    return float(np.nanmean(vals[near > 0])) if vals is not None and near is not None and (near > 0).any() else math.nan


def _c34(runs: list[Run], figdir: Path) -> Verdict | None:
    merge = find(runs, "ch3_sggp_merge", "no_com")
    multi, no = find(runs, "ch3_sggp_multi_com", "multi_com"), find(runs, "ch3_sggp_multi_com", "no_com")
    matched = find(runs, "ch3_sggp_multi_com", "no_com", _MATCHED_TAG)
    if merge is None:
        return None
    final = [g["final_size"] for g in merge.doc.get("groups", [])]
    sm = merge.summary
    parts = {"groups merge, whole network tracks target 1": final[:1] == [sum(final)] and sm["connectivity_final"] == 1.0
             and sm["com_error_final"] < 15.0}
    text = (f"after target 2 vanishes: final group sizes {final}, C = {sm['connectivity_final']:.2f}, "
            f"CoM error to target 1 {sm['com_error_final']:.1f} m")
    numbers = {"merge: final CoM error [m]": sm["com_error_final"]}
    figs = []
    if multi is not None and no is not None:
        wm = [_window(multi, f"com_error_g{g}") for g in (0, 1)]
        wn = [_window(no, f"com_error_g{g}") for g in (0, 1)]
        parts["Multi-CoM beats No-CoM"] = all(a < b for a, b in zip(wm, wn))
        text += (f"; 60 agents, group CoM errors near obstacles Multi-CoM {wm[0]:.1f} / {wm[1]:.1f} m vs No-CoM "
                 f"{wn[0]:.1f} / {wn[1]:.1f} m")
        numbers.update({"G1 error Multi-CoM": wm[0], "G2 Multi-CoM": wm[1], "G1 No-CoM": wn[0], "G2 No-CoM": wn[1]})
        curves = {"SGGP + Multi-CoM": multi, "SGGP + No-CoM": no}
        if matched is not None:
            wx = [_window(matched, f"com_error_g{g}") for g in (0, 1)]
            parts["Multi-CoM beats gain-matched No-CoM"] = all(a < b for a, b in zip(wm, wx))
            text += f"; gain-matched No-CoM (c1_mt = 6, c2_mt = 4 sqrt 3) {wx[0]:.1f} / {wx[1]:.1f} m"
            numbers.update({"G1 matched No-CoM": wx[0], "G2 matched No-CoM": wx[1]})
            curves["SGGP + No-CoM, gain-matched"] = matched
        figs.append(_plot_series(curves, "com_error_g0", figdir / "c3_4_multi_com_group1.png",
                                 "C3.4: group 1 CoM error", "error [m]"))
    return Verdict(text, all(parts.values()), figs, parts=parts, numbers=numbers)


_Q = ("sim.record_every=20",)
register(Claim("C3.1", "Minority of informed agents: Algorithm 3 keeps C(t) = 1, (3.1) breaks the network; the "
               "damping term removes (almost) the informed agents' overshoot.",
               (RunSpec("ch3_mia", "informed_baseline", quick_overrides=_Q), RunSpec("ch3_mia", "mia", quick_overrides=_Q),
                RunSpec("ch3_mia", "mia", ("control.K_dam=0",), _Q, tag="nodamp")), _c31,
               theirs="Algorithm 3: C(t) = 1 throughout; (3.1): C(t) < 1; overshoot (almost) gone with damping"))
register(Claim("C3.2", "Adaptive flocking shrinks through a gap narrower than the lattice and recovers; regular "
               "flocking (2.38) gets stuck or fragments. Baseline beside it: the regular law with the adaptive law's "
               "boosted tracking gain (c1_mt = 6).",
               (RunSpec("ch3_adaptive", "adaptive", quick_overrides=_Q), RunSpec("ch3_adaptive", "no_com", quick_overrides=_Q),
                RunSpec("ch3_adaptive", "no_com", _C32_MATCHED, _Q, tag=_MATCHED_TAG)), _c32,
               theirs="shrinks, passes, recovers; regular flocking stuck or fragmented (no numbers)"))
register(Claim("C3.3", "SGGP splits off exactly n/2 agents by message passing; both groups keep their lattice "
               "(t_F = 0), versus random selection that needs time to re-form (Table 3.1).",
               (RunSpec("ch3_sggp", "no_com", quick_overrides=_Q),
                RunSpec("ch3_sggp", "no_com", ("partition.method='rs'",), _Q, tag="rs"),
                RunSpec("ch3_sggp", "no_com", _C33_ITER840, _Q, tag="iter840")), _c33,
               theirs="Table 3.1, G1 / G2: SGGP D_tt 1185.6 / 13126, t_T 1.20 / 9.01 s, t_F 0 / 0; RS (mean of 50) "
                      "D_tt 1184.7 / 14194, t_T 1.00 / 11.77 s, t_F 8.35 / 11.13 s; sum of max(t_T, t_F) 10.2 vs 20.1 s"))
register(Claim("C3.4", "SGGP merge: when target 2 disappears its group rejoins group 1 and the whole network tracks "
               "target 1; SGGP + Multi-CoM tracks better than SGGP + No-CoM in the obstacle space (and than a "
               "gain-matched No-CoM, the fair baseline).",
               (RunSpec("ch3_sggp_merge", "no_com", quick_overrides=_Q),
                RunSpec("ch3_sggp_multi_com", "multi_com", quick_overrides=_Q),
                RunSpec("ch3_sggp_multi_com", "no_com", quick_overrides=_Q),
                RunSpec("ch3_sggp_multi_com", "no_com", _MATCHED, _Q, tag=_MATCHED_TAG)), _c34,
               theirs="merge, whole network tracks target 1; Multi-CoM better than No-CoM (Figures 3.21-3.22)"))


# --------------------------------------------------------------------------- Chapter 4

_C41_LAWS = ("no_com", "multi_com_shrink", "multi_com_cohesion")
_GATE = ("radio.gate='estimated'",)


def _c41(runs: list[Run], figdir: Path) -> Verdict | None:
    parts: dict[str, bool] = {}
    text, figs, numbers, covered = [], [], {}, False

    def part(name: str, ok: bool) -> None:
        parts[name] = parts.get(name, True) and bool(ok)

    for name in ("ch4_sine", "ch4_circle"):
        got = {law: find(runs, name, law) for law in _C41_LAWS}
        if any(r is None for r in got.values()):
            continue
        covered = True
        short = name.removeprefix("ch4_")
        s = {law: r.summary for law, r in got.items()}
        no, sh, co = (s[k] for k in _C41_LAWS)
        part("No-CoM loses connectivity (connected < 60%)", (no.get("connected_fraction") or 0) < 0.6)
        part("Shrink connects and stays connected", sh.get("connected_from_step") is not None)
        part("Shrink and Cohesion connected > 75%", (co.get("connected_fraction") or 0) > 0.75
             and (sh.get("connected_fraction") or 0) > 0.75)
        part("Shrink's network smaller", (sh.get("rms_radius_late") or 1e9) < (co.get("rms_radius_late") or 0))
        numbers.update({f"{short} connected No-CoM": no["connected_fraction"], f"{short} Shrink": sh["connected_fraction"],
                        f"{short} Cohesion": co["connected_fraction"]})
        line = (f"{name}: connected fraction No / Shrink / Cohesion {no['connected_fraction']:.2f} / "
                f"{sh['connected_fraction']:.2f} / {co['connected_fraction']:.2f}; first C = 1 at step "
                f"{no.get('first_connected_step')} / {sh.get('first_connected_step')} / {co.get('first_connected_step')}; "
                f"late RMS radius {no.get('rms_radius_late', math.nan):.1f} / {sh.get('rms_radius_late', math.nan):.1f} / "
                f"{co.get('rms_radius_late', math.nan):.1f} m; late CoM error {no.get('com_error_mean_late', math.nan):.1f} / "
                f"{sh.get('com_error_mean_late', math.nan):.1f} / {co.get('com_error_mean_late', math.nan):.1f} m")
        curves = {"No-CoM": got["no_com"], "Shrink (4.16)": got["multi_com_shrink"],
                  "Cohesion (4.18)": got["multi_com_cohesion"]}
        matched = find(runs, name, "no_com", _MATCHED_TAG)
        if matched is not None:
            mx = matched.summary
            part("Cohesion connected more than gain-matched No-CoM",
                 (co.get("connected_fraction") or 0) > (mx.get("connected_fraction") or 0))
            line += (f"; gain-matched No-CoM (c1_mt = 6, c2_mt = 4 sqrt 3): connected {mx['connected_fraction']:.2f}, "
                     f"late CoM error {mx.get('com_error_mean_late', math.nan):.1f} m")
            numbers[f"{short} matched No-CoM"] = mx["connected_fraction"]
            curves["No-CoM, gain-matched"] = matched
        gated = {law: find(runs, name, law, "estgate") for law in _C41_LAWS}
        if all(r is not None for r in gated.values()):
            g = {law: r.summary.get("connected_fraction") or 0.0 for law, r in gated.items()}
            part("No-CoM loses connectivity with the estimated-distance gate", g["no_com"] < 0.6)
            line += (f"; estimated-distance gate (radio.gate = 'estimated', Figure 4.1): connected No / Shrink / "
                     f"Cohesion {g['no_com']:.2f} / {g['multi_com_shrink']:.2f} / {g['multi_com_cohesion']:.2f}")
            numbers[f"{short} No-CoM, estimated gate"] = g["no_com"]
            curves["No-CoM, estimated-distance gate"] = gated["no_com"]
        text.append(line)
        figs.append(_plot_series(curves, "connectivity", figdir / f"c4_1_{name}_connectivity.png",
                                 f"C4.1 {name}: C(t) under N(0,1) noise", "C(t)", shade=None))
    if not covered:
        return None
    return Verdict("; ".join(text), all(parts.values()), figs,
                   "'connected after ~5-6 iterations' is not literal: from random placement the agents need "
                   "80-345 steps at dt = 0.002 to gather; 'more neighbours' holds on the estimated-position "
                   "graph only. Default radio: a neighbour needs true distance <= r (the link) and estimated distance "
                   "<= r; the dissertation gates on the estimated distance only (radio.gate = 'estimated')",
                   parts=parts, numbers=numbers)


_Q41 = ("sim.record_every=10",)
register(Claim("C4.1", "Under N(0,1) noise No-CoM loses connectivity; Multi-CoM-Cohesion (4.18) and Multi-CoM-Shrink "
               "(4.16) connect and stay connected, Shrink with a smaller network. Baselines beside it: a gain-matched "
               "No-CoM and the estimated-distance radio gate.",
               tuple(RunSpec(name, law, quick_overrides=_Q41) for name in ("ch4_sine", "ch4_circle") for law in _C41_LAWS)
               + tuple(RunSpec(name, "no_com", _MATCHED, _Q41, tag=_MATCHED_TAG) for name in ("ch4_sine", "ch4_circle"))
               + tuple(RunSpec(name, law, _GATE, _Q41, tag="estgate", full_only=True)
                       for name in ("ch4_sine", "ch4_circle") for law in _C41_LAWS), _c41,
               theirs="No-CoM C(t) < 1; Cohesion and Shrink connected after ~5-6 iterations, Shrink smaller "
                      "(Figures 4.2, 4.4)"))


# --------------------------------------------------------------------------- Chapter 5

_C5_METHODS = ("independent", "independent_maf", "cooperative_sum", "cooperative_literal")
_C5_SOFT_METHODS = ("independent", "independent_maf", "cooperative_sum")
"""Methods run on ch5_predator_soft, where disagreement can break the network (C5.1's connectivity)."""
_C5_EPISODES, _C5_SEEDS = 10, (1, 2, 3, 4, 5)


def _c5_runs(scenario: str = "ch5_predator", methods: tuple[str, ...] = _C5_METHODS) -> tuple[RunSpec, ...]:
    return tuple(RunSpec(scenario, "predator_avoidance", overrides=(f"learning.method={m!r}",), tag=m,
                         episodes=_C5_EPISODES, seeds=_C5_SEEDS, quick_episodes=3, quick_seeds=(1, 2),
                         quick_overrides=("sim.steps=3000",))
                 for m in methods)


def _learning(runs: list[Run], scenario: str = "ch5_predator", methods: tuple[str, ...] = _C5_METHODS
              ) -> dict[str, dict]:
    out = {}
    for m in methods:
        r = find(runs, scenario, "predator_avoidance", tag=m)
        if r is not None and r.doc.get("learning"):
            out[m] = r.doc["learning"]
    return out


def _late(per_seed: dict, key: str) -> list[float]:
    """Per seed, the mean of ``key`` over the second half of the episodes."""
    vals = []
    for s in per_seed.values():
        xs = s[key]
        vals.append(float(np.mean(xs[len(xs) // 2:])))
    return vals


def _plot_learning(got: dict[str, dict], key: str, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    for m, per_seed in got.items():
        arr = np.array([s[key] for s in per_seed.values()], dtype=float)
        ep = np.arange(arr.shape[1])
        mean = arr.mean(axis=0)
        ax.plot(ep, mean, marker="o", ms=3, label=f"{m} (mean of {arr.shape[0]} seeds)")
        ax.fill_between(ep, arr.min(axis=0), arr.max(axis=0), alpha=0.15)
    ax.set_xlabel("episode")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel(key)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _c51(runs: list[Run], figdir: Path) -> Verdict | None:
    got = _learning(runs)
    if "independent" not in got or "cooperative_sum" not in got:
        return None
    agree = {m: _late(s, "agreement") for m, s in got.items()}
    conn = {m: _late(s, "connectivity_final") for m, s in got.items()}
    group = {m: _late(s, "largest_group_final") for m, s in got.items() if all("largest_group_final" in x
                                                                               for x in s.values())}
    n = len(agree["cooperative_sum"])
    coop_ok = sum(a >= 0.9 for a in agree["cooperative_sum"])
    ind_ok = sum(a < 0.6 for a in agree["independent"])
    parts = [f"agreement over the second half of the episodes, per seed (mean): "
             + "; ".join(f"{m} {', '.join(f'{a:.2f}' for a in v)} ({np.mean(v):.2f})" for m, v in agree.items()),
             "final connectivity (mean over seeds): "
             + ", ".join(f"{m} {np.mean(v):.2f}" for m, v in conn.items()),
             "largest group at the end, share of the swarm (mean over seeds): "
             + ", ".join(f"{m} {np.mean(v):.2f}" for m, v in group.items()),
             f"cooperative_sum agrees (>= 0.9) in {coop_ok} of {n} seeds; independent stays below 0.6 in "
             f"{ind_ok} of {len(agree['independent'])}"]
    note = ("All gains, alpha, gamma, R2, speeds and the safe-place distance are ours (ch5_predator.toml). "
            "c1_alpha = 100: the network stays mostly connected even when agents disagree, so connectivity "
            "separates the methods less than agreement does; the connectivity part is judged on "
            "ch5_predator_soft (c1_alpha = 30, c1_mt = 5, prey capped at 25 m/s), where it can break.")
    soft = _learning(runs, "ch5_predator_soft", _C5_SOFT_METHODS)
    conn_ok = None
    if "independent" in soft and "cooperative_sum" in soft:
        s_conn = {m: _late(s, "connectivity_final") for m, s in soft.items()}
        s_group = {m: _late(s, "largest_group_final") for m, s in soft.items()}
        s_agree = {m: _late(s, "agreement") for m, s in soft.items()}
        better = sum(c > i for c, i in zip(s_group["cooperative_sum"], s_group["independent"]))
        conn_ok = np.mean(s_conn["cooperative_sum"]) > np.mean(s_conn["independent"])
        parts.append("ch5_predator_soft, second half of the episodes (mean over seeds): "
                     + "; ".join(f"{m} agreement {np.mean(s_agree[m]):.2f}, final C {np.mean(s_conn[m]):.2f}, "
                                 f"largest group {np.mean(s_group[m]):.2f}" for m in soft)
                     + f"; cooperative_sum keeps a larger group than independent in {better} of "
                       f"{len(s_group['cooperative_sum'])} seeds")
    if "independent_maf" in got:
        d = np.mean(agree["cooperative_sum"]) - np.mean(agree["independent_maf"])
        winner = "Q sharing (cooperative_sum)" if d > 0.05 else ("MAF alone (independent_maf)" if d < -0.05 else
                                                                "neither: a tie within 0.05")
        parts.append(f"ablation: independent_maf {np.mean(agree['independent_maf']):.2f} vs cooperative_sum "
                     f"{np.mean(agree['cooperative_sum']):.2f}, the better: {winner}")
        note += (" The fair baseline for the cooperative update is independent_maf (the same MAF, no Q sharing): "
                 "the claim credits (5.4) with agreement that the majority rounds produce.")
    figs = [_plot_learning(got, "agreement", figdir / "c5_1_agreement.png", "C5.1: agreement per episode"),
            _plot_learning(got, "connectivity_final", figdir / "c5_1_connectivity.png",
                           "C5.1: final connectivity per episode")]
    if soft:
        figs.append(_plot_learning(soft, "largest_group_final", figdir / "c5_1_soft_largest_group.png",
                                   "C5.1, ch5_predator_soft: largest group at the end (share of the swarm)"))
    holds = coop_ok == n and ind_ok == len(agree["independent"]) and conn_ok is not False
    verdict_parts: dict[str, object] = {"cooperative_sum agrees (>= 0.9)": (coop_ok, n),
                                        "independent does not agree (< 0.6)": (ind_ok, len(agree["independent"]))}
    if conn_ok is not None:
        verdict_parts["cooperative keeps more connectivity (soft lattice)"] = bool(conn_ok)
    if "independent_maf" in got:
        verdict_parts["Q sharing beats the MAF-only ablation (independent_maf) by > 0.05"] = bool(d > 0.05)
    return Verdict("; ".join(parts), bool(holds), figs, note, parts=verdict_parts,
                   numbers={f"agreement {m}": [float(a) for a in v] for m, v in agree.items()})


def _c52(runs: list[Run], figdir: Path) -> Verdict | None:
    got = _learning(runs)
    if "cooperative_sum" not in got or "independent" not in got:
        return None
    parts, numbers = [], {}
    for m, per_seed in got.items():
        first = np.mean([s["dq_mean"][0] for s in per_seed.values()])
        last = np.mean([s["dq_mean"][-1] for s in per_seed.values()])
        reward = max(max(s["reward_final"]) for s in per_seed.values())
        qmax = max(max(s["q_abs_max"]) for s in per_seed.values())
        div = sum(bool(s["q_diverged"]) for s in per_seed.values())
        numbers[f"|dQ| last / first {m}"] = [s["dq_mean"][-1] / s["dq_mean"][0] for s in per_seed.values()
                                              if s["dq_mean"][0]]
        parts.append(f"{m}: mean |dQ| first -> last episode {first:.3g} -> {last:.3g}, max R {reward:.0f}, "
                     f"max |Q| {qmax:.3g}" + (f", diverged in {div} of {len(per_seed)} seeds" if div else ""))
    # Per seed: does each method's mean |dQ| fall below 0.1 x its first episode's?
    falls = {m: [s["dq_mean"][-1] < 0.1 * s["dq_mean"][0] for s in per_seed.values()] for m, per_seed in got.items()}
    # The claim is the contrast: one part, per seed (a plateau of every method is no contrast).
    contrast = [c and not i for c, i in zip(falls["cooperative_sum"], falls["independent"])]
    holds = all(contrast)
    verdict_parts = {"cooperative_sum Delta Q to zero (< 0.1 x the first episode's), independent's not":
                     (sum(contrast), len(contrast))}
    figs = [_plot_learning(got, "dq_mean", figdir / "c5_2_dq.png", "C5.2: mean |Delta Q| per update, per episode"),
            _plot_learning(got, "reward_final", figdir / "c5_2_reward.png", "C5.2: global reward R at the end")]
    return Verdict("; ".join(parts), bool(holds), figs,
                   "With a constant alpha the mean |Delta Q| plateaus instead of going to zero, for every method; "
                   "the literal write-back of (5.4) grows without bound (Theorem 4's proof drops the write-back "
                   "and uses an all-to-all sum). The dissertation's R = 62 is what a complete 15-agent hexagonal "
                   "lattice gives (interior agents 6 neighbours, border agents fewer).", parts=verdict_parts,
                   numbers=numbers)


register(Claim("C5.1", "Cooperative Q-learning (5.4) + majority action following agrees on one safe place by episode "
               "~3 and keeps connectivity and topology afterwards; independent Q-learning (5.3) does not agree even "
               "after 100 episodes.", _c5_runs() + _c5_runs("ch5_predator_soft", _C5_SOFT_METHODS), _c51,
               theirs="cooperative agrees on one safe place by episode ~3; independent does not after 100 episodes",
               per_seed=False))
register(Claim("C5.2", "Mean Delta-Q goes to zero for cooperative learning, not for independent; the global reward reaches "
               "a stable maximum for cooperative only.", _c5_runs(), _c52,
               theirs="mean Delta Q -> 0 and a stable maximum of R (cooperative only)", per_seed=False))


# Chapter 6 (world/report/ch6.py registers C6.1-C6.4)
from world.report import ch6 as claims_ch6  # noqa: E402,F401
