"""Live Rerun dashboard: turns recorded frames (ground truth) and agent beliefs into Rerun data.

It is an observer, never part of an algorithm: it gets a `Frame` at every recorded step
from either engine's run loop (`world.sim.record.record`, called by the batch loop and by the
world process), or -- for a live deployment -- decodes ``swarm/<run>/world/truth`` and
``swarm/<run>/agent/*/belief`` as a separate Zenoh client (`watch_live`).

Entity layout (one batch per kind renders fast in the 2-D view, even for hundreds of agents):

=================================  =========================================================
``swarm/agents``                   Points2D/3D, every agent; colour by group (Frame.groups),
                                   informed agents (Frame.informed, when an engine sets it)
                                   drawn larger; instance i is agent i
``swarm/links``                    LineStrips2D/3D: alpha-links, pairs closer than r = k d
``swarm/com``                      the network's true centre of mass
``swarm/targets/<k>``              target k; ``swarm/targets/<k>/trail`` its path so far
``swarm/obstacles``                Ellipses2D / Ellipsoids3D (static)
``swarm/predators/<k>``            predator k (Chapter 5), while present
``swarm/map/<layer>``              Chapter 6, batch engine: the built map and its confidence
                                   (``map``, ``confidence``) as images over the field's grid,
                                   coloured by value (viridis; unobserved cells transparent),
                                   under the agents
``swarm/safe_places``              the safe places most agents know (Chapter 5), labelled
                                   by action; the agents are then coloured by the safe
                                   place they chose (grey: none yet)
``swarm/agent/<id>/belief``        (live source) agent id's local CoM estimate, with
                                   n_neighbors, dropped, target estimate and its free-form
                                   scalars as extra fields: the per-agent belief table
``metrics/<column>``               Scalars: every numeric column of the metrics row
                                   (com_error, connectivity, velocity_mismatch, ...)
=================================  =========================================================

Timelines: ``step`` (sequence, the tick) and ``sim_time`` (duration, seconds).

Two recording streams: the file's (``recording.rrd``: every frame) and the viewer's
(``LiveFeed``: the newest scene at most ``LIVE_HZ`` times a second, the metrics rows as columns
once a second), so a slow viewer does not fall behind the run (bench/dashboard_lag.py).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial import cKDTree

from world.sim.physics import obstacle_arrays
from world.viz.viewer import ViewerError, serve_viewer, spawn_native
from agent import protocol as proto
from agent.runtime.transport import Transport, make_config
from world.sim.record import Frame, make_recorder
from agent.learning.predator import reported_places

from world.scenario import Scenario
from world.viz.viewer import ServedViewer

__all__ = ["DashboardLogger", "Dashboard", "LiveFeed", "LIVE_HZ", "blueprint", "velocity_chart_start", "main_chart",
           "VELOCITY_TRANSIENT_S", "other_metric_charts", "metric_unit", "open_dashboard", "AGENT_RGB", "GROUP_RGB", "watch_live"]

AGENT_RGB = (0, 150, 255)
"""Agents' colour when there are no groups (a saturated blue, easy to find in a screenshot)."""
GROUP_RGB = [(0, 150, 255), (255, 120, 0), (40, 180, 60), (200, 40, 200), (230, 200, 0), (0, 200, 200)]
TARGET_RGB = (230, 30, 30)
PREDATOR_RGB = (140, 0, 160)
LINK_RGB = (150, 150, 150, 140)
OBSTACLE_RGB = (90, 90, 90)
COM_RGB = (20, 20, 20)
BELIEF_RGB = (0, 150, 255, 90)
NO_ACTION_RGB = (120, 120, 120)
MAIN_SERIES = ("com_error", "connectivity", "velocity_mismatch")
_SKIP_COLUMNS = ("step", "t")
TRAIL_MAX = 4000


UNITS = {"com_error": "m", "min_distance": "m", "min_obstacle_clearance": "m", "rms_radius": "m",
         "consensus_spread": "m", "deviation_energy": "m²", "velocity_mismatch": "m²/s²",
         "connectivity": "share", "near_obstacle": "0/1", "target_past_gap": "0/1",
         "past_gap": "agents", "neighbours_mean": "agents", "maf_rounds": "rounds"}
"""Units of the metrics columns (docs/metrics.md, timeseries.csv); ``com_error_g<k>`` is in m and
``size_g<k>`` in agents. A column not listed here gets a chart of its own."""


def metric_unit(column: str) -> str | None:
    if column in UNITS:
        return UNITS[column]
    if column.startswith("com_error_g"):
        return "m"
    if column.startswith("size_g"):
        return "agents"
    return None


def other_metric_charts(columns) -> list[tuple[str, list[str]]]:
    """The charts below the main three: one per unit ('other metrics [m]': min_distance, ...), and
    one per column of unknown unit, so no chart puts two units on one axis."""
    by_unit: dict[str, list[str]] = {}
    alone: list[tuple[str, list[str]]] = []
    for c in dict.fromkeys(columns):
        if c in MAIN_SERIES or c in _SKIP_COLUMNS:
            continue
        unit = metric_unit(c)
        if unit is None:
            alone.append((c, [c]))
        else:
            by_unit.setdefault(unit, []).append(c)
    return [(f"other metrics [{u}]", cs) for u, cs in by_unit.items()] + alone


VELOCITY_TRANSIENT_S = 0.5
"""The velocity_mismatch chart starts this late (or at a tenth of a shorter run): the random
initial velocities make the first steps' value huge (13,732 m²/s² at step 10 of the demo, about
300 from t = 0.3 s on), and a chart scaled to it shows the rest of the run as a flat line. The
recording and timeseries.csv keep every step; the chart's name says where it starts."""


def velocity_chart_start(sc: Scenario) -> tuple[int, float]:
    """(step, t [s]) where the dashboard's velocity_mismatch chart starts."""
    t0 = min(VELOCITY_TRANSIENT_S, 0.1 * sc.sim.steps * sc.sim.dt_s)
    k0 = int(round(t0 / sc.sim.dt_s))
    return k0, k0 * sc.sim.dt_s


def main_chart(sc: Scenario, key: str) -> rrb.TimeSeriesView:
    """One main series per chart: the chart's name is the series' (with its unit), so no legend
    (in a 900 x 600 window a legend covered a third of each chart)."""
    name = f"{key} [{UNITS[key]}]"
    ranges = None
    if key == "velocity_mismatch":
        k0, t0 = velocity_chart_start(sc)
        if k0 > 0:
            name += f" from t = {t0:.2f} s (before: the random initial velocities, off scale)"
            ranges = [rrb.VisibleTimeRange("step", start=rrb.TimeRangeBoundary.absolute(seq=k0),
                                           end=rrb.TimeRangeBoundary.infinite()),
                      rrb.VisibleTimeRange("sim_time", start=rrb.TimeRangeBoundary.absolute(seconds=t0),
                                           end=rrb.TimeRangeBoundary.infinite())]
    return rrb.TimeSeriesView(origin=f"metrics/{key}", name=name, plot_legend=rrb.PlotLegend(visible=False),
                              time_ranges=ranges)


def blueprint(sc: Scenario, columns=()) -> rrb.Blueprint:
    """Scene on the left (2-D or 3-D), the three main series and the other metrics (one chart per
    unit, ``other_metric_charts``) on the right; a tab with the per-agent belief table. A chart
    of one series shows no legend (its name says what it is)."""
    scene = (rrb.Spatial3DView if sc.sim.dim == 3 else rrb.Spatial2DView)(origin="swarm", name=f"{sc.name}")
    series = [main_chart(sc, k) for k in MAIN_SERIES]
    others = [rrb.TimeSeriesView(origin="metrics", name=name, contents=[f"+ metrics/{c}" for c in cols],
                                 plot_legend=rrb.PlotLegend(visible=len(cols) > 1))
              for name, cols in other_metric_charts(columns)]
    beliefs = rrb.DataframeView(origin="swarm/agent", name="beliefs")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(scene, beliefs),
            rrb.Vertical(*series, *([rrb.Tabs(*others)] if others else [])),  # a tab draws only when shown
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _radius(sc: Scenario) -> float:
    return 0.12 * sc.control.d_m


class DashboardLogger:
    """Frame -> Rerun data on one recording stream. Pure logging; no control maths."""

    def __init__(self, sc: Scenario, rec: rr.RecordingStream) -> None:
        self.sc, self.rec = sc, rec
        self.dim = sc.sim.dim
        self.r_m = sc.control.k * sc.control.d_m
        self._trails: dict[int, list[list[float]]] = {}
        self._pts = rr.Points3D if self.dim == 3 else rr.Points2D
        self._strips = rr.LineStrips3D if self.dim == 3 else rr.LineStrips2D
        self.frames = 0
        self._law: dict[int, dict[str, float]] = {}
        """Live source: each agent's newest law report (``Belief.extra``)."""
        self._layer_frames: set[str] = set()
        self._columns: list[str] = []
        """Numeric metrics columns seen so far: the blueprint's charts (sent again when one is new)."""
        self.calls = 0
        """Rerun calls made (log and send_columns): the measure of what a frame costs the viewer."""

    def log_static(self) -> None:
        centers, radii = obstacle_arrays(self.sc)
        if len(radii):
            if self.dim == 3:
                self.rec.log("swarm/obstacles", rr.Ellipsoids3D(centers=centers, half_sizes=np.repeat(radii[:, None], 3, 1),
                                                                colors=OBSTACLE_RGB), static=True)
            else:
                self.rec.log("swarm/obstacles", rr.Ellipses2D(centers=centers[:, :2], half_sizes=np.repeat(radii[:, None], 2, 1),
                                                              colors=OBSTACLE_RGB, line_radii=rr.Radius.ui_points(1.5)),
                             static=True)
        for name in MAIN_SERIES:
            self.rec.log(f"metrics/{name}", rr.SeriesLines(names=name, widths=1.5), static=True)

    def _time(self, step: int, t_s: float) -> None:
        self.rec.set_time("step", sequence=int(step))
        self.rec.set_time("sim_time", duration=float(t_s))

    def log_frame(self, frame: Frame) -> None:
        """Every part of a frame: the scene and its metrics row."""
        self.track(frame)
        self.log_scene(frame)
        self.log_metrics([frame])

    def track(self, frame: Frame) -> None:
        """What the scene accumulates over frames (the targets' trails): every frame, logged or not."""
        for k, tr in enumerate(frame.targets):
            if tr is not None:
                trail = self._trails.setdefault(k, [])
                trail.append(np.asarray(tr[0], float).tolist())
                del trail[:-TRAIL_MAX]

    def _log(self, path: str, *what, **kw) -> None:
        self.calls += 1
        self.rec.log(path, *what, **kw)

    def log_scene(self, frame: Frame) -> None:
        """The swarm at this frame: agents, links, CoM, targets (with the trails ``track`` kept), predators."""
        self._time(frame.step, frame.t_s)
        q = np.asarray(frame.q, float)
        n = len(q)
        if q.shape[1] != self.dim:  # a live run without its scenario: follow the data
            self.dim = q.shape[1]
            self._pts = rr.Points3D if self.dim == 3 else rr.Points2D
            self._strips = rr.LineStrips3D if self.dim == 3 else rr.LineStrips2D
        colors = np.tile(np.array(AGENT_RGB, np.uint8), (n, 1))
        if frame.groups is not None:
            g = np.asarray(frame.groups, np.intp) % len(GROUP_RGB)
            colors = np.asarray(GROUP_RGB, np.uint8)[g]
        if frame.layers:
            self._layers(frame.layers)
        law = frame.law if frame.law is not None else [self._law.get(i, {}) for i in range(n)] if self._law else None
        if law is not None and any("action" in r for r in law):
            colors = self._learning(law, n)
        radii = np.full(n, _radius(self.sc))
        informed = getattr(frame, "informed", None)
        if informed is not None:
            radii[np.asarray(informed, bool)] *= 1.8
        self._log("swarm/agents", self._pts(q, colors=colors, radii=radii))
        if n > 1:
            pairs = cKDTree(q).query_pairs(self.r_m, output_type="ndarray")
            self._log("swarm/links", self._strips(q[pairs] if len(pairs) else np.zeros((0, 2, self.dim)),
                                                  colors=LINK_RGB, radii=rr.Radius.ui_points(0.7)))
        self._log("swarm/com", self._pts(q.mean(axis=0, keepdims=True), colors=COM_RGB, radii=rr.Radius.ui_points(4.0)))
        for k, tr in enumerate(frame.targets):
            if tr is None:
                self._log(f"swarm/targets/{k}", rr.Clear(recursive=False))
                continue
            self._log(f"swarm/targets/{k}", self._pts([np.asarray(tr[0], float).tolist()], colors=TARGET_RGB,
                                                      radii=rr.Radius.ui_points(7.0)))
            trail = self._trails.get(k, [])
            if len(trail) > 1:
                self._log(f"swarm/targets/{k}/trail", self._strips([trail], colors=TARGET_RGB,
                                                                   radii=rr.Radius.ui_points(1.0)))
        for k, pr in enumerate(frame.predators or []):
            if pr is None:
                self._log(f"swarm/predators/{k}", rr.Clear(recursive=False))
                continue
            self._log(f"swarm/predators/{k}", self._pts([np.asarray(pr[0], float).tolist()], colors=PREDATOR_RGB,
                                                        radii=rr.Radius.ui_points(9.0)))
        self.frames += 1

    def log_metrics(self, frames: list[Frame]) -> None:
        """The metrics rows of ``frames``: one Scalars column per metric (one call per metric for
        all the frames), and the blueprint again when a column with a new chart appears."""
        cols: dict[str, tuple[list[int], list[float], list[float]]] = {}
        for f in frames:
            for key, v in f.row.items():
                if key in _SKIP_COLUMNS or isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    continue
                c = cols.setdefault(key, ([], [], []))
                c[0].append(int(f.step))
                c[1].append(float(f.t_s))
                c[2].append(float(v))
        new = [k for k in cols if k not in self._columns]
        if new:
            before = other_metric_charts(self._columns)
            self._columns += new
            if other_metric_charts(self._columns) != before:
                self.rec.send_blueprint(blueprint(self.sc, self._columns))
        for key, (steps, ts, vals) in cols.items():
            self.calls += 1
            self.rec.send_columns(f"metrics/{key}", indexes=[rr.TimeColumn("step", sequence=steps),
                                                             rr.TimeColumn("sim_time", duration=ts)],
                                  columns=rr.Scalars.columns(scalars=vals))

    def _layers(self, layers: dict[str, np.ndarray]) -> None:
        """Chapter 6: each per-cell layer as an image over the field's grid, coloured by value
        (viridis, its own range per frame; unobserved cells transparent), under the agents."""
        grid = getattr(self.sc, "field", None)
        if grid is None:
            return
        from matplotlib import colormaps

        nx, ny = int(grid.cells[0]), int(grid.cells[1])
        step = grid.size_m / np.array([nx, ny], dtype=float)
        for name, values in layers.items():
            v = np.asarray(values, dtype=float)
            if v.size != nx * ny:
                continue
            entity = f"swarm/map/{name}"
            if entity not in self._layer_frames:  # pixel (ix, iy) -> the cell's corner in the world frame
                self._layer_frames.add(entity)
                self.rec.log(entity, rr.Transform3D(translation=[grid.min_m[0], grid.min_m[1], 0.0],
                                                    scale=[step[0], step[1], 1.0]), static=True)
            ok = np.isfinite(v)
            lo, hi = (float(v[ok].min()), float(v[ok].max())) if ok.any() else (0.0, 1.0)
            scaled = np.where(ok, (v - lo) / (hi - lo) if hi > lo else 0.0, 0.0)
            rgba = (np.asarray(colormaps["viridis"](scaled)) * 255).astype(np.uint8)
            rgba[:, 3] = np.where(ok, 170, 0)
            # explicit width and height: from an array, Rerun drops a leading axis of length 1
            self._log(entity, rr.Image(bytes=np.ascontiguousarray(rgba).tobytes(), width=nx, height=ny,
                                          color_model="RGBA", datatype=np.uint8, draw_order=-10.0,
                                          magnification_filter="Nearest"))

    def _learning(self, law: list[dict[str, float]], n: int) -> np.ndarray:
        """Chapter 5: log the safe places most agents know; the agents' colours by chosen place."""

        known = [r for r in law if reported_places(r) is not None]
        if known:
            src = np.bincount([int(r["places_source"]) for r in known]).argmax()
            places = reported_places(next(r for r in known if int(r["places_source"]) == src))
            self._log("swarm/safe_places", self._pts(places[:, : self.dim], colors=np.asarray(GROUP_RGB[: len(places)], np.uint8),
                                                        radii=rr.Radius.ui_points(8.0),
                                                        labels=[f"safe place {a}" for a in range(len(places))]))
        else:
            self._log("swarm/safe_places", rr.Clear(recursive=False))
        colors = np.tile(np.array(NO_ACTION_RGB, np.uint8), (n, 1))
        for i, r in enumerate(law[:n]):
            a = int(r.get("action", -1))
            if a >= 0:
                colors[i] = GROUP_RGB[a % len(GROUP_RGB)]
        return colors

    def log_belief(self, msg) -> None:
        """An ``agent.protocol.Belief``: agent msg.id's own view (local CoM, neighbours, target)."""
        self.rec.set_time("step", sequence=int(msg.tick))
        fields: dict[str, object] = {"n_neighbors": int(msg.n_neighbors), "dropped": int(msg.dropped)}
        if msg.target is not None:
            fields["target"] = int(msg.target.target)
            fields["target_pos_m"] = [float(x) for x in msg.target.pos_m]
            fields["target_age_ticks"] = int(msg.tick - msg.target.stamp_tick)
            fields["target_source"] = int(msg.target.source)
        for k, v in (msg.extra or {}).items():
            fields[str(k)] = float(v)
        if msg.extra and 0 <= int(msg.id) < 100_000:
            self._law[int(msg.id)] = dict(msg.extra)
        self.rec.log(f"swarm/agent/{int(msg.id)}/belief",
                     self._pts([list(msg.com_m)[: self.dim]], colors=BELIEF_RGB, radii=rr.Radius.ui_points(2.0)),
                     rr.AnyValues(**fields))


LIVE_HZ = 2.0
"""Scene frames per wall-clock second sent to a viewer (``--dashboard``, ``--spawn``,
``--dashboard-hz``). ``python -m bench.dashboard_lag`` measures the lag in headless Chromium with
software WebGL (README, "Watching a swarm"): a 12-agent run fed every frame (16 calls each) fell
further behind all the time; thinned to this rate with the metrics as columns once a second, the
view caught up to within 1.5-5 s in a 640 x 400 window (numbers there)."""


LIVE_METRICS_EVERY_S = 1.0
"""How often the live viewer gets the metrics rows (all of them, as columns: one call per metric)."""


class LiveFeed:
    """The viewer's share of a run: the newest scene at most ``hz`` times per wall-clock second,
    and every metrics row since the last one, as one column per metric. recording.rrd keeps every
    frame (the file logger); this only thins what a live viewer has to ingest and draw."""

    def __init__(self, logger: DashboardLogger, hz: float = LIVE_HZ, clock: Callable[[], float] = time.monotonic,
                 metrics_every_s: float = LIVE_METRICS_EVERY_S) -> None:
        self.logger, self.hz, self.clock, self.metrics_every_s = logger, hz, clock, metrics_every_s
        self._pending: Frame | None = None
        self._rows: list[Frame] = []
        self._beliefs: dict[int, object] = {}
        self._last = self._last_rows = -math.inf
        self.offered = 0
        self.sent = 0

    def frame(self, frame: Frame) -> None:
        self.offered += 1
        self.logger.track(frame)
        self._pending = frame
        self._rows.append(frame)
        if self.clock() - self._last >= 1.0 / self.hz:
            self.send(final=False)

    def belief(self, msg) -> None:
        self._beliefs[int(msg.id)] = msg  # the newest per agent

    def send(self, final: bool = True) -> None:
        """Log the newest frame and beliefs, and the rows since the last time (every
        ``metrics_every_s``, and whenever ``final``: at the end of the run)."""
        self._last = now = self.clock()
        if self._pending is not None:
            self.logger.log_scene(self._pending)
            self.sent += 1
        if self._rows and (final or now - self._last_rows >= self.metrics_every_s):
            self.logger.log_metrics(self._rows)
            self._rows, self._last_rows = [], now
        for msg in self._beliefs.values():
            self.logger.log_belief(msg)
        self._pending, self._beliefs = None, {}


@dataclass
class Dashboard:
    """Recording streams with their sinks plus their loggers: ``rec``/``logger`` write every frame to
    recording.rrd; ``live`` feeds a viewer, thinned (``LiveFeed``).

    Use as the run's observer: ``observers=[dash]``; ``close()`` flushes the file.
    """

    logger: DashboardLogger | None
    rec: rr.RecordingStream | None
    viewer: ServedViewer | None = None
    rrd_path: Path | None = None
    live: LiveFeed | None = None

    def __call__(self, frame: Frame) -> None:
        if self.logger is not None:
            self.logger.log_frame(frame)
        if self.live is not None:
            self.live.frame(frame)

    def log_belief(self, msg) -> None:
        if self.logger is not None:
            self.logger.log_belief(msg)
        if self.live is not None:
            self.live.belief(msg)

    @property
    def url(self) -> str | None:
        return self.viewer.web_url if self.viewer is not None else None

    def _streams(self) -> list[rr.RecordingStream]:
        return [r for r in (self.rec, self.live.logger.rec if self.live is not None else None) if r is not None]

    def flush(self) -> None:
        if self.live is not None:
            self.live.send()
        for rec in self._streams():
            rec.flush(timeout_sec=30.0)

    def close(self, keep_viewer: bool = False) -> None:
        """Flush and close the sinks; stop the viewer unless ``keep_viewer``."""
        try:
            self.flush()
        finally:
            for rec in self._streams():
                rec.disconnect()
            # a native viewer is the user's window: it stays open after the run
            if self.viewer is not None and not keep_viewer and self.viewer.web_port is not None:
                self.viewer.close()


def _stream(sc: Scenario, recording_id: str, sink, flush_s: float | None = None) -> DashboardLogger:
    """A recording stream into ``sink`` with its logger; ``flush_s``: the SDK's batching period
    (default 200 ms; the live feed batches what it sends at once anyway)."""
    batcher = rr.ChunkBatcherConfig(flush_tick=flush_s) if flush_s else None
    rec = rr.RecordingStream("swarmsense", recording_id=recording_id, batcher_config=batcher)
    rec.set_sinks(sink, default_blueprint=blueprint(sc))
    logger = DashboardLogger(sc, rec)
    logger.log_static()
    return logger


def open_dashboard(sc: Scenario, rrd_path: Path | None, serve: str | None = None, bind: str = "127.0.0.1",
                   web_port: int = 0, grpc_port: int = 0, say: Callable[[str], None] | None = None,
                   live_hz: float = LIVE_HZ) -> Dashboard:
    """A dashboard for ``sc``: always the file sink (when ``rrd_path``), plus ``serve``:
    None (file only), ``"web"`` (bundled web viewer, loopback unless ``bind``) or ``"native"``
    (native viewer; falls back to the web viewer without a display). The viewer gets at most
    ``live_hz`` scene frames per second (``LiveFeed``); the file gets every frame."""

    say = say or (lambda m: print(m, file=sys.stderr))
    recording_id = f"{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    viewer = None
    if serve == "native":
        try:
            viewer = spawn_native(bind=bind, grpc_port=grpc_port)
        except ViewerError as exc:
            say(f"swarm: {exc}; serving the web viewer instead")
            serve = "web"
    if serve == "web":
        viewer = serve_viewer(bind=bind, grpc_port=grpc_port, web_port=web_port)
    if rrd_path is None and viewer is None:
        raise ValueError("open_dashboard: nothing to log to (no rrd_path and no viewer)")
    logger = None
    if rrd_path is not None:
        rrd_path.parent.mkdir(parents=True, exist_ok=True)
        logger = _stream(sc, recording_id, rr.FileSink(str(rrd_path)))
    live = None
    if viewer is not None:
        live = LiveFeed(_stream(sc, recording_id, rr.GrpcSink(viewer.grpc_url), flush_s=min(1.0, 0.5 / live_hz)), live_hz)
    dash = Dashboard(logger, logger.rec if logger is not None else None, viewer, rrd_path, live)
    if viewer is not None and viewer.web_url:
        exposed = "" if bind in ("127.0.0.1", "localhost", "::1") else f" (bound to {bind}: reachable from other hosts)"
        say(f"swarm: dashboard at {viewer.web_url}{exposed}")
    return dash


# --------------------------------------------------------------------------- live (Zenoh)

async def watch_live(connect: list[str], run: str, sc: Scenario, dash: Dashboard,
                     duration_s: float | None = None, stop_on_end: bool = True,
                     say: Callable[[str], None] | None = None, tls: tuple[str, str, str] | None = None) -> int:
    """Subscribe to a live run's ``world/truth`` and ``agent/*/belief`` and log them.

    A separate Zenoh client: it only reads what the world and the agents publish for
    observers. Returns the number of truth frames logged. Ends after ``duration_s``, on
    the world's ``stop`` (when ``stop_on_end``), or when cancelled (Ctrl-C).
    """
    import asyncio


    say = say or (lambda m: print(m, file=sys.stderr))
    drops = proto.DropCounter()
    recorder = make_recorder(sc)
    done = asyncio.Event()
    count = [0]

    def on_truth(_key: str, payload: bytes) -> None:
        msg = proto.decode("truth", payload, drops, dim=sc.sim.dim)
        if msg is None or not msg.pos_m:
            return
        q = np.asarray(msg.pos_m, float)
        p = np.asarray(msg.vel_mps, float)
        dim = q.shape[1]
        targets = [(np.asarray(t[:dim]), np.asarray(t[dim:2 * dim])) if len(t) >= 2 * dim else None for t in msg.targets]
        tq = targets[0][0] if targets and targets[0] is not None else None
        row = recorder.observe(msg.tick, msg.t_s, q, p, tq)
        predators = [(np.asarray(t[:dim]), np.asarray(t[dim:2 * dim])) if len(t) >= 2 * dim else None
                     for t in msg.predators] or None
        dash(Frame(msg.tick, msg.t_s, q, p, targets, row, predators=predators))
        count[0] += 1

    def on_belief(_key: str, payload: bytes) -> None:
        msg = proto.decode("belief", payload, drops, dim=sc.sim.dim)
        if msg is not None:
            dash.log_belief(msg)

    def on_ctl(_key: str, payload: bytes) -> None:
        msg = proto.decode("ctl", payload, drops)
        if msg is not None and msg.kind == "stop" and stop_on_end:
            done.set()

    async with Transport(make_config("client", connect, tls=tls)) as tr:
        tr.subscribe(proto.truth_key(run), on_truth)
        tr.subscribe(proto.belief_sub(run), on_belief)
        tr.subscribe(proto.ctl_key(run), on_ctl)
        say(f"swarm dashboard: watching run {run!r} on {connect}")
        try:
            await asyncio.wait_for(done.wait(), timeout=duration_s)
        except TimeoutError:
            pass
    dash.flush()
    return count[0]
