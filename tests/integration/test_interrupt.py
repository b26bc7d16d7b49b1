"""Nothing lost on interruption: `swarm run` stopped by SIGINT or SIGTERM mid-run (real
processes) writes metrics.json and timeseries.csv of the steps done, marked incomplete, says so
in one stderr line and exits 130 / 143; a complete run says ``"complete": true``."""

from __future__ import annotations

import csv
import json
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

STEP = re.compile(r"(\d+)/(\d+) \[")


class _Swarm:
    """`swarm run ...` as a child process whose stderr (the progress bar) is read as it comes."""

    def __init__(self, *args: str) -> None:
        self.pr = subprocess.Popen([sys.executable, "-m", "world.cli", "run", *args], stdout=subprocess.PIPE,
                                   stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
        self.err = b""
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while chunk := self.pr.stderr.read1(4096):
            self.err += chunk

    def step(self) -> int:
        found = STEP.findall(self.err.decode(errors="replace"))
        return int(found[-1][0]) if found else 0

    def wait_for_step(self, k: int, timeout_s: float = 150.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.step() < k:
            assert self.pr.poll() is None, f"swarm run ended early: {self.err.decode()[-2000:]}"
            assert time.monotonic() < deadline, f"no step {k} within {timeout_s} s: {self.err.decode()[-2000:]}"
            time.sleep(0.2)

    def stop(self, sig: signal.Signals, timeout_s: float = 60.0) -> tuple[int, str]:
        self.pr.send_signal(sig)
        try:
            self.pr.wait(timeout=timeout_s)
        finally:
            if self.pr.poll() is None:
                self.pr.kill()
        self._reader.join(5)
        return self.pr.returncode, self.err.decode(errors="replace")


def _check_partial(out, rc: int, err: str, want_rc: int, reason: str, min_steps: int, record_every: int) -> dict:
    assert rc == want_rc, err[-2000:]
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if "partial results" in ln]
    assert len(lines) == 1, err[-2000:]
    assert reason in lines[0] and str(out) in lines[0]
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["complete"] is False and doc["reason"] == reason
    assert doc["steps_done"] >= min_steps
    with (out / "timeseries.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert int(rows[-1]["step"]) == doc["steps_done"]
    assert len(rows) == doc["steps_done"] // record_every + 1
    assert doc["summary"]["com_error_mean"] is not None
    return doc


@pytest.mark.parametrize("sig, rc, reason", [(signal.SIGINT, 130, "interrupted (SIGINT)"),
                                             (signal.SIGTERM, 143, "terminated (SIGTERM)")])
def test_batch_run_interrupted_keeps_its_steps(tmp_path, sig, rc, reason):
    out = tmp_path / "run"
    sw = _Swarm("ch2_sine", "--set", "sim.steps=100000000", "--set", "swarm.n=30", "--out", str(out), "--no-plots")
    sw.wait_for_step(2000)
    code, err = sw.stop(sig)
    _check_partial(out, code, err, rc, reason, 2000, 10)


@pytest.mark.parametrize("sig, rc, reason", [(signal.SIGINT, 130, "interrupted (SIGINT)"),
                                             (signal.SIGTERM, 143, "terminated (SIGTERM)")])
def test_processes_run_interrupted_keeps_its_steps(tmp_path, sig, rc, reason):
    out = tmp_path / "run"
    sw = _Swarm("ch2_sine", "--engine", "processes", "--set", "sim.steps=100000000", "--set", "swarm.n=8",
                "--set", "swarm.box_max_m=[16.0, 16.0]", "--agents-per-process", "4", "--out", str(out),
                "--no-plots")
    sw.wait_for_step(40)
    t0 = time.monotonic()
    code, err = sw.stop(sig)
    assert time.monotonic() - t0 < 30, "the agents were not stopped promptly"
    _check_partial(out, code, err, rc, reason, 30, 10)


def test_complete_run_says_complete(tmp_path):
    out = tmp_path / "run"
    sw = _Swarm("ch2_sine", "--set", "sim.steps=200", "--set", "swarm.n=10", "--out", str(out), "--no-plots",
                "--quiet")
    assert sw.pr.wait(timeout=120) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["complete"] is True and "reason" not in doc and "steps_done" not in doc
