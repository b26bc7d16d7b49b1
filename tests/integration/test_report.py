"""`swarm report --reproduce --quick` (what CI runs): report.md and report.html with every covered
claim, its verdict (holds / partly / does not hold) and its figures."""

import base64
import re

import pytest

from world.report.registry import CLAIMS, run_specs
from world.cli.swarm import main

# The quick variant runs one seed per scenario: these are that seed's verdicts (the full report runs 5).
# C2.1 partly: small for good only from iteration 41, not ~33 (the speed cap), literal and exact command alike.
# C2.2 / C3.4 partly: Multi-CoM does not beat the gain-matched No-CoM (its edge is extra gain); Single-CoM does.
# C3.1 partly: Algorithm 3 keeps C = 1 where (3.1) breaks it, but the damping term leaves 0.46 x overshoot.
# C5.2 does not hold: with a constant learning rate the mean |Delta Q| plateaus for every method.
# C2.3 and C3.3 hold at that seed, but "holds" needs >= 3 seeds: "not enough seeds (1 of 1)".
EXPECTED = {"C2.1": "partly", "C2.2": "partly", "C2.3": "not enough seeds (1 of 1)", "C3.1": "partly",
            "C3.3": "not enough seeds (1 of 1)", "C3.4": "partly", "C5.2": "does not hold"}
STATUS = r"(holds|partly|does not hold|not enough seeds \(\d+ of \d+\))"
ROW = (r"^\| {id} \| (?P<theirs>.+?) \| (?P<ours>.+?) \| (?P<status>holds|partly|does not hold|not enough seeds "
       r"\(\d+ of \d+\)) \| (?P<reason>.+) \|$")


@pytest.mark.timeout(900)  # ~5 min alone; the suite's 300 s hang guard is too tight on a busy 2-core machine
def test_reproduce_quick_reports_every_covered_claim(tmp_path):
    assert main(["report", "--reproduce", "--quick", "--quiet", "--out", str(tmp_path)]) == 0
    report = (tmp_path / "report.md").read_text()
    assert "Quick variant" in report and "1 seed per run where the full report runs 10" in report
    rows = {}
    as_written = [cid for cid in CLAIMS if not CLAIMS[cid].variant_of]
    for cid in as_written:
        m = re.search(ROW.format(id=re.escape(cid)), report, re.M)
        assert m, cid
        rows[cid] = m
        assert m["theirs"] != "-", cid  # the dissertation's figure beside ours
    for cid, status in EXPECTED.items():
        assert rows[cid]["status"] == status, (cid, rows[cid]["reason"])
    # per-seed claims say over which seeds; the baselines are named in the reasons
    assert "holds in" in rows["C3.1"]["reason"] and "(3)" in rows["C3.1"]["reason"]
    assert "Multi: smaller error than gain-matched No-CoM 0 of 1" in rows["C2.2"]["reason"]
    assert "gain-matched" in rows["C4.1"]["reason"] or "gain-matched" in report.split("## C4.1")[1]
    assert "independent_maf" in rows["C5.1"]["reason"]
    # the claim as the brief states it is quoted, with the command that re-makes each run
    sec = report.split("## C2.2")[1].split("## C2.3")[0]
    assert "**Claim (as stated).** 120 agents, random in [0,90]^2" in sec
    assert "swarm run ch2_sine --set \"control.law='no_com'\" --set control.c1_mt=6.0" in sec
    pngs = re.findall(r"!\[[^]]*\]\(([^)]+\.png)\)", report)
    assert len(pngs) >= 6
    for p in pngs:
        assert (tmp_path / p).stat().st_size > 5000, p
    html = (tmp_path / "report.html").read_text()
    # self-contained: no external resource (outside the inline images: base64 can spell "http" by chance)
    assert "http" not in re.sub(r'src="data:image/png;base64,[^"]+"', "", html).replace("http-equiv", "")
    imgs = re.findall(r'src="data:image/png;base64,([^"]+)"', html)
    assert len(imgs) == len(pngs) and all(base64.b64decode(i)[:4] == b"\x89PNG" for i in imgs)
    for cid in CLAIMS:  # the claims as written from the verdict table, the variants from theirs
        assert f'<a href="#{cid}">' in html and f'<section id="{cid}">' in html
    assert len(list((tmp_path / "runs").glob("*/recording.rrd"))) == len([s for s in run_specs() if not s.episodes and not s.full_only])
    assert len(list((tmp_path / "runs").glob("ch5_predator-*/seed-*/episodes.csv"))) == (4 + 2) * 2  # methods x seeds
    # every corrected variant has its row beside its claim as written, and its own section
    variants = report.split("## Corrected variants beside the method as written")[1].split("\n## ")[0]
    for cid, c in CLAIMS.items():
        if c.variant_of:
            assert f"| {c.variant_of} |" in variants and f"`{c.variant}`" in variants, cid
            assert f"## {cid}\n" in report and f'<section id="{cid}">' in html
    assert len(list((tmp_path / "runs").glob("ch5_predator_soft-*/seed-*/episodes.csv"))) == 3 * 2
    # rebuilding the report from the folder gives the same verdicts, and the README table from it
    readme = tmp_path / "README.md"
    readme.write_text("x\n<!-- claims-table:start -->\n<!-- claims-table:end -->\n")
    assert main(["report", str(tmp_path / "runs"), "--out", str(tmp_path / "again"), "--readme-table", str(readme)]) == 0
    again = (tmp_path / "again" / "report.md").read_text()
    for cid, m in rows.items():
        assert re.search(ROW.format(id=re.escape(cid)), again, re.M)["status"] == m["status"], cid
    assert readme.read_text().count("\n| C") == len(CLAIMS)
    assert "by `swarm report` from the quick report (`--reproduce --quick`" in readme.read_text()  # says which


def test_report_from_existing_folders_rebuilds_without_running(tmp_path):
    runs = tmp_path / "r"
    assert main(["run", "ch2_single_sensor", "--quiet", "--no-plots", "--out", str(runs / "ss")]) == 0
    assert main(["report", str(runs), "--out", str(tmp_path / "rep")]) == 0
    report = (tmp_path / "rep" / "report.md").read_text()
    assert re.search(ROW.format(id=r"C2\.1"), report, re.M)["status"] == "partly"
    assert "| C2.2 |" not in report
