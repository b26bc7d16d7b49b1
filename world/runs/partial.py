"""Nothing lost on interruption: a run stopped by Ctrl-C, SIGTERM, a failed agent or a world
error still writes metrics.json and timeseries.csv for the steps it recorded, marked
``"complete": false`` with the ``reason`` (docs/metrics.md).

``Capture`` is an observer that both engines bind to the RunResult they fill
(``RunResult.__post_init__`` calls ``bind_result``), so whoever started the run holds the partial
result however the run ends.

``stop_on_signals`` turns SIGINT and SIGTERM into a stop *request*: the handler never raises
where the signal lands (a KeyboardInterrupt raised inside a numba dispatcher comes back as
``SystemError: CPUDispatcher(...) returned a result with an exception set``). It sets
``Capture.stop_requested``; the engines' progress reports, wrapped by ``Capture.checked``, raise
KeyboardInterrupt at the next report (between two steps, or between two start-up checks). In an
asyncio loop (the processes engine) the handler instead asks the loop to raise it, from the
loop's own machinery, which then cancels every task (their ``finally`` blocks stop the agents).
A second signal stops at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterator, NoReturn

from world.runs.output import write_outputs
from world.sim.metrics import Recorder
from world.sim.record import Frame, RunResult, make_recorder

__all__ = ["Capture", "stop_on_signals", "exit_now", "write_partial", "save_partial", "interruption_reason"]


class Capture:
    """An observer holding the RunResult of the run it observes (None before the run starts)."""

    def __init__(self) -> None:
        self.res: RunResult | None = None
        self.started = time.perf_counter()
        self.frames = 0
        self.signal: str | None = None
        """The signal that stopped the run (set by ``stop_on_signals``'s handler)."""
        self.stop_requested = False
        """A signal asked the run to stop; the next checked report raises KeyboardInterrupt."""
        self.polling = False
        """Some engine report is ``checked``: the handler may leave the raising to it."""

    def bind_result(self, res: RunResult) -> None:
        self.res, self.started = res, time.perf_counter()

    def __call__(self, frame: Frame) -> None:
        self.frames += 1

    def checked(self, inner: Callable[[int, int], Any] | None = None) -> Callable[[int, int], None]:
        """A progress report (``(done, total)``, as the engines make them: every step, every
        start-up check) that first raises KeyboardInterrupt if a stop was requested, then passes
        the report to ``inner``. The engines call it between steps, in plain Python."""
        self.polling = True

        def report(done: int, total: int) -> None:
            if self.stop_requested:
                raise KeyboardInterrupt
            if inner is not None:
                inner(done, total)

        return report


def _interrupt() -> None:
    raise KeyboardInterrupt


def exit_now(code: int) -> NoReturn:
    """End an interrupted process once its results are written, its children reaped and its
    sessions closed, without the interpreter's teardown: unloading numba, Rerun, matplotlib, dask
    and the rest took 1.8-2.3 s at load 27 on 2 cores, which alone broke "Ctrl-C ends the run
    within ~2 s". Only for the process's own entry point (never inside a test's process)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


@contextlib.contextmanager
def stop_on_signals(capture: Capture) -> Iterator[None]:
    """While inside: SIGINT and SIGTERM request a stop (module docstring) and ``capture.signal``
    says which signal it was. A SIGINT that is ignored (a background job) stays ignored. Main
    thread only (else a no-op)."""

    def on_signal(signum: int, _frame) -> None:
        if capture.stop_requested:
            raise KeyboardInterrupt  # a second signal: at once, wherever it lands
        capture.signal = "SIGTERM" if signum == signal.SIGTERM else "SIGINT"
        capture.stop_requested = True
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            loop = None
        if loop is not None:
            loop.call_soon_threadsafe(_interrupt)
        elif not capture.polling:
            raise KeyboardInterrupt  # nothing checks: Python code of the start, no compiled step

    old: dict[int, Any] = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            if sig == signal.SIGINT and signal.getsignal(sig) == signal.SIG_IGN:
                continue
            old[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread
            break
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def interruption_reason(exc: BaseException, capture: Capture | None = None) -> str:
    """One line saying why the run stopped."""
    if isinstance(exc, KeyboardInterrupt):
        sig = capture.signal if capture is not None and capture.signal else "SIGINT"
        return f"interrupted ({sig})" if sig == "SIGINT" else f"terminated ({sig})"
    text = str(exc).strip().splitlines()[0].rstrip(":") if str(exc).strip() else type(exc).__name__
    return f"{type(exc).__name__}: {text}" if not isinstance(exc, RuntimeError) else text


def _steps_done(res: RunResult) -> int:
    rows = res.recorder.rows
    return int(rows[-1]["step"]) if rows else 0


def write_partial(capture: Capture, out: Path, reason: str, sc=None, engine: str = "") -> dict[str, Any] | None:
    """Write metrics.json and timeseries.csv of the steps recorded so far, marked incomplete.
    Returns the metrics document (None if even that failed: the reason is printed)."""
    res = capture.res
    if res is None:  # the run never started (e.g. the agents did not come up): an empty result
        if sc is None:
            return None
        res = RunResult(scenario=sc, engine=engine, wall_s=0.0, recorder=make_recorder(sc))
    assert isinstance(res.recorder, Recorder)
    res.extra["complete"] = False
    res.extra["reason"] = reason
    res.extra["steps_done"] = _steps_done(res)
    if not res.wall_s:
        res.wall_s = time.perf_counter() - capture.started
    if res.final_q is None and res.positions:
        res.final_q = res.positions[-1]
    try:
        return write_outputs(res, out, plots=False)
    except Exception as exc:  # never hide the original reason behind an output error
        print(f"swarm: could not write the partial results to {out}: {exc}", file=sys.stderr)
        return None


def save_partial(capture: Capture, out: Path, exc: BaseException, sc, engine: str, prog: str) -> dict[str, Any] | None:
    """The one partial-results path of every run (``swarm run``, ``swarm-world --out``): write the
    steps recorded so far, marked incomplete with the reason, and say so in one stderr line."""
    reason = interruption_reason(exc, capture)
    doc = write_partial(capture, out, reason, sc, engine)
    if doc is not None:
        print(f"{prog}: {reason}: partial results of {doc['steps_done']}/{sc.sim.steps} steps in {out}/ "
              f"(metrics.json \"complete\": false)", file=sys.stderr)
    return doc
