"""Nothing lost on interruption: `swarm run` stopped by SIGINT or SIGTERM mid-run (real
processes) writes metrics.json and timeseries.csv of the steps done, marked incomplete, says so
in one stderr line and exits 130 / 143; a complete run says ``"complete": true``."""

from __future__ import annotations

import csv
import json
import re
import signal
import sys
import time

import pytest

from tests.conftest import ChildProc
from world.engines.spawn import AGENT_NAME, descendants

pytestmark = [pytest.mark.integration, pytest.mark.timeout(240)]

STEP = re.compile(r"(\d+)/(\d+) \[")


class _Swarm(ChildProc):
    """`swarm run ...` as a child process; its progress bar read from stderr as it comes."""

    def __init__(self, *args: str) -> None:
        super().__init__(sys.executable, "-m", "world.cli.swarm", "run", *args)

    def step(self) -> int:
        found = STEP.findall(self.text)
        return int(found[-1][0]) if found else 0

    def wait_for_step(self, k: int, timeout_s: float = 150.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.step() < k:
            assert self.pr.poll() is None, f"swarm run ended early: {self.text[-2000:]}"
            assert time.monotonic() < deadline, f"no step {k} within {timeout_s} s: {self.text[-2000:]}"
            time.sleep(0.2)

    def stop(self, sig: signal.Signals, timeout_s: float = 60.0) -> tuple[int, str]:
        import subprocess

        self.pr.send_signal(sig)
        try:
            return self.finish(timeout_s), self.text
        except subprocess.TimeoutExpired:
            raise AssertionError(f"swarm run still running {timeout_s:.0f} s after {sig.name}; its stderr:\n"
                                 f"{self.text[-3000:]}") from None


def _check_partial(out, rc: int, err: str, want_rc: int, reason: str, min_steps: int, record_every: int) -> dict:
    assert rc == want_rc, err[-2000:]
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if "partial results" in ln]
    assert len(lines) == 1, err[-2000:]
    assert reason in lines[0] and str(out) in lines[0]
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["complete"] is False and doc["reason"].startswith(reason)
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


def _startup_doc(out) -> dict:
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["complete"] is False and doc["steps_done"] == 0
    assert doc["summary"]["com_error_mean"] is None and doc["summary"]["collisions"] == 0
    return doc


@pytest.mark.parametrize("sig, rc, reason", [(signal.SIGINT, 130, "interrupted (SIGINT)"),
                                             (signal.SIGTERM, 143, "terminated (SIGTERM)")])
def test_a_run_interrupted_while_its_agents_start_writes_0_steps_and_ends_promptly(tmp_path, sig, rc, reason):
    """Issue 26: a signal while the agents came up gave 'could not write the partial results: list
    index out of range', no metrics.json, and ~15 s to exit (the agents' 10 s goodbye, then 0.1 s
    each to reap). Measured after the fix: 1.6 s from SIGTERM to exit with 30 agents at load 27."""
    out = tmp_path / "run"
    sw = _Swarm("ch2_sine", "--engine", "processes", "--set", "swarm.n=6", "--set", "swarm.box_max_m=[16.0, 16.0]",
                "--set", "process.startup_timeout_s=300", "--out", str(out), "--no-plots")
    sw.wait_for("starting 6 agents", 150)
    t0 = time.monotonic()
    code, err = sw.stop(sig)
    took = time.monotonic() - t0
    assert code == rc, err[-2000:]
    assert took < 10, f"{took:.1f} s from {sig.name} to exit"
    assert "Traceback" not in err and "could not write" not in err, err[-2000:]
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if "partial results" in ln]
    assert len(lines) == 1 and reason in lines[0] and "0/" in lines[0], err[-2000:]
    assert _startup_doc(out)["reason"] == reason


def test_an_agent_killed_during_start_up_fails_the_run_with_0_steps_recorded(tmp_path, monkeypatch):
    import os

    # The kill must land before the agent is up: an agent forked from the fork server (the default)
    # is up in a fraction of a second, one started as its own interpreter takes seconds.
    monkeypatch.setenv("SWARM_AGENT_START", "exec")
    out = tmp_path / "run"
    sw = _Swarm("ch2_sine", "--engine", "processes", "--set", "swarm.n=6", "--set", "swarm.box_max_m=[16.0, 16.0]",
                "--set", "process.startup_timeout_s=300", "--out", str(out), "--no-plots")
    deadline, agents = time.monotonic() + 150, []
    while not agents:  # the first agent process, killed before it can have come up (imports take seconds)
        assert time.monotonic() < deadline and sw.pr.poll() is None, sw.text[-2000:]
        agents = _agents(sw.pr.pid)
        time.sleep(0.05)
    os.kill(agents[0], signal.SIGKILL)
    code = sw.finish(120)
    assert code == 1, sw.text[-2000:]
    assert "Traceback" not in sw.text and "could not write" not in sw.text, sw.text[-2000:]
    doc = _startup_doc(out)
    assert re.fullmatch(r"agent process for ids [\d,-]+ exited with status -9 during start-up", doc["reason"]), \
        doc["reason"]


def _agents(pid: int) -> list[int]:
    """The agent processes below ``pid``: forked by its fork server (named swarm-agent) or, with
    SWARM_AGENT_START=exec, its own ``python -m agent.cli`` children."""
    out = []
    for p in descendants(pid):
        try:
            if (open(f"/proc/{p}/comm", "rb").read().strip() == AGENT_NAME
                    or b"agent.cli" in open(f"/proc/{p}/cmdline", "rb").read()):
                out.append(p)
        except OSError:
            continue
    return out


def test_complete_run_says_complete(tmp_path):
    out = tmp_path / "run"
    sw = _Swarm("ch2_sine", "--set", "sim.steps=200", "--set", "swarm.n=10", "--out", str(out), "--no-plots",
                "--quiet")
    assert sw.finish(120) == 0, sw.text
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["complete"] is True and "reason" not in doc and "steps_done" not in doc


def test_a_run_whose_agents_all_die_fails_with_partial_results_and_the_deaths(tmp_path):
    out = tmp_path / "run"
    sw = _Swarm("ch2_sine", "--engine", "processes", "--set", "sim.steps=400", "--set", "swarm.n=4",
                "--set", "swarm.box_max_m=[16.0, 16.0]", "--agents-per-process", "2", "--set",
                'faults=[{kind = "kill", at_s = 0.1, fraction = 1.0}]', "--out", str(out), "--no-plots", "--quiet")
    code = sw.finish(180)
    reason = "every agent is gone at tick 50 (t = 0.100 s): 4 of 4 agents died during the run"
    doc = _check_partial(out, code, sw.text, 1, "", 50, 10)
    assert doc["reason"].startswith(reason)
    assert f"swarm: error: {reason}" in sw.text
    assert [d["id"] for d in doc["deaths"]] == [0, 1, 2, 3]
    assert all("SIGKILL" in d["cause"] for d in doc["deaths"])
    assert doc["faults"]["survivors"] == 0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_agents_die_with_a_launcher_killed_by_sigkill(tmp_path):
    """kill -9 of `swarm run` (nothing of it can clean up) still leaves no agent process behind."""
    import os

    sw = _Swarm("ch2_sine", "--engine", "processes", "--set", "sim.steps=100000000", "--set", "swarm.n=4",
                "--set", "swarm.box_max_m=[16.0, 16.0]", "--agents-per-process", "2", "--out",
                str(tmp_path / "run"), "--no-plots")
    sw.wait_for_step(20)
    agents = _agents(sw.pr.pid)
    assert len(agents) == 2, sw.text[-2000:]
    sw.pr.kill()
    sw.finish(30)
    deadline = time.monotonic() + 60
    alive = agents
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [p for p in agents if os.path.exists(f"/proc/{p}") and
                 open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
    assert not alive, f"agent processes {alive} outlived their launcher"
