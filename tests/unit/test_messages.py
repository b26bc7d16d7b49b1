"""What a new user reads: counts, durations, file lists, key names and the README's lists (issue 14)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from world.cli.swarm import main
from world.scenario import ScenarioError, load_scenario, scenario_names
from world.words import packing, plural, seconds

ROOT = Path(__file__).resolve().parents[2]
TINY = ["--set", "swarm.n=6", "--set", "sim.steps=20", "--set", "sim.record_every=10"]


def test_agents_per_process_are_counted_as_they_are_packed():
    assert packing([list(range(20))]) == "20 agents in 1 process (20 node actors)"  # n = 20, 30 per process
    assert packing([[k] for k in range(30)]) == "30 agents in 30 processes (one node actor each)"
    assert packing([list(range(30)), list(range(30, 50))]) == "50 agents in 2 processes (30 and 20 node actors)"
    assert packing([[0, 1], [2, 3]]) == "4 agents in 2 processes (2 node actors each)"
    assert packing([[0]]) == "1 agent in 1 process (1 node actor)"
    assert plural(2, "process") == "2 processes" and plural(1, "process") == "1 process"


def test_durations_keep_their_fraction():
    assert seconds(0.5) == "0.5 s"
    assert seconds(30) == "30 s" and seconds(12.34) == "12.3 s"


def test_results_line_names_only_what_was_written(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "ch2_free_space", "--quiet", "--no-plots", "--out", str(out), *TINY]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line == f"results in {out}/ (metrics.json, timeseries.csv, trajectory.npz, recording.rrd)"
    assert main(["run", "ch2_free_space", "--quiet", "--out", str(out), *TINY]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].endswith("recording.rrd, plots/)")


def test_demo_takes_quiet_and_no_plots(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--engine", "batch", "--quiet", "--no-plots", "--out", str(out), *TINY]) == 0
    cap = capsys.readouterr()
    assert "step/s" not in cap.err and "%|" not in cap.err  # no progress bar
    assert not (out / "plots").exists() and "plots" not in cap.out
    assert (out / "metrics.json").exists()


@pytest.mark.parametrize("argv, line", [
    (["sweep", "ch4_sine", "--grid", "noise.sigmaa=0,1"],
     "swarm: error: --grid noise.sigmaa: unknown key; did you mean noise.sigma? (the sweep aliases are noise.sigma "
     "and noise.bound)"),
    (["sweep", "ch4_sine", "--grid", "radio.losss=0,0.1"], "swarm: error: radio.losss: unknown key; did you mean radio.loss?"),
    (["run", "ch2_sine", "--set", "noise.sigmaa=1"],
     "swarm: error: noise.sigmaa: unknown key (noise.sigma and noise.bound are aliases of `swarm sweep --grid` only; "
     "in a scenario set the sensing.noise_* keys)"),
    (["run", "ch2_sine", "--set", "control.c1_alfa=3"], "swarm: error: control.c1_alfa: unknown key; did you mean control.c1_alpha?"),
    (["run", "ch2_sine", "--set", "targets.0.kindd=3"], "swarm: error: targets[0].kindd: unknown key; did you mean targets[0].kind?"),
    (["run", "ch2_sine", "--set", "foo.bar=3"], "swarm: error: foo.bar: unknown key (foo is not a key here)"),
])
def test_a_misspelt_key_is_named_as_typed_with_the_closest_known_key(argv, line, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path / "x"), "--quiet"]) == 2
    cap = capsys.readouterr()
    assert cap.err.strip() == line and cap.out == ""


def test_unknown_key_in_a_scenario_file_is_named_too(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('name = "s"\n[sim]\nsteps = 10\ndtt_s = 0.01\n')
    with pytest.raises(ScenarioError, match=r"^sim\.dtt_s: unknown key; did you mean sim\.dt_s\?$"):
        load_scenario(str(f))


def test_readme_usage_names_every_verb_and_the_table_every_bundled_scenario(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    verbs = re.search(r"\{([a-z,-]+)\}", capsys.readouterr().out).group(1).split(",")
    readme = (ROOT / "README.md").read_text()
    usage = readme.split("## Usage", 1)[1].split("```", 2)[1]
    missing = [v for v in verbs if not re.search(rf"^swarm {v}\b", usage, re.M)]
    assert not missing, f"README usage block lacks {missing}"
    table = readme.split("## Scenarios", 1)[1]
    rows = " ".join(line for line in table.splitlines() if line.startswith("| `"))
    assert [s for s in scenario_names() if f"`{s}`" not in rows] == []


def test_readme_error_examples_are_what_swarm_prints(capsys, tmp_path):
    """The README's error examples (the known-laws list among them) are the CLI's own output:
    a law added to the registry and not to the README fails here."""
    readme = (ROOT / "README.md").read_text()
    block = readme.split("Errors: a scenario that cannot be used", 1)[1].split("```", 2)[1]
    examples = re.findall(r"^\$ swarm (.+)\n(swarm: error: .+)$", block, re.M)
    assert len(examples) >= 2
    for command, line in examples:
        assert main([*command.split(), "--out", str(tmp_path / "x"), "--quiet"]) == 2
        assert capsys.readouterr().err.strip() == line


def test_docs_scenarios_law_row_names_every_registered_law():
    from agent.laws import LAW_NAMES

    text = (ROOT / "docs" / "scenarios.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| `law` |"))
    assert [n for n in LAW_NAMES if f"`{n}`" not in row] == []


def test_readme_and_deployment_docs_name_every_bridge_and_never_say_there_is_none():
    from bridges.cli import KINDS

    kinds = [*KINDS, "mocap"]
    for doc in ("README.md", "docs/deployment.md", "docs/robots.md"):
        text = (ROOT / doc).read_text()
        assert [k for k in kinds if f"swarm-bridge {k}" not in text and f"`{k}`" not in text] == [], doc
        for stale in ("not written yet", "`bridges/` is empty", "until hardware bridges exist"):
            assert stale not in text, (doc, stale)


def test_gitignore_keeps_generated_folders_out():
    ignored = (ROOT / ".gitignore").read_text().split()
    # anchored at the root: world/runs/ and world/report/ are source folders
    assert {"/runs/", "/report/", ".venv/"} <= set(ignored)


def test_sweep_heatmap_colours_a_tiny_spread_from_zero_and_says_so():
    import matplotlib.pyplot as plt

    from world.runs.sweep import SweepSpec, heatmap_figure, heatmap_scale

    lo, hi, note = heatmap_scale("com_error_mean", np.array([[175.5, 175.7]]))
    assert (lo, hi) == (0.0, 175.7) and note == "all cells within 0.2 m (0.11 %)"
    assert heatmap_scale("com_error_mean", np.array([[10.0, 40.0]])) == (None, None, "")  # a real spread: stretched
    assert heatmap_scale("connected_fraction", np.array([[0.5, 0.51]]))[:2] == (0.0, 1.0)
    spec = SweepSpec("ch4_sine", (("radio.loss", ("0", "0.1")),), ("no_com",))
    rows = [{"radio.loss": v, "law": "no_com", "com_error_mean": e, "connected_fraction": c}
            for v, e, c in (("0", 175.53, 1.0), ("0", 0, 0), ("0.1", 175.71, 0.9))][::2]
    fig = heatmap_figure(spec, rows, "no_com")
    ax = fig.axes[1]  # com_error_mean
    assert ax.get_title() == "mean CoM error [m]\nall cells within 0.18 m (0.1 %)"
    texts = sorted(t.get_text() for t in ax.texts)
    assert texts == ["175.53", "175.71"]  # enough digits to tell the cells apart
    assert ax.images[0].norm.vmin == 0.0
    plt.close(fig)


def test_the_run_line_names_each_scenarios_headline_numbers_with_units_as_docs_metrics_md_gives_them():
    from world.runs.output import HEADLINE_UNITS, headline_line

    text = (ROOT / "docs" / "metrics.md").read_text()
    for key, unit in HEADLINE_UNITS.items():
        row = next(ln for ln in text.splitlines() if re.match(rf"^\| (`[a-z_<>]+`, )*`{key}`", ln))
        assert row.split("|")[2].strip() == (unit or "–"), (key, row)
    demo = {"scenario": "demo", "engine": "processes", "law": "multi_com",
            "summary": {"com_error_final": 5.1, "past_gap_final": 30, "com_error_obstacle_mean": 22.5,
                        "past_gap_obstacle_mean": 15.3, "connectivity_min": 0.69, "collisions": 0, "com_error_mean": 20.0}}
    assert headline_line(demo) == ("demo [processes, multi_com]: com_error_final 5.1 m, past_gap_final 30 agents, "
                                   "com_error_obstacle_mean 22.5 m, past_gap_obstacle_mean 15.3 agents, "
                                   "connectivity_min 0.69, collisions 0 pairs")
    mapping = {"scenario": "ch6_mapping", "engine": "batch", "law": "mapping_multi_com",
               "summary": {"map_rmse": 0.0607, "map_rmse_centralized": 0.0421, "cells_unobserved": 3,
                           "confidence_min": 40.9, "connectivity_min": 1.0, "collisions": 0,
                           "com_error_obstacle_mean": None}}
    assert headline_line(mapping) == ("ch6_mapping [batch, mapping_multi_com]: map_rmse 0.0607 (units of F), "
                                      "map_rmse_centralized 0.0421 (units of F), cells_unobserved 3 cells, "
                                      "confidence_min 40.9, connectivity_min 1, collisions 0 pairs")


def test_the_run_line_comes_before_the_viewer_lingers(tmp_path, capsys, monkeypatch):
    import world.runs.single as single

    seen = []
    monkeypatch.setattr(single, "linger", lambda dash, s: seen.append(capsys.readouterr().out))
    assert main(["run", "demo", "--set", "swarm.n=4", "--set", "sim.steps=20", "--out", str(tmp_path / "r"),
                 "--quiet", "--no-plots"]) == 0
    assert len(seen) == 1 and seen[0].startswith("demo [batch, multi_com]: com_error_final ")
    assert "results in" in seen[0]


def test_swarm_world_progress_is_20_lines_whatever_the_length(capsys):
    from world.cli.swarm_world import TickLines

    lines = TickLines()
    for k in range(1, 4001):
        lines(k, 4000)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 20 and err[0] == "swarm-world: tick 200/4000 (5 %)" and err[-1] == "swarm-world: tick 4000/4000 (100 %)"
    short = TickLines()
    for k in range(1, 8):
        short(k, 7)
    assert len(capsys.readouterr().err.splitlines()) == 7  # every tick of a 7-tick run, no more
