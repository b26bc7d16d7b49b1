"""`swarm report`: verdicts over many seeds, figures, report.md and a self-contained report.html.

``build_report(dirs, out)`` loads every run folder (metrics.json, timeseries.csv) found in or
under ``dirs``, ties each run to the claims' RunSpecs by its provenance hash (world/report/claims.py
``match_runs``: a run whose scenario differs from the claim's is refused and listed), runs each
claim's check once per seed and writes, for every claim the runs cover: the claim as the brief
states it (world/report/text.py), the dissertation's figure beside ours (mean and spread over the
seeds), the verdict -- holds / partly / does not hold -- with a one-line reason made from the
numbers ("holds in k of n seeds", the parts and baselines that fail), the figures and the command
that re-makes each run.
``reproduce(out)`` (world/report/reproduce.py) first runs every RunSpec the claims need on the batch
engine, at ``seeds`` seeds each (the scenario's own seed first), here or on a Dask cluster.
"""

from __future__ import annotations

import base64
import html
import math
import re
import platform
import shlex
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from world.report.claims import (
    FULL_SEEDS, MIN_SEEDS, QUICK_SEEDS, Claim, Run, RunSpec, Verdict, load_run, match_runs, seed_rule, spec_seeds,
)
from world.report.registry import CLAIMS, run_specs
from world.report.text import CLAIM_TEXT, notes_for
from world.scenario import ScenarioError

__all__ = ["build_report", "find_runs", "evaluate", "Outcome", "readme_table", "update_readme"]

STATUS = ("holds", "partly", "does not hold", "not enough seeds")
_COLOUR = {"holds": "#1a7f37", "partly": "#b35900", "does not hold": "#cf222e", "not enough seeds": "#6e7781"}


def _colour(status: str) -> str:
    return next(c for name, c in _COLOUR.items() if status.startswith(name))
_README_START, _README_END = "<!-- claims-table:start -->", "<!-- claims-table:end -->"


def find_runs(dirs: list[Path]) -> list[Run]:
    """Every folder holding a metrics.json, in or below ``dirs`` (sorted, so 'last' is stable).
    The per-seed folders inside a learning run (whose metrics.json holds ``learning``) are part of
    that run, not runs of their own."""
    found: list[Path] = []
    for d in dirs:
        d = Path(d)
        if (d / "metrics.json").exists():
            found.append(d)
        elif d.is_dir():
            found.extend(sorted(p.parent for p in d.rglob("metrics.json")))
    runs = []
    for p in dict.fromkeys(found):
        try:
            runs.append(load_run(p))
        except (OSError, ValueError) as exc:
            print(f"swarm report: skipping {p}: {exc}", file=sys.stderr)
    learning = {r.path.resolve() for r in runs if r.doc.get("learning")}
    return [r for r in runs if r.path.resolve().parent not in learning]


def _command(spec: RunSpec, quick: bool, seed: int | None) -> str:
    """The `swarm run` (or `swarm learn`) command that re-makes one run of ``spec``."""
    over = [f"control.law={spec.law!r}", *spec.overrides, *(spec.quick_overrides if quick else ())]
    if spec.episodes:
        words = ["swarm", "learn", spec.scenario, "--episodes", str((spec.quick_episodes or spec.episodes) if quick
                                                                    else spec.episodes)]
        over = over[1:]  # swarm learn runs predator_avoidance
    else:
        words = ["swarm", "run", spec.scenario]
    words += [w for o in over for w in ("--set", o)]
    if seed is not None:
        words += ["--seed", str(seed)]
    return " ".join(_quote(w) for w in words)


def _quote(word: str) -> str:
    """Shell quoting that keeps --set control.law='no_com' readable: "control.law='no_com'"."""
    if re.fullmatch(r"[\w@%+=:,./-]+", word):
        return word
    if not any(c in word for c in '"$`\\!'):
        return f'"{word}"'
    return shlex.quote(word)


def _rel(p: Path, base: Path) -> str:
    try:
        return str(p.resolve().relative_to(base.resolve()))
    except ValueError:
        return str(p)


# --------------------------------------------------------------------------- verdicts over seeds

@dataclass
class Outcome:
    """A claim's verdict over the seeds the runs cover."""

    claim: Claim
    per_seed: list[tuple[str | int | None, Verdict]]
    runs: list[Run] = field(default_factory=list)

    @property
    def first(self) -> Verdict:
        return self.per_seed[0][1]

    @property
    def seeds(self) -> list[str]:
        """The seed of each deployment ("5/6": the claim's scenarios ran at different seeds)."""
        if self.claim.per_seed:
            return [s for s, _ in self.per_seed if s is not None]
        return sorted({int(s) for r in self.runs for s in (r.doc.get("seeds") or [r.seed]) if s is not None})

    @property
    def k(self) -> int:
        return sum(bool(v.holds) for _, v in self.per_seed)

    @property
    def n(self) -> int:
        return len(self.per_seed)

    def parts(self) -> dict[str, tuple[int, int]]:
        """Each part's (k, n) summed over the seeds."""
        out: dict[str, list[int]] = {}
        for _, v in self.per_seed:
            for name, val in v.parts.items():
                k, n = (int(bool(val)), 1) if isinstance(val, (bool, np.bool_)) else val
                acc = out.setdefault(name, [0, 0])
                acc[0] += k
                acc[1] += n
        return {name: (k, n) for name, (k, n) in out.items()}

    @property
    def judged(self) -> str:
        """holds / partly / does not hold from the parts and seeds, before the seed rule."""
        judged = {p: kn for p, kn in self.parts().items() if not p.startswith("ours:")}
        if self.k == self.n and all(k == n for k, n in judged.values()):
            return "holds"
        if self.k == 0 and not any(k for k, _ in judged.values()):
            return "does not hold"
        return "partly"

    @property
    def seeds_judged(self) -> tuple[int, int] | None:
        """(k, n): seeds where the claim holds and seeds judged; None for a claim without random state."""
        if not any(s.seeded for s in self.claim.runs):
            return None
        if self.claim.per_seed:
            return self.k, self.n
        n = len(self.seeds)
        return (n if self.judged == "holds" else 0), n

    @property
    def status(self) -> str:
        """The verdict: "holds" needs >= MIN_SEEDS seeds, else "not enough seeds (k of n)" (seed_rule)."""
        kn = self.seeds_judged
        return self.judged if kn is None else seed_rule(self.judged, *kn)

    def numbers(self) -> dict[str, tuple[float, float, float, int]]:
        """Headline number -> (mean, min, max, seeds) over the seeds."""
        vals: dict[str, list[float]] = {}
        for _, v in self.per_seed:
            for key, x in v.numbers.items():
                for y in (x if isinstance(x, (list, tuple)) else [x]):  # a list: one value per seed
                    if y is not None and math.isfinite(y):
                        vals.setdefault(key, []).append(float(y))
        return {k: (float(np.mean(xs)), min(xs), max(xs), len(xs)) for k, xs in vals.items()}

    def ours(self) -> str:
        nums = self.numbers()
        if not nums:
            return self.first.figure
        return "; ".join(f"{k} {_g(m)}" + (f" ({_g(lo)}-{_g(hi)})" if n > 1 and hi > lo else "")
                         for k, (m, lo, hi, n) in nums.items())

    def reason(self) -> str:
        """One line from the numbers: in how many seeds, which parts (and baselines) fail or hold."""
        parts = self.parts()
        if self.claim.per_seed and not any(s.seeded for s in self.claim.runs):
            head = "one run (no random state: every seed gives the same run)"
        elif self.claim.per_seed:
            head = (f"holds in {self.k} of {self.n} seed{'s' if self.n != 1 else ''} "
                    f"({', '.join(str(s) for s in self.seeds) or 'the scenario seed'})")
        else:
            head = (f"over seeds {', '.join(str(s) for s in self.seeds)}" if self.seeds else "")
        bad = [f"{p} {k} of {n}" for p, (k, n) in parts.items() if k < n and not p.startswith("ours:")]
        good = [p for p, (k, n) in parts.items() if k == n and not p.startswith("ours:")]
        ours = [f"{p[5:].strip()} {k} of {n}" for p, (k, n) in parts.items() if p.startswith("ours:")]
        bits = [head] if head else []
        if bad:
            bits.append("fails: " + ", ".join(bad))
        if good and bad:
            bits.append("holds: " + ", ".join(good))
        elif good:
            bits.append("every part holds (" + ", ".join(good) + ")")
        if ours:
            bits.append("ours: " + ", ".join(ours))
        return "; ".join(bits)


def _g(x: float) -> str:
    return f"{x:.3g}" if abs(x) < 1e4 else f"{x:,.0f}"


def evaluate(claim: Claim, runs: list[Run], figdir: Path) -> Outcome | None:
    """``claim.check`` once per seed (figures for the first seed only) over the runs tied to the
    claim's RunSpecs; None when they do not cover the claim."""
    keys = {s.key for s in claim.runs}
    mine = [r for r in runs if r.keys & keys]
    if not mine:
        return None
    if not claim.per_seed:
        v = claim.check(mine, figdir)
        return Outcome(claim, [(None, v)], mine) if v is not None else None
    # The k-th deployment of a claim runs each of its scenarios at that scenario's k-th seed (its
    # own seed first, then 1, 2, ...: spec_seeds), so runs are grouped by rank, not by seed value
    # (C3.4's two scenarios have own seeds 5 and 6). A spec without random state joins every group.
    own = {s.key: (s.resolve().seed, s.seeded) for s in claim.runs}
    groups: dict[int, list[Run]] = {}
    shared: list[Run] = []
    for r in mine:
        key = next(k for k in (s.key for s in claim.runs) if k in r.keys)
        seed0, seeded = own[key]
        if not seeded:
            shared.append(r)
        else:
            groups.setdefault(_seed_rank(r.seed, seed0), []).append(r)
    if not groups:
        groups = {0: []}
    done: list[tuple[str | None, Verdict]] = []
    with tempfile.TemporaryDirectory() as scratch:
        for rank in sorted(groups):
            sub = shared + groups[rank]
            v = claim.check(sub, figdir if not done else Path(scratch))
            if v is not None:
                v.figures = v.figures if not done else []
                label = "/".join(dict.fromkeys(str(r.seed) for r in groups[rank])) or None
                done.append((label, v))
    return Outcome(claim, done, mine) if done else None


def _seed_rank(seed: int | None, own: int | None) -> int:
    """Position of ``seed`` in spec_seeds' order: the scenario's own seed, then 1, 2, ... (skipping it)."""
    if seed is None or seed == own:
        return 0
    if own is not None and 0 < seed < own or own is None:
        return seed
    return seed - 1 if seed > (own or 0) else -1 - abs(seed)


# --------------------------------------------------------------------------- report.md, report.html

def _check_dirs(dirs: list[Path]) -> None:

    for d in dirs:
        d = Path(d)
        if not d.exists():
            raise ScenarioError(f"swarm report: {d}: no such folder")
        if not (d / "metrics.json").exists() and not any(d.rglob("metrics.json")):
            raise ScenarioError(f"swarm report: {d}: no run folder (metrics.json) in it")


def build_report(dirs: list[Path], out: Path, quick: bool = False, wall_s: float | None = None,
                 readme: Path | None = None) -> Path:
    """report.md and report.html in ``out`` from the runs in ``dirs``; with ``readme``, also rewrite
    the claims table of that README (between its claims-table markers)."""
    _check_dirs(dirs)
    out.mkdir(parents=True, exist_ok=True)
    figdir = out / "figures"
    runs = find_runs(dirs)
    match_runs(runs, run_specs())
    quick = quick or any(r.variant == "quick" for r in runs)
    outcomes = [o for c in CLAIMS.values() if (o := evaluate(c, runs, figdir)) is not None]
    n_seeds = max((o.n for o in outcomes if o.claim.per_seed), default=0)
    head = _header(runs, quick, wall_s, n_seeds)
    md = _markdown(head, outcomes, runs, out, quick)
    path = out / "report.md"
    path.write_text(md)
    (out / "report.html").write_text(_html(head, outcomes, runs, out, quick))
    if readme is not None:  # only when asked: a README table from ad-hoc runs says nothing
        table = readme_table(outcomes, runs, quick, n_seeds)
        (out / "readme_table.md").write_text(table)
        update_readme(readme, table)
    return path


def _header(runs: list[Run], quick: bool, wall_s: float | None, n_seeds: int) -> list[str]:
    lines = []
    if quick:
        lines.append(f"**Quick variant** (`swarm report --reproduce --quick`): runs shrunk for CI and "
                     f"{n_seeds or QUICK_SEEDS} seed{'s' if (n_seeds or QUICK_SEEDS) != 1 else ''} per run where the "
                     f"full report runs {FULL_SEEDS}; numbers differ from the full runs and a verdict over one seed "
                     f"says nothing about the others.")
    elif n_seeds and n_seeds < FULL_SEEDS:
        lines.append(f"**Fewer seeds than the full report**: {n_seeds} per run (the full report runs {FULL_SEEDS}).")
    took = sum(float(r.doc.get("wall_s") or 0.0) for r in runs)
    lines.append(f"Generated {time.strftime('%Y-%m-%d %H:%M:%S')} on {platform.node() or 'host'} "
                 f"(Python {platform.python_version()}) from {len(runs)} run folder(s)"
                 + (f", made and judged in {wall_s:.0f} s" if wall_s is not None else "")
                 + f"; the runs' own wall times sum to {took:.0f} s.")
    lines.append("Verdicts: **holds** (every part, every seed), **partly** (some parts or some seeds), "
                 "**does not hold** (no part in any seed). A comparison names its baseline; \"gain-matched "
                 "No-CoM\" has the same total tracking gain as the CoM law beside it (c1_mt = 6, c2_mt = 4 sqrt(3)).")
    return lines


VARIANT_HEAD = ("claim", "as written", "corrected", "baseline", "verdicts", "reason")


def variant_rows(outcomes: list[Outcome]) -> list[tuple[str, ...]]:
    """One row per corrected variant, beside its claim as written: (claim, as written, corrected,
    baseline, verdicts, reason)."""
    by_id = {o.claim.id: o for o in outcomes}
    rows = []
    for o in outcomes:
        c = o.claim
        if not c.variant_of:
            continue
        base = by_id.get(c.variant_of)
        rows.append((c.variant_of, f"{base.ours()}" if base else "not in these runs", f"`{c.variant}`: {o.ours()}",
                     c.baseline or "-", f"as written: {base.status if base else '-'}; corrected: {o.status}",
                     f"{c.why} Corrected: {o.reason()}"))
    return rows


def _variants_md(outcomes: list[Outcome]) -> list[str]:
    rows = variant_rows(outcomes)
    if not rows:
        return []
    return ["## Corrected variants beside the method as written", "",
            "Where the cause of a shortfall is understood, a variant under its own name repairs it; the method as "
            "written is unchanged and keeps its own row above (docs/claims.md, \"Corrected variants\", says why).", "",
            "| " + " | ".join(VARIANT_HEAD) + " |", "|" + "---|" * len(VARIANT_HEAD),
            *["| " + " | ".join(_cell(x) for x in r) + " |" for r in rows], ""]


def _cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def _spec_lines(o: Outcome, quick: bool) -> list[str]:
    """The command that re-makes each run of the first deployment (each scenario at its own seed),
    for the runs the report was given only (a claim judged on part of its runs lists that part)."""
    present = {k for r in o.runs for k in r.keys}
    return [_command(spec, quick, spec_seeds(spec, 1)[0]) for spec in o.claim.runs
            if spec.key in present and not (quick and spec.full_only)]


def unused_reason(r: Run, outcomes_ids: set[str]) -> str:
    """Why no claim of the report uses run ``r`` (refused, another scenario or law, a lone `swarm
    learn` history, or a claim that needs runs not given), or "" when some claim uses it."""
    if r.refused:
        return f"refused: {r.refused}"
    used = sorted({c.id for c in CLAIMS.values() if {s.key for s in c.runs} & r.keys and c.id in outcomes_ids})
    if used:
        return ""
    if r.doc.get("method") and not r.doc.get("learning"):
        return ("not used: a `swarm learn` history of one seed; Chapter 5's claims judge the learning runs of "
                "`swarm report --reproduce` (every seed of a method in one folder, metrics.json with 'learning')")
    if not r.keys:
        return (f"not used: no claim runs {r.scenario or 'this scenario'} under {r.law or 'this law'}"
                if r.scenario else "not used: metrics.json names no scenario")
    waiting = sorted({c.id for c in CLAIMS.values() if {s.key for s in c.runs} & r.keys})
    return (f"not used: {', '.join(waiting)} needs runs not given here (`swarm report --reproduce` makes them "
            "all; each claim's section lists the command for each)")


def _markdown(head: list[str], outcomes: list[Outcome], runs: list[Run], out: Path, quick: bool) -> str:
    lines = ["# swarmsense: reproduction report", ""]
    for h in head:
        lines += [h, ""]
    lines += ["| claim | dissertation | ours | verdict | reason |", "|---|---|---|---|---|"]
    for o in outcomes:
        if not o.claim.variant_of:
            lines.append(f"| {o.claim.id} | {_cell(o.claim.theirs or '-')} | {_cell(o.ours())} | {o.status} "
                         f"| {_cell(o.reason())} |")
    if not outcomes:
        lines.append("| - | - | the given folders cover no claim of docs/claims.md | - | - |")
    lines.append("")
    lines += _variants_md(outcomes)
    for o in outcomes:
        c = o.claim
        lines += [f"## {c.id}", "", f"**Claim (as stated).** {CLAIM_TEXT.get(c.quoted, c.text)}", "",
                  *([f"**Corrected variant** `{c.variant}` of {c.variant_of}: {c.why}", ""] if c.variant_of else []),
                  *[f"> *The brief's note.* {n}\n" for n in notes_for(c.quoted)],
                  f"**Checked here.** {o.claim.text}", "",
                  f"**Dissertation.** {o.claim.theirs or '-'}", "",
                  f"**Verdict: {o.status}.** {o.reason()}", ""]
        if o.claim.per_seed and o.n > 1:
            lines += ["| seed | holds | ours |", "|---|---|---|"]
            lines += [f"| {s} | {'yes' if v.holds else 'no'} | {_cell(v.figure)} |" for s, v in o.per_seed]
            lines.append("")
        else:
            lines += [f"**Ours.** {o.first.figure}", ""]
        if o.first.note:
            lines += [f"*Note.* {o.first.note}", ""]
        lines += [f"![{o.claim.id}]({_rel(f, out)})" for f in o.first.figures] + [""]
        lines += ["Re-make (first seed; `--seed S` for the others, `swarm report --reproduce` for all):", "", "```",
                  *_spec_lines(o, quick), "```", ""]
    lines += _runs_table(runs, out, outcomes)
    lines += _run_figures_md(shown_runs(runs, outcomes), out)
    return "\n".join(lines) + "\n"


def _runs_table(runs: list[Run], out: Path, outcomes: list[Outcome]) -> list[str]:
    lines = ["## Runs", "", "| folder | scenario | law | seed | agents | steps | wall [s] | config hash | overrides | used |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    judged = {o.claim.id for o in outcomes}
    for r in runs:
        prov = r.doc.get("provenance", {})
        ov = prov.get("overrides", r.doc.get("reproduce", {}).get("overrides"))
        used = unused_reason(r, judged) or ", ".join(
            sorted({c.id for c in CLAIMS.values() if {s.key for s in c.runs} & r.keys and c.id in judged}))
        law = r.law or (f"predator_avoidance ({r.doc['method']})" if r.doc.get("method") else "-")
        steps = r.doc.get("steps", r.doc.get("steps_per_episode"))
        lines.append(f"| {_rel(r.path, out)} | {r.scenario} | {law} | {r.seed} | {r.doc.get('agents')} "
                     f"| {steps if steps is not None else '-'} | {r.doc.get('wall_s', '-')} "
                     f"| {prov.get('config_hash', '-')} | {_cell(' '.join(ov)) if ov else '-'} | {_cell(used)} |")
    refused = [r for r in runs if r.refused]
    if refused:
        lines += ["", f"**{len(refused)} run(s) refused**: a claim is judged only on runs of its own scenario "
                      "(the provenance config hash must match)."]
    return lines


def run_figures(r: Run) -> list[Path]:
    """The plots a run folder holds (`swarm run` and `swarm learn` write them in plots/)."""
    return sorted((r.path / "plots").glob("*.png")) if (r.path / "plots").is_dir() else []


def shown_runs(runs: list[Run], outcomes: list[Outcome]) -> list[Run]:
    """The runs whose own plots the report shows, so that no report is without figures: every run
    no judged claim used (ad-hoc runs), and for a claim judged without figures of its own, its runs
    at its first seed (the others' plots would only repeat them)."""
    drew = {o.claim.id for o in outcomes if o.first.figures}
    keys = {k for c in CLAIMS.values() if c.id in drew for k in (s.key for s in c.runs)}
    first: set[int] = set()
    for o in outcomes:
        if o.claim.id not in drew:
            seeds = [r.seed for r in o.runs if r.seed is not None]
            first |= {id(r) for r in o.runs if not seeds or r.seed == min(seeds)}
    used = {id(r) for o in outcomes for r in o.runs}
    return [r for r in runs if not (r.keys & keys) and run_figures(r) and (id(r) not in used or id(r) in first)]


def _run_figures_md(runs: list[Run], out: Path) -> list[str]:
    lines = []
    for r in runs:
        figs = run_figures(r)
        if figs:
            lines += [f"### {_rel(r.path, out)}", "", *[f"![{f.stem}]({_rel(f, out)})" for f in figs], ""]
    return (["", "## Each run's own figures", ""] + lines) if lines else []


def _run_figures_html(runs: list[Run], out: Path) -> str:
    """Every run's own plots inline (ad-hoc runs too: a claim's figures need all of its runs)."""
    e = html.escape
    parts = [f"<details><summary>{e(_rel(r.path, out))} ({len(figs)} figure{'s' if len(figs) != 1 else ''})</summary>"
             + "".join(_img(f) for f in figs) + "</details>" for r in runs if (figs := run_figures(r))]
    return ("<h2>Each run's own figures</h2>" + "".join(parts)) if parts else ""


def _img(p: Path) -> str:
    data = base64.b64encode(p.read_bytes()).decode()
    return f'<img alt="{html.escape(p.name)}" src="data:image/png;base64,{data}">'


def _html(head: list[str], outcomes: list[Outcome], runs: list[Run], out: Path, quick: bool) -> str:
    """One file, figures inline (base64), no external resources."""
    e = html.escape

    def md_inline(s: str) -> str:  # the header's **bold** and `code`
        import re

        s = e(s)
        s = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", s)
        return re.sub(r"`(.+?)`", r"<code>\1</code>", s)

    rows = []
    for o in outcomes:
        if o.claim.variant_of:
            continue
        c = _colour(o.status)
        rows.append(f'<tr><td><a href="#{e(o.claim.id)}">{e(o.claim.id)}</a></td><td>{e(o.claim.theirs or "-")}</td>'
                    f'<td>{e(o.ours())}</td><td class="v" style="background:{c}">{e(o.status)}</td>'
                    f'<td>{e(o.reason())}</td></tr>')
    secs = []
    for o in outcomes:
        c = _colour(o.status)
        per = ""
        if o.claim.per_seed and o.n > 1:
            per = ("<table><tr><th>seed</th><th>holds</th><th>ours</th></tr>"
                   + "".join(f"<tr><td>{s}</td><td>{'yes' if v.holds else 'no'}</td><td>{e(v.figure)}</td></tr>"
                             for s, v in o.per_seed) + "</table>")
        else:
            per = f"<p><b>Ours.</b> {e(o.first.figure)}</p>"
        cl = o.claim
        secs.append(
            f'<section id="{e(cl.id)}"><h2>{e(cl.id)} <span class="v" style="background:{c}">'
            f'{e(o.status)}</span></h2>'
            f'<blockquote>{e(CLAIM_TEXT.get(cl.quoted, cl.text))}</blockquote>'
            + (f"<p><b>Corrected variant</b> <code>{e(cl.variant)}</code> of {e(cl.variant_of)}: {e(cl.why)}</p>"
               if cl.variant_of else "")
            + "".join(f'<blockquote class="n"><i>The brief\'s note.</i> {e(n)}</blockquote>' for n in notes_for(cl.quoted))
            + f'<p><b>Checked here.</b> {e(o.claim.text)}</p><p><b>Dissertation.</b> {e(o.claim.theirs or "-")}</p>'
            f'<p><b>Verdict: {e(o.status)}.</b> {e(o.reason())}</p>{per}'
            + (f"<p><i>Note.</i> {e(o.first.note)}</p>" if o.first.note else "")
            + "".join(_img(f) for f in o.first.figures if f.exists())
            + "<p>Re-make (first seed):</p><pre>" + e("\n".join(_spec_lines(o, quick))) + "</pre>"
            + '<p><a href="#top">back to the table</a></p></section>')
    runs_md = _runs_table(runs, out, outcomes)
    run_rows = "".join("<tr>" + "".join(f"<td>{e(c.strip().replace(chr(92) + '|', '|'))}</td>"
                                          for c in line.strip("|").split(" | ")) + "</tr>"
                       for line in runs_md[4:] if line.startswith("|"))
    style = ("body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em;line-height:1.4}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #ccc;padding:4px 6px;"
             "vertical-align:top;font-size:13px}.v{color:#fff;font-weight:bold;padding:2px 6px;white-space:nowrap}"
             "img{max-width:100%;display:block;margin:.5em 0}blockquote{border-left:4px solid #888;margin:0;"
             "padding-left:1em;color:#333}pre{background:#f4f4f4;padding:.5em;overflow-x:auto}")
    return ("<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>swarmsense: reproduction report</title>"
            f"<style>{style}</style></head><body><h1 id=\"top\">swarmsense: reproduction report</h1>"
            + "".join(f"<p>{md_inline(h)}</p>" for h in head)
            + "<table><tr><th>claim</th><th>dissertation</th><th>ours</th><th>verdict</th><th>reason</th></tr>"
            + "".join(rows) + "</table>" + _variants_html(outcomes) + "".join(secs)
            + "<h2>Runs</h2><table><tr><th>folder</th><th>scenario</th><th>law</th><th>seed</th><th>agents</th>"
              "<th>steps</th><th>wall [s]</th><th>config hash</th><th>overrides</th><th>used</th></tr>"
            + run_rows + "</table>" + _run_figures_html(shown_runs(runs, outcomes), out)
            + "</body></html>\n")


def _variants_html(outcomes: list[Outcome]) -> str:
    rows = variant_rows(outcomes)
    if not rows:
        return ""
    e = html.escape
    return ("<h2>Corrected variants beside the method as written</h2><table><tr>"
            + "".join(f"<th>{e(h)}</th>" for h in VARIANT_HEAD) + "</tr>"
            + "".join("<tr>" + "".join(f'<td><a href="#{e(cid)}">{e(x)}</a></td>' if k == 2 else f"<td>{e(x)}</td>"
                                       for k, x in enumerate(r)) + "</tr>"
                      for cid, r in zip([o.claim.id for o in outcomes if o.claim.variant_of], rows)) + "</table>")


def readme_table(outcomes: list[Outcome], runs: list[Run] | None = None, quick: bool = False,
                 n_seeds: int = 0) -> str:
    """The README's claims table, made from the report (``swarm report ... --readme-table README.md``),
    under one line saying which report it is (full or quick, seeds, commit, date)."""
    lines = []
    if runs is not None:
        commits = sorted({str(c) for r in runs if (c := (r.doc.get("provenance") or {}).get("commit"))})
        lines += [f"_Generated {time.strftime('%Y-%m-%d')} by `swarm report` from "
                  + ("the quick report (`--reproduce --quick`, shrunk runs" if quick else "the full report (`--reproduce`")
                  + f", up to {n_seeds} seed{'s' if n_seeds != 1 else ''} per claim) of {len(runs)} runs"
                  + (f" at commit {', '.join(c[:12] + ('+dirty' if c.endswith('+dirty') else '') for c in commits)}"
                     if commits else "") + "._", ""]
    lines += ["| claim | dissertation | ours | verdict | reason |", "|---|---|---|---|---|"]
    lines += [f"| {o.claim.id} | {_cell(o.claim.theirs or '-')} | {_cell(o.ours())} | {o.status} | {_cell(o.reason())} |"
              for o in outcomes if not o.claim.variant_of]
    rows = variant_rows(outcomes)
    if rows:
        lines += ["", "| " + " | ".join(VARIANT_HEAD) + " |", "|" + "---|" * len(VARIANT_HEAD),
                  *["| " + " | ".join(_cell(x) for x in r) + " |" for r in rows]]
    return "\n".join(lines) + "\n"


def update_readme(readme: Path, table: str) -> None:
    """Replace the text between the README's claims-table markers with ``table``."""

    if not readme.is_file():
        raise ScenarioError(f"--readme-table: {readme}: no such file")
    text = readme.read_text()
    if _README_START not in text or _README_END not in text:
        raise ScenarioError(f"--readme-table: {readme} has no {_README_START} ... {_README_END} markers")
    a, rest = text.split(_README_START, 1)
    _, b = rest.split(_README_END, 1)
    readme.write_text(f"{a}{_README_START}\n{table}{_README_END}{b}")
