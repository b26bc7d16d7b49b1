"""Nothing lost on interruption: a run stopped by Ctrl-C, SIGTERM, a failed agent or a world
error still writes metrics.json and timeseries.csv for the steps it recorded, marked
``"complete": false`` with the ``reason`` (docs/metrics.md).

``Capture`` is an observer that both engines bind to the RunResult they fill
(``RunResult.__post_init__`` calls ``bind_result``), so whoever started the run holds the partial
result however the run ends. ``sigterm_as_sigint`` makes SIGTERM take Ctrl-C's path (the
processes engine then stops its agents and reaps them the same way).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import time
from pathlib import Path
from typing import Any, Iterator

from world.runs.output import write_outputs
from world.sim.metrics import Recorder
from world.sim.record import Frame, RunResult, make_recorder

__all__ = ["Capture", "sigterm_as_sigint", "write_partial", "save_partial", "interruption_reason"]


class Capture:
    """An observer holding the RunResult of the run it observes (None before the run starts)."""

    def __init__(self) -> None:
        self.res: RunResult | None = None
        self.started = time.perf_counter()
        self.frames = 0
        self.signal: str | None = None
        """The signal that stopped the run (set by ``sigterm_as_sigint``'s handler)."""

    def bind_result(self, res: RunResult) -> None:
        self.res, self.started = res, time.perf_counter()

    def __call__(self, frame: Frame) -> None:
        self.frames += 1


@contextlib.contextmanager
def sigterm_as_sigint(capture: Capture | None = None) -> Iterator[None]:
    """While inside: SIGTERM raises SIGINT (Ctrl-C's path: KeyboardInterrupt, asyncio's cancel),
    and ``capture.signal`` says which signal it was. Main thread only (else a no-op)."""
    try:
        old = signal.getsignal(signal.SIGTERM)
    except ValueError:
        old = None

    def on_term(_signum, _frame) -> None:
        if capture is not None:
            capture.signal = "SIGTERM"
        if signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, signal.SIG_DFL, None):
            raise KeyboardInterrupt  # SIGINT ignored (a background job): no Ctrl-C path to take
        signal.raise_signal(signal.SIGINT)

    try:
        signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not the main thread
        old = None
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def interruption_reason(exc: BaseException, capture: Capture | None = None) -> str:
    """One line saying why the run stopped."""
    if isinstance(exc, KeyboardInterrupt):
        sig = capture.signal if capture is not None and capture.signal else "SIGINT"
        return f"interrupted ({sig})" if sig == "SIGINT" else f"terminated ({sig})"
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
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
