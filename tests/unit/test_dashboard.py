"""The Rerun dashboard as an observer: recording.rrd of a tiny batch run loads back."""

import subprocess

import numpy as np
import pytest

from world.sim.record import Frame
from world.engines.batch import run_batch
from world.report.registry import CLAIMS, run_specs
from world.cli.swarm import main
from world.viz.dashboard import DashboardLogger, blueprint, open_dashboard
from world.scenario import load_scenario, scenario_names
from world.viz.viewer import rerun_cli

TINY = ["swarm.n=12", "sim.steps=60", "sim.record_every=10"]


def _rrd_entities(path) -> str:
    out = subprocess.run([*rerun_cli(), "rrd", "print", str(path)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_recording_of_a_tiny_batch_run_verifies_and_holds_the_swarm(tmp_path):
    sc = load_scenario("ch2_sine", TINY)
    rrd = tmp_path / "recording.rrd"
    dash = open_dashboard(sc, rrd)
    run_batch(sc, observers=[dash])
    dash.close()
    assert dash.logger.frames == 7  # steps 0, 10, ..., 50 and the final one
    assert dash.live is None  # no viewer: the file stream only
    check = subprocess.run([*rerun_cli(), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=60)
    assert check.returncode == 0, check.stdout + check.stderr
    text = _rrd_entities(rrd)
    for entity in ("swarm/agents", "swarm/links", "swarm/obstacles", "swarm/targets/0", "swarm/targets/0/trail",
                   "metrics/com_error", "metrics/connectivity", "metrics/velocity_mismatch"):
        assert entity in text, entity


def test_swarm_run_always_saves_recording_rrd_and_never_waits_without_a_terminal(tmp_path):
    out = tmp_path / "run"
    assert main(["run", "ch2_free_space", "--quiet", "--no-plots", "--out", str(out), *sum((["--set", s] for s in TINY), [])]) == 0
    assert (out / "recording.rrd").stat().st_size > 1000
    assert (out / "metrics.json").exists()


@pytest.mark.parametrize("dim", [2, 3])
def test_logger_handles_groups_informed_and_both_dimensions(tmp_path, dim):
    import rerun as rr

    import msgspec

    sc = load_scenario("ch2_sine", ["swarm.n=5"])
    if dim == 3:  # the logger only reads dim, obstacles and k d: no need for a valid 3-D scenario
        sc = msgspec.structs.replace(sc, sim=msgspec.structs.replace(sc.sim, dim=3),
                                     obstacles=[msgspec.structs.replace(o, center_m=[*o.center_m, 0.0]) for o in sc.obstacles])
    rec = rr.RecordingStream("test")
    rec.set_sinks(rr.FileSink(str(tmp_path / "x.rrd")), default_blueprint=blueprint(sc))
    log = DashboardLogger(sc, rec)
    log.log_static()
    q = np.random.default_rng(0).uniform(0, 10, (5, dim))
    log.log_frame(Frame(0, 0.0, q, np.zeros_like(q), [(np.ones(dim), np.zeros(dim))], {"step": 0, "t": 0.0, "com_error": float("nan"),
                                                             "connectivity": 1.0}, groups=np.array([0, 0, 1, 1, 2])))
    rec.flush()
    rec.disconnect()
    assert log.frames == 1


def test_every_claim_names_bundled_scenarios_and_is_silent_without_runs(tmp_path):
    names = set(scenario_names())
    assert {"C2.1", "C2.2", "C2.3"} <= set(CLAIMS)
    for spec in run_specs():
        assert spec.scenario in names
    for claim in CLAIMS.values():
        assert claim.runs
        assert claim.check([], tmp_path) is None


def test_served_viewer_binds_loopback_and_leaves_no_process_behind():
    import os

    from world.viz.viewer import serve_viewer

    v = serve_viewer()
    pid = v.proc.pid
    assert v.web_url.startswith("http://127.0.0.1:") and v.bind == "127.0.0.1"
    v.close()
    group = [p for p in os.listdir("/proc") if p.isdigit() and _pgid(int(p)) == pid]
    assert group == [], group


def _pgid(pid: int) -> int | None:
    import os

    try:
        return os.getpgid(pid)
    except OSError:
        return None


def test_learning_runs_show_the_safe_places_and_colour_agents_by_their_choice(tmp_path):
    """Chapter 5: the frames carry each agent's law report; the logger draws the safe places most
    agents know and colours every agent by the safe place it chose."""
    import agent.laws as registry

    name, over = registry.get_law("predator_avoidance").example
    sc = load_scenario(name, list(over))
    rrd = tmp_path / "recording.rrd"
    dash = open_dashboard(sc, rrd)
    seen = []
    res = run_batch(sc, observers=[dash, seen.append])
    dash.close()
    last = seen[-1].law
    assert last is not None and len(last) == sc.swarm.n
    actions = res.rows.memory["predator_avoidance"].action
    assert [int(r["action"]) for r in last] == actions.tolist()
    assert "swarm/safe_places" in _rrd_entities(rrd)


def test_mapping_runs_show_the_built_map_and_its_confidence_under_the_agents(tmp_path):
    """Chapter 6 (batch engine): frames carry the law's per-cell layers; the logger draws them
    as images placed over the field's grid."""
    import agent.laws as registry

    name, over = registry.get_law("mapping_multi_com").example
    sc = load_scenario(name, list(over))
    rrd = tmp_path / "recording.rrd"
    dash = open_dashboard(sc, rrd)
    seen = []
    run_batch(sc, observers=[dash, seen.append])
    dash.close()
    layers = seen[-1].layers
    assert set(layers) == {"map", "confidence"} and len(layers["map"]) == sc.field.n_cells
    assert np.isfinite(layers["map"]).sum() > 0
    text = _rrd_entities(rrd)
    assert "swarm/map/map" in text and "swarm/map/confidence" in text


def test_other_metrics_charts_never_put_two_units_on_one_axis():
    from world.viz.dashboard import MAIN_SERIES, metric_unit, other_metric_charts

    cols = ["step", "t", "com_error", "connectivity", "velocity_mismatch", "min_distance", "min_obstacle_clearance",
            "deviation_energy", "near_obstacle", "past_gap", "target_past_gap", "neighbours_mean", "rms_radius",
            "com_error_g1", "size_g1", "d_alpha_mean", "agreement"]
    charts = other_metric_charts(cols)
    shown = [c for _, cs in charts for c in cs]
    assert sorted(shown) == sorted(set(cols) - set(MAIN_SERIES) - {"step", "t"})  # every column once
    for name, cs in charts:
        assert len({metric_unit(c) for c in cs}) == 1, (name, cs)
        if metric_unit(cs[0]) is None:  # unknown unit: a chart of its own, named by the column
            assert cs == [name]
        else:
            assert name == f"other metrics [{metric_unit(cs[0])}]"
    assert dict(charts)["other metrics [m]"] == ["min_distance", "min_obstacle_clearance", "rms_radius", "com_error_g1"]
    assert dict(charts)["other metrics [m²]"] == ["deviation_energy"]
    assert dict(charts)["other metrics [agents]"] == ["past_gap", "neighbours_mean", "size_g1"]


class _FakeRec:
    """Counts what a logger sends (a RecordingStream's log / send_columns / send_blueprint)."""

    def __init__(self):
        self.logged, self.columns, self.blueprints = [], {}, 0

    def log(self, path, *a, **k):
        self.logged.append(path)

    def send_columns(self, path, indexes, columns):
        self.columns.setdefault(path, 0)
        self.columns[path] += 1

    def send_blueprint(self, *a, **k):
        self.blueprints += 1

    def set_time(self, *a, **k):
        pass


def test_live_feed_sends_at_most_hz_scenes_per_second_and_every_metrics_row():
    """100 frames in 10 s of (fake) wall time at 2 Hz: 20 scenes, the last frame among them, and all
    100 rows of each metric in a few column calls; the file logger meanwhile logs all 100 frames."""
    from world.viz.dashboard import LiveFeed

    sc = load_scenario("ch2_sine", ["swarm.n=5"])
    now = [0.0]
    live_rec, file_rec = _FakeRec(), _FakeRec()
    live = LiveFeed(DashboardLogger(sc, live_rec), hz=2.0, clock=lambda: now[0], metrics_every_s=1.0)
    file_log = DashboardLogger(sc, file_rec)
    q = np.random.default_rng(0).uniform(0, 10, (5, 2))
    for k in range(100):
        now[0] = 0.1 * k
        f = Frame(10 * k, 0.02 * k, q + k, np.zeros_like(q), [(np.array([k, 0.0]), np.zeros(2))],
                  {"step": 10 * k, "t": 0.02 * k, "com_error": 1.0 + k, "connectivity": 1.0, "min_distance": 2.0})
        live.frame(f)
        file_log.log_frame(f)
    live.send()  # the end of the run: the newest frame and the rest of the rows
    assert live.offered == 100 and 20 <= live.sent <= 21
    assert live_rec.logged.count("swarm/agents") == live.sent
    assert file_rec.logged.count("swarm/agents") == 100 and file_log.frames == 100
    assert live.logger._trails[0][-1] == [99.0, 0.0] and len(live.logger._trails[0]) == 100  # trail from every frame
    assert 10 <= live_rec.columns["metrics/com_error"] <= 12  # one call per second, each holding all rows since
    assert file_rec.columns["metrics/com_error"] == 100
    per_frame_live = (len(live_rec.logged) + sum(live_rec.columns.values())) / live.offered
    per_frame_file = (len(file_rec.logged) + sum(file_rec.columns.values())) / 100
    assert per_frame_file == pytest.approx(8, abs=0.02)  # agents, links, com, target, trail + 3 metrics
    assert per_frame_live < 1.5
    assert file_log.calls == len(file_rec.logged) + sum(file_rec.columns.values())  # what `calls` counts
    assert live_rec.blueprints == 1  # min_distance's chart appears with the first rows



def testmain_charts_have_no_legend_and_velocity_mismatch_starts_after_the_transient():
    """The random initial velocities put velocity_mismatch at 13,732 m²/s² at step 10 of the demo
    (about 300 later): its chart starts at t = 0.5 s and says so; a chart of one series has no
    legend (one covered a third of each chart in a 900 x 600 window)."""
    import rerun.blueprint as rrb

    from world.engines.batch import run_batch
    from world.viz.dashboard import main_chart, velocity_chart_start

    sc = load_scenario("demo", ["swarm.n=8"])
    assert velocity_chart_start(sc) == (250, 0.5)
    short = load_scenario("demo", ["sim.steps=100"])
    assert velocity_chart_start(short) == (10, pytest.approx(0.02))
    for key, name in (("com_error", "com_error [m]"), ("connectivity", "connectivity [share]")):
        view = main_chart(sc, key)
        assert view.name == name and "VisibleTimeRanges" not in view.properties
        assert view.properties["PlotLegend"] == rrb.PlotLegend(visible=False)
    view = main_chart(sc, "velocity_mismatch")
    assert view.name == "velocity_mismatch [m²/s²] from t = 0.50 s (before: the random initial velocities, off scale)"
    ranges = str(view.properties["VisibleTimeRanges"])
    assert "'step'" in ranges and "'start': 250" in ranges and "'sim_time'" in ranges
    res = run_batch(load_scenario("demo", ["swarm.n=8", "sim.steps=1000", "sim.record_every=10"]))
    vm = {int(r["step"]): r["velocity_mismatch"] for r in res.recorder.rows}
    late = max(v for k, v in vm.items() if k >= 250)
    assert max(v for k, v in vm.items() if k < 250) > 5 * late  # the transient is what it hides
