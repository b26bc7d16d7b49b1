"""One scenario run on one engine, with its outputs: what ``swarm run``, ``swarm demo``, ``swarm run
--repeat``, ``swarm report --reproduce`` and ``swarm sweep`` all run (``run_single`` in this process,
``run_task`` as a task here or on a Dask worker).

On an interruption or an error the partial results are written (world/runs/partial.py) and the
interruption is raised as ``Interrupted`` carrying the exit code.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import msgspec

from world.engines.batch import run_batch
from world.engines.launch import run_processes
from world.engines.vehicles import run_vehicles, vehicle_options, vehicle_scenario
from world.runs.cluster import folder_files
from world.runs.output import write_outputs
from world.runs.partial import Capture, save_partial, stop_on_signals
from world.runs.trajectory import TrajectoryRecorder
from world.scenario import Scenario, ScenarioError
from world.sim.record import RunResult
from world.viz.dashboard import open_dashboard
from world.words import seconds as fmt_s

__all__ = ["Bar", "Interrupted", "partial_on_failure", "run_single", "run_task", "open_run_dashboard", "linger",
           "results_line"]


class Bar:
    """A terminal progress bar (tqdm) that is silent when asked.

    The bar appears at the first report, not before: what comes before it (the processes
    engine's start-up) stays out of its rate and ETA and never shares its line.
    """

    def __init__(self, total: int, desc: str, quiet: bool, unit: str = "step", from_zero: bool = False) -> None:
        self._bar = None
        self._quiet, self._desc, self._unit = quiet, desc, unit
        self._last = -1 if from_zero else 0
        """``from_zero``: a report of 0 done already shows the bar (start-up: 0/30 agents up)."""

    def __call__(self, done: int, total: int) -> None:
        if self._quiet or done <= self._last:
            return
        self._last = max(self._last, 0)
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=self._desc, unit=self._unit, file=sys.stderr, dynamic_ncols=True,
                             mininterval=0.5)
        self._bar.update(done - self._last)
        self._last = done
        if done >= total:
            self.close()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def open_run_dashboard(sc: Scenario, rrd: Path, args: argparse.Namespace, serve_default: bool = False):
    serve = None
    if getattr(args, "spawn", False):
        serve = "native"
    elif serve_default or getattr(args, "dashboard", False):
        serve = "web"
    bind = "0.0.0.0" if getattr(args, "dashboard_expose", False) else "127.0.0.1"
    hz = getattr(args, "dashboard_hz", None)
    if hz is not None and not hz > 0:
        raise ScenarioError("--dashboard-hz: must be > 0")
    return open_dashboard(sc, rrd, serve=serve, bind=bind, web_port=getattr(args, "web_port", 0),
                          grpc_port=getattr(args, "grpc_port", 0), **({"live_hz": hz} if hz else {}))


def linger(dash, seconds: float) -> None:
    """Keep the viewer up after the run: until Enter on a terminal, else ``seconds`` (never hangs
    without a terminal)."""
    if dash.viewer is None or dash.viewer.web_url is None:
        return
    try:
        if sys.stdin is not None and sys.stdin.isatty():
            print(f"swarm: the viewer keeps serving at {dash.viewer.web_url} ; press Enter to stop", file=sys.stderr)
            sys.stdin.readline()
        elif seconds > 0:
            print(f"swarm: the viewer keeps serving for {fmt_s(seconds)} at {dash.viewer.web_url}", file=sys.stderr)
            time.sleep(seconds)
    except KeyboardInterrupt:
        pass


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT or SIGTERM after its partial results were written."""

    def __init__(self, code: int) -> None:
        super().__init__(code)
        self.code = code


@contextlib.contextmanager
def partial_on_failure(capture, out: Path, sc: Scenario, engine: str, bar: Bar):
    """On an interruption or an error inside: write the partial results, say so on stderr in one
    line, re-raise (a signal as ``Interrupted`` carrying the exit code: 130 SIGINT, 143 SIGTERM)."""
    try:
        yield
    except (KeyboardInterrupt, Exception) as exc:
        if isinstance(exc, ScenarioError):
            raise
        bar.close()
        save_partial(capture, out, exc, sc, engine, "swarm")
        if isinstance(exc, KeyboardInterrupt):
            raise Interrupted(143 if capture.signal == "SIGTERM" else 130) from None
        raise


def is_vehicles_key(override: str) -> bool:
    """``vehicles.*`` overrides are the vehicles engine's options (`vehicle_options`), not scenario keys."""
    return override.split("=", 1)[0].strip().startswith("vehicles.")


def run_single(sc: Scenario, engine: str, out: Path, quiet: bool, plots: bool, args: argparse.Namespace | None = None,
         serve_default: bool = False, overrides: list[str] | None = None,
         vehicle_overrides: list[str] | None = None, announce=None) -> dict:
    """Run ``sc`` on ``engine`` into ``out``; ``announce(doc)`` is called as soon as the results
    are written, before a dashboard lingers (the summary line must not wait for the viewer)."""
    vehicles = vehicle_options(vehicle_overrides or [])  # a bad vehicles.* key fails before anything starts
    out.mkdir(parents=True, exist_ok=True)
    if engine == "vehicles":  # on the wall clock: ticks of 1 / realtime_hz over the same duration
        sc = vehicle_scenario(sc)
    if sc.faults and engine != "processes":
        raise ScenarioError(f"faults: [[faults]] act on agent processes; run with --engine processes (not {engine})")
    dash = open_run_dashboard(sc, out / "recording.rrd", args or argparse.Namespace(), serve_default)
    bar = Bar(sc.sim.steps, f"{sc.name} [{engine}, n={sc.swarm.n}, {sc.control.law}]", quiet)
    capture = Capture()
    traj = TrajectoryRecorder()  # trajectory.npz: the recorded truth, for swarm export --mcap
    try:
        with stop_on_signals(capture), partial_on_failure(capture, out, sc, engine, bar):
            progress = capture.checked(bar)  # a signal stops the run between two steps (partial.py)
            if engine == "batch":
                res = run_batch(sc, progress=progress, observers=[dash, capture, traj])
            elif engine == "vehicles":
                res = run_vehicles(sc, vehicles, progress=progress, log_fn=None if quiet else lambda m: print(m, file=sys.stderr),
                                   observers=[dash, capture, traj])
            else:
                up = Bar(sc.swarm.n, "agents up", quiet, unit="agent", from_zero=True)
                try:
                    res = run_processes(sc, progress=progress, log=None if quiet else lambda m: print(m, file=sys.stderr),
                                        observers=[dash, capture, traj], startup=capture.checked(up))
                finally:
                    up.close()
        bar.close()
        dash.close(keep_viewer=True)
        if overrides is not None:  # metrics.json provenance: the --set overrides as typed
            res.extra["overrides"] = list(overrides)
        doc = write_outputs(res, out, plots=plots)
        traj.write(out)
        if announce is not None:
            announce(doc)
        linger(dash, getattr(args, "dashboard_linger", 0.0) if args is not None else 0.0)
    finally:
        bar.close()
        dash.close()
    return doc


def results_line(out: Path) -> str:
    """'results in DIR/ (...)' naming only what the run wrote (no plots/ after --no-plots)."""
    names = [n for n in ("metrics.json", "timeseries.csv", "trajectory.npz", "recording.rrd") if (out / n).exists()]
    if (out / "plots").is_dir() and any((out / "plots").iterdir()):
        names.append("plots/")
    return f"results in {out}/ ({', '.join(names)})"


def run_task(task: dict[str, Any], dest: Path | None = None, progress=None) -> dict[str, Any]:
    """One scenario run as a task (in this process or on a Dask worker), with its outputs.

    ``task``: {"spec": the resolved Scenario as msgpack, "engine": "batch" (default) | "processes" |
    "vehicles", "overrides": the --set words as typed (provenance), "recording": write recording.rrd
    (default True, as ``swarm run`` does), "plots": write plots/ (default False), "extra": entries for metrics.json's extra,
    "outputs": write the run folder (default True; False: return the RunResult itself)}.
    With ``dest`` the folder is written there; without, into a temporary one returned as
    {"files": {relative path: bytes}} for the caller to write (a worker's disk is not the caller's).
    -> {"doc": metrics document, "files", "wall_s"} or, with "outputs" False, {"result": RunResult}."""
    sc = msgspec.msgpack.decode(task["spec"], type=Scenario)
    if not task.get("outputs", True):
        return {"result": run_batch(sc, progress=progress)}
    if dest is None:
        with tempfile.TemporaryDirectory(prefix="swarm-run-") as tmp:
            out = run_task(task, Path(tmp), progress)
            out["files"] = folder_files(Path(tmp))
            return out
    t0 = time.perf_counter()
    engine = task.get("engine", "batch")
    if engine != "batch":
        doc = run_single(sc, engine, dest, quiet=True, plots=bool(task.get("plots")), overrides=task.get("overrides"))
        return {"doc": doc, "wall_s": time.perf_counter() - t0}
    dash = open_dashboard(sc, dest / "recording.rrd", say=lambda _m: None) if task.get("recording", True) else None
    try:
        res: RunResult = run_batch(sc, progress=progress, observers=[dash] if dash is not None else [])
    finally:
        if dash is not None:
            dash.close()
    res.extra.update(task.get("extra") or {})
    if task.get("overrides") is not None:
        res.extra["overrides"] = list(task["overrides"])
    doc = write_outputs(res, dest, plots=bool(task.get("plots")))
    return {"doc": doc, "wall_s": time.perf_counter() - t0}
