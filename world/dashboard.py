"""Live Rerun dashboard: turns recorded frames (ground truth) and agent beliefs into Rerun data.

It is an observer, never part of an algorithm: it gets a `Frame` at every recorded step
from either engine's run loop (`world.batch.record`, called by the batch loop and by the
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
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial import cKDTree

from world.physics import obstacle_arrays

if TYPE_CHECKING:
    from world.batch import Frame
    from world.scenario import Scenario
    from world.viewer import ServedViewer

__all__ = ["DashboardLogger", "Dashboard", "blueprint", "open_dashboard", "AGENT_RGB", "GROUP_RGB", "watch_live"]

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


def blueprint(sc: Scenario) -> rrb.Blueprint:
    """Scene on the left (2-D or 3-D), the three main series and the other metrics on the right;
    a tab with the per-agent belief table."""
    scene = (rrb.Spatial3DView if sc.sim.dim == 3 else rrb.Spatial2DView)(origin="swarm", name=f"{sc.name}")
    series = [rrb.TimeSeriesView(origin=f"metrics/{k}", name=k) for k in MAIN_SERIES]
    others = rrb.TimeSeriesView(origin="metrics", name="other metrics",
                                contents=["+ metrics/**", *[f"- metrics/{k}" for k in MAIN_SERIES]])
    beliefs = rrb.DataframeView(origin="swarm/agent", name="beliefs")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Tabs(scene, beliefs),
            rrb.Vertical(*series, others),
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
        self.rec.log("swarm/agents", self._pts(q, colors=colors, radii=radii))
        if n > 1:
            pairs = cKDTree(q).query_pairs(self.r_m, output_type="ndarray")
            self.rec.log("swarm/links", self._strips(q[pairs] if len(pairs) else np.zeros((0, 2, self.dim)),
                                                     colors=LINK_RGB, radii=rr.Radius.ui_points(0.7)))
        self.rec.log("swarm/com", self._pts(q.mean(axis=0, keepdims=True), colors=COM_RGB,
                                            radii=rr.Radius.ui_points(4.0)))
        for k, tr in enumerate(frame.targets):
            if tr is None:
                self.rec.log(f"swarm/targets/{k}", rr.Clear(recursive=False))
                continue
            pos = np.asarray(tr[0], float).tolist()
            trail = self._trails.setdefault(k, [])
            trail.append(pos)
            del trail[:-TRAIL_MAX]
            self.rec.log(f"swarm/targets/{k}", self._pts([pos], colors=TARGET_RGB, radii=rr.Radius.ui_points(7.0)))
            if len(trail) > 1:
                self.rec.log(f"swarm/targets/{k}/trail", self._strips([trail], colors=TARGET_RGB,
                                                                      radii=rr.Radius.ui_points(1.0)))
        for k, pr in enumerate(frame.predators or []):
            if pr is None:
                self.rec.log(f"swarm/predators/{k}", rr.Clear(recursive=False))
                continue
            self.rec.log(f"swarm/predators/{k}", self._pts([np.asarray(pr[0], float).tolist()], colors=PREDATOR_RGB,
                                                            radii=rr.Radius.ui_points(9.0)))
        for key, v in frame.row.items():
            if key in _SKIP_COLUMNS or isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                continue
            self.rec.log(f"metrics/{key}", rr.Scalars(float(v)))
        self.frames += 1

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
            self.rec.log(entity, rr.Image(bytes=np.ascontiguousarray(rgba).tobytes(), width=nx, height=ny,
                                          color_model="RGBA", datatype=np.uint8, draw_order=-10.0,
                                          magnification_filter="Nearest"))

    def _learning(self, law: list[dict[str, float]], n: int) -> np.ndarray:
        """Chapter 5: log the safe places most agents know; the agents' colours by chosen place."""
        from agent.learning.predator import reported_places

        known = [r for r in law if reported_places(r) is not None]
        if known:
            src = np.bincount([int(r["places_source"]) for r in known]).argmax()
            places = reported_places(next(r for r in known if int(r["places_source"]) == src))
            self.rec.log("swarm/safe_places", self._pts(places[:, : self.dim], colors=np.asarray(GROUP_RGB[: len(places)], np.uint8),
                                                        radii=rr.Radius.ui_points(8.0),
                                                        labels=[f"safe place {a}" for a in range(len(places))]))
        else:
            self.rec.log("swarm/safe_places", rr.Clear(recursive=False))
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


@dataclass
class Dashboard:
    """A recording stream with its sinks (recording.rrd, and optionally a viewer) plus the logger.

    Use as the run's observer: ``observers=[dash]``; ``close()`` flushes the file.
    """

    logger: DashboardLogger
    rec: rr.RecordingStream
    viewer: ServedViewer | None = None
    rrd_path: Path | None = None

    def __call__(self, frame: Frame) -> None:
        self.logger.log_frame(frame)

    @property
    def url(self) -> str | None:
        return self.viewer.web_url if self.viewer is not None else None

    def flush(self) -> None:
        self.rec.flush(timeout_sec=30.0)

    def close(self, keep_viewer: bool = False) -> None:
        """Flush and close the sinks; stop the viewer unless ``keep_viewer``."""
        try:
            self.rec.flush(timeout_sec=30.0)
        finally:
            self.rec.disconnect()
            # a native viewer is the user's window: it stays open after the run
            if self.viewer is not None and not keep_viewer and self.viewer.web_port is not None:
                self.viewer.close()


def open_dashboard(sc: Scenario, rrd_path: Path | None, serve: str | None = None, bind: str = "127.0.0.1",
                   web_port: int = 0, grpc_port: int = 0, say: Callable[[str], None] | None = None) -> Dashboard:
    """A dashboard for ``sc``: always the file sink (when ``rrd_path``), plus ``serve``:
    None (file only), ``"web"`` (bundled web viewer, loopback unless ``bind``) or ``"native"``
    (native viewer; falls back to the web viewer without a display)."""
    from world.viewer import ViewerError, serve_viewer, spawn_native

    say = say or (lambda m: print(m, file=sys.stderr))
    rec = rr.RecordingStream("swarmsense", recording_id=f"{sc.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    viewer = None
    if serve == "native":
        try:
            viewer = spawn_native(bind=bind, grpc_port=grpc_port)
        except ViewerError as exc:
            say(f"swarm: {exc}; serving the web viewer instead")
            serve = "web"
    if serve == "web":
        viewer = serve_viewer(bind=bind, grpc_port=grpc_port, web_port=web_port)
    sinks: list = []
    if rrd_path is not None:
        rrd_path.parent.mkdir(parents=True, exist_ok=True)
        sinks.append(rr.FileSink(str(rrd_path)))
    if viewer is not None:
        sinks.append(rr.GrpcSink(viewer.grpc_url))
    if not sinks:
        raise ValueError("open_dashboard: nothing to log to (no rrd_path and no viewer)")
    rec.set_sinks(*sinks, default_blueprint=blueprint(sc))
    logger = DashboardLogger(sc, rec)
    logger.log_static()
    dash = Dashboard(logger, rec, viewer, rrd_path)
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

    from agent import protocol as proto
    from agent.transport import Transport, make_config
    from world.batch import Frame, make_recorder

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
        dash.logger.log_frame(Frame(msg.tick, msg.t_s, q, p, targets, row, predators=predators))
        count[0] += 1

    def on_belief(_key: str, payload: bytes) -> None:
        msg = proto.decode("belief", payload, drops, dim=sc.sim.dim)
        if msg is not None:
            dash.logger.log_belief(msg)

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
