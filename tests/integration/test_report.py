"""`swarm report --reproduce --quick` (what CI runs): report.md with every covered claim and its PNGs."""

import re

import pytest

from world.claims import run_specs
from world.cli import main

# C3.1 does not fully reproduce: Algorithm 3 keeps the network connected where (3.1) breaks it,
# but the damping term leaves 0.46 x the initial distance of overshoot (0.52 without it).
# C5.2 does not reproduce: with a constant learning rate the mean |Delta Q| plateaus for every method.
EXPECTED = {"C2.1": "yes", "C2.2": "yes", "C2.3": "yes", "C3.1": "no", "C3.2": "yes", "C3.3": "yes", "C3.4": "yes",
            "C4.1": "yes", "C5.2": "no"}
REPORTED = ("C5.1",)  # its verdict depends on the seeds; the quick variant runs 2 seeds x 3 episodes


@pytest.mark.timeout(900)  # ~4 min alone; the suite's 300 s hang guard is too tight on a busy 2-core machine
def test_reproduce_quick_reports_every_covered_claim(tmp_path):
    assert main(["report", "--reproduce", "--quick", "--quiet", "--out", str(tmp_path)]) == 0
    report = (tmp_path / "report.md").read_text()
    assert "Quick variant" in report
    for claim, verdict in EXPECTED.items():
        row = re.search(rf"^\| {re.escape(claim)} \| (.+) \| (yes|no) \|$", report, re.M)
        assert row, claim
        assert row.group(2) == verdict, (claim, row.group(1))
    for claim in REPORTED:
        assert re.search(rf"^\| {re.escape(claim)} \| .+ seeds.+ \| (yes|no) \|$", report, re.M), claim
    pngs = re.findall(r"!\[[^]]*\]\(([^)]+\.png)\)", report)
    assert len(pngs) >= 6
    for p in pngs:
        assert (tmp_path / p).stat().st_size > 5000, p
    assert len(list((tmp_path / "runs").glob("*/recording.rrd"))) == len([s for s in run_specs() if not s.episodes and not s.full_only])
    assert len(list((tmp_path / "runs").glob("ch5_predator-*/seed-*/episodes.csv"))) == 4 * 2  # methods x seeds
    assert len(list((tmp_path / "runs").glob("ch5_predator_soft-*/seed-*/episodes.csv"))) == 3 * 2


def test_report_from_existing_folders_rebuilds_without_running(tmp_path):
    runs = tmp_path / "r"
    assert main(["run", "ch2_single_sensor", "--quiet", "--no-plots", "--out", str(runs / "ss")]) == 0
    assert main(["report", str(runs), "--out", str(tmp_path / "rep")]) == 0
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "| C2.1 |" in report and "| C2.2 |" not in report
