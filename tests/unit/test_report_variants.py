"""The report's seed rule ("holds" needs >= 3 seeds), its corrected-variant rows beside the claims
as written, and its usability on ad-hoc runs (figures, re-make commands, unused runs' reasons,
readme_table.md only when asked)."""

from __future__ import annotations

import json

from world.cli.swarm import main
from world.report.build import Outcome, unused_reason, variant_rows
from world.report.claims import MIN_SEEDS, Claim, Run, RunSpec, Verdict, seed_rule
from world.report.registry import CLAIMS


def _claim(cid="CX.1", **kw) -> Claim:
    return Claim(cid, "text", (RunSpec("ch2_sine", "no_com"),), lambda runs, figdir: None, theirs="t", **kw)


def test_seed_rule():
    assert MIN_SEEDS == 3
    assert seed_rule("holds", 2, 2) == "not enough seeds (2 of 2)"
    assert seed_rule("holds", 3, 3) == "holds"
    assert seed_rule("partly", 1, 2) == "partly" and seed_rule("does not hold", 0, 1) == "does not hold"
    good = Verdict("a", True, parts={"p": True})
    for n, want in ((1, "not enough seeds (1 of 1)"), (2, "not enough seeds (2 of 2)"), (3, "holds"), (10, "holds")):
        assert Outcome(_claim(), [(s, good) for s in range(n)]).status == want
    # a check covering every seed itself counts the seeds its runs ran at
    runs = [Run(__import__("pathlib").Path("x"), {"seeds": [1, 2]}, {})]
    assert Outcome(_claim(per_seed=False), [(None, good)], runs).status == "not enough seeds (2 of 2)"
    runs[0].doc["seeds"] = [1, 2, 3, 4]
    assert Outcome(_claim(per_seed=False), [(None, good)], runs).status == "holds"
    # a claim without random state (one run whatever the seed) is exempt
    fixed = Claim("CX.2", "t", (RunSpec("ch2_single_sensor", "potential_field", seeded=False),), lambda r, f: None)
    assert Outcome(fixed, [(None, good)]).status == "holds"


def test_variant_rows_sit_beside_the_claim_as_written():
    base = Outcome(_claim(), [(s, Verdict("x", False, parts={"p": False}, numbers={"err": 4.0})) for s in range(3)])
    fix = Outcome(_claim("CX.1-fix", variant_of="CX.1", variant="control.fix=true", baseline="the old law",
                         why="the cause, measured."),
                  [(s, Verdict("y", True, parts={"p": True}, numbers={"err": 1.0})) for s in range(3)])
    (row,) = variant_rows([base, fix])
    assert row == ("CX.1", "err 4", "`control.fix=true`: err 1", "the old law",
                   "as written: does not hold; corrected: holds",
                   "the cause, measured. Corrected: holds in 3 of 3 seeds (0, 1, 2); every part holds (p)")


def test_every_registered_variant_names_its_claim_and_has_its_own_runs():
    variants = [c for c in CLAIMS.values() if c.variant_of]
    assert {c.variant_of for c in variants} >= {"C3.3", "C5.2", "C6.4"}
    for c in variants:
        mine = {s.key for s in c.runs}
        theirs = {s.key for s in CLAIMS[c.variant_of].runs}
        assert mine - theirs, c.id    # something it runs differs from the method as written


def test_report_on_ad_hoc_runs_shows_their_figures_lists_what_exists_and_says_why_a_run_is_unused(tmp_path):
    runs = tmp_path / "runs"
    assert main(["run", "ch2_single_sensor", "--quiet", "--out", str(runs / "ss")]) == 0        # C2.1's first run
    assert main(["run", "ch2_free_space", "--set", "swarm.n=5", "--set", "sim.steps=100", "--quiet",
                 "--out", str(runs / "small")]) == 0                                             # refused
    assert main(["learn", "ch5_predator", "--episodes", "1", "--quiet", "--no-plots", "--set", "sim.steps=200",
                 "--set", "swarm.n=6", "--out", str(runs / "learn")]) == 0                       # a lone history
    out = tmp_path / "rep"
    assert main(["report", str(runs), "--out", str(out)]) == 0
    md, html = (out / "report.md").read_text(), (out / "report.html").read_text()
    assert not (out / "readme_table.md").exists()            # only with --readme-table
    sec = md.split("## C2.1")[1].split("## ")[0]
    remake = sec.split("```")[1]
    assert "ch2_single_sensor" in remake
    assert remake.count("swarm run") == 1                    # only the run that exists (not C2.1's 'exact' one)
    rows = {line.split(" | ")[0].strip("| "): line for line in md.splitlines() if line.startswith("| ")}
    learn_row = next(v for k, v in rows.items() if k.endswith("learn"))
    assert "predator_avoidance (cooperative_sum)" in learn_row and "| 200 |" in learn_row
    assert "a `swarm learn` history of one seed" in learn_row
    assert "refused: its scenario differs" in next(v for k, v in rows.items() if k.endswith("small"))
    # the refused run's own figures are inline in report.html (and linked from report.md)
    assert "Each run's own figures" in html and html.count('src="data:image/png;base64,') >= 3
    assert "runs/small/plots/" in md or "small/plots/" in md
    assert main(["report", str(runs), "--out", str(out), "--readme-table", str(tmp_path / "R.md")]) == 2
    (tmp_path / "R.md").write_text("<!-- claims-table:start -->\n<!-- claims-table:end -->\n")
    assert main(["report", str(runs), "--out", str(out), "--readme-table", str(tmp_path / "R.md")]) == 0
    assert (out / "readme_table.md").exists()
    meta = json.loads((runs / "learn" / "metrics.json").read_text())
    assert unused_reason(Run(runs / "learn", meta, {}), set()).startswith("not used: a `swarm learn` history")


def test_claims_option_is_checked_before_any_run(capsys):
    assert main(["report", "--reproduce", "--claims", "C9.9", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown claim C9.9" in err[0]
    assert main(["report", "some-dir", "--claims", "C5.2"]) == 2
