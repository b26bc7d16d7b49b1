"""`swarm bench`'s framework (bench/suite.py): parts, ratios across parts, goals, table, plot.

No timing here: the figures are made up; what is tested is what the suite does with them.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import pytest

from bench import suite
from bench.suite import Row


def test_every_bench_module_with_rows_is_a_part_in_order():
    names = [name for name, _ in suite.parts()]
    assert names[0] == "batch"  # ORDER 10
    assert {"runtime.processes", "runtime.apps", "runtime.startup", "runtime.mocap", "runtime.mavlink", "routers", "routers.hop"} <= set(names)
    assert "reference" not in names and "mocap" not in names  # helpers without rows()


def test_ratios_follow_reference_keys_across_parts_and_goals_are_checked():
    rows = [Row("processes/multi_com/n=20/per=1", "processes N=20", 40.0, "ticks/s",
                reference_key="floor/n=20/per=1", goal=">= 0.8"),
            Row("floor/n=20/per=1", "floor N=20", 60.0, "ticks/s"),
            Row("batch/x", "batch", 3.0, "agent-steps/s", reference=2.0, goal=">= 1.0"),
            Row("absolute", "absolute", 9e5, "agent-steps/s", goal=">= 1000000"),
            Row("startup", "start-up", 12.0, "s", goal="<= 20"),
            Row("missing", "no floor yet", 10.0, "ticks/s", reference_key="floor/n=999/per=1", goal=">= 0.8"),
            Row("none", "not measured", None, "Hz", reference=240.0)]
    suite.resolve(rows)
    by = {r.key: r for r in rows}
    assert by["processes/multi_com/n=20/per=1"].ratio == pytest.approx(0.667, abs=1e-3)
    assert by["processes/multi_com/n=20/per=1"].met is False
    assert by["processes/multi_com/n=20/per=1"].reference_name == "floor N=20"
    assert (by["batch/x"].ratio, by["batch/x"].met) == (1.5, True)
    assert (by["absolute"].ratio, by["absolute"].met) == (None, False)
    assert by["startup"].met is True
    assert (by["missing"].ratio, by["missing"].met) == (None, None)
    assert by["none"].ratio is None


def _fake_part(rows, boom=False):
    def run(quick, log):
        if boom:
            raise RuntimeError("no router")
        return rows
    return run


def test_a_failing_part_is_reported_and_the_others_kept(monkeypatch):
    good = _fake_part([Row("a/n=10", "a", 5.0, "ticks/s", reference=10.0, n=10, series="a", ticks_per_s=5.0)])
    monkeypatch.setattr(suite, "parts", lambda: [("good", good), ("bad", _fake_part([], boom=True))])
    doc = suite.run_suite(quick=True, log=lambda _m: None)
    assert doc["errors"] == {"bad": "RuntimeError: no router"}
    assert [r["key"] for r in doc["rows"]] == ["a/n=10"] and doc["rows"][0]["ratio"] == 0.5
    with pytest.raises(ValueError, match="no bench part nope"):
        suite.run_suite(only=["nope"], log=lambda _m: None)
    monkeypatch.setattr(suite, "parts", lambda: [("x.one", good), ("x.two", _fake_part([], boom=True))])
    assert suite.run_suite(only=["x.one"], log=lambda _m: None)["errors"] == {}
    assert suite.run_suite(only=["x"], log=lambda _m: None)["errors"] == {"x.two": "RuntimeError: no router"}


def test_duplicate_row_keys_are_refused(monkeypatch):
    part = _fake_part([Row("k", "x", 1.0, "s"), Row("k", "y", 2.0, "s")])
    monkeypatch.setattr(suite, "parts", lambda: [("p", part)])
    with pytest.raises(ValueError, match="'k' used twice"):
        suite.run_suite(log=lambda _m: None)


def test_main_writes_json_table_and_a_log_log_plot(monkeypatch, tmp_path, capsys):
    rows = [Row(f"batch/n={n}", f"batch N={n}", 1e6, "agent-steps/s", reference=8e5, goal=">= 1.0", n=n,
                series="batch", ticks_per_s=2e6 / n**0.9) for n in (120, 1000, 10000)]
    monkeypatch.setattr(suite, "parts", lambda: [("batch", _fake_part(rows))])
    out = tmp_path / "b.json"
    assert suite.main(quick=True, out=out) == 0
    doc = json.loads(out.read_text())
    assert [r["ratio"] for r in doc["rows"]] == [1.25, 1.25, 1.25]
    table = out.with_suffix(".md").read_text()
    assert "| batch N=1000 | 1,000,000 agent-steps/s | 800,000 | 1.25 | >= 1.0 met |" in table
    assert table in capsys.readouterr().out
    png = out.with_suffix(".png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert asdict(rows[0])["series"] == "batch"


def test_the_benchmarks_page_names_every_part():
    from pathlib import Path

    page = (Path(__file__).resolve().parents[2] / "docs" / "benchmarks.md").read_text()
    table = [ln.split("|")[1] for ln in page.splitlines() if ln.startswith("| `")]
    missing = [name for name, _ in suite.parts() if not any(f"`{name}`" in cell for cell in table)]
    assert not missing, f"docs/benchmarks.md's parts table does not name {missing}"
