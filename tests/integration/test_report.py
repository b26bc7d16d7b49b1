"""`swarm report --reproduce --quick` (what CI runs): report.md with every covered claim and its PNGs."""

import re
import time

from world.cli import main


def test_reproduce_quick_reports_every_chapter_2_claim(tmp_path):
    t0 = time.perf_counter()
    assert main(["report", "--reproduce", "--quick", "--quiet", "--out", str(tmp_path)]) == 0
    wall = time.perf_counter() - t0
    report = (tmp_path / "report.md").read_text()
    assert "Quick variant" in report
    for claim in ("C2.1", "C2.2", "C2.3"):
        row = re.search(rf"^\| {re.escape(claim)} \| (.+) \| (yes|no) \|$", report, re.M)
        assert row, claim
        assert row.group(2) == "yes", (claim, row.group(1))
    pngs = re.findall(r"!\[[^]]*\]\(([^)]+\.png)\)", report)
    assert len(pngs) >= 6
    for p in pngs:
        assert (tmp_path / p).stat().st_size > 5000, p
    assert len(list((tmp_path / "runs").glob("*/recording.rrd"))) == 8
    assert wall < 120, wall


def test_report_from_existing_folders_rebuilds_without_running(tmp_path):
    runs = tmp_path / "r"
    assert main(["run", "ch2_single_sensor", "--quiet", "--no-plots", "--out", str(runs / "ss")]) == 0
    assert main(["report", str(runs), "--out", str(tmp_path / "rep")]) == 0
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "| C2.1 |" in report and "| C2.2 |" not in report
