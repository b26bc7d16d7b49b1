"""world/runs/cluster.py without a cluster: the flags' one-line errors, the serial path's outcomes and
progress lines, and the refusal of workers that would not reproduce a serial run."""

from __future__ import annotations

import pytest

from world.runs.cluster import (ClusterError, VersionMismatch, Where, _check_workers, _guarded, _versions, failure_summary,
                           run_tasks)
from world.scenario import ScenarioError


@pytest.mark.parametrize("where, message", [
    (Where(workers=0), "--workers: must be >= 1"),
    (Where(cluster="127.0.0.1:8786"), "expected tcp://HOST:PORT"),
    (Where(cluster="tcp://host"), "expected tcp://HOST:PORT"),
    (Where(cluster="tcp://h:8786", serial=True), "choose one"),
    (Where(cluster="tcp://h:8786", workers=4), "--workers sizes the local cluster"),
])
def test_bad_flags_fail_on_one_line(where, message):
    with pytest.raises(ScenarioError, match=message):
        where.check()


def test_where_runs_in_process_when_asked_or_when_one_worker_or_one_task():
    assert Where(serial=True).in_process(5) and Where(workers=1).in_process(5) and Where().in_process(1)
    assert not Where().in_process(2) and not Where(cluster="tcp://h:1").in_process(1)


def _half(x: int) -> float:
    if x == 3:
        raise ValueError("odd one\nsecond line")
    return x / 2


def test_serial_runs_keep_the_others_around_a_failure_and_say_each_on_a_line():
    lines: list[str] = []
    outs = run_tasks(_half, [2, 3, 4], ["x=2", "x=3", "x=4"], Where(serial=True), "demo", say=lines.append)
    assert [(o.label, o.value, o.error) for o in outs] == [("x=2", 1.0, None), ("x=3", None, "ValueError: odd one"),
                                                           ("x=4", 2.0, None)]
    assert lines[0] == "demo: 3 runs one after the other in this process"
    assert lines[1].startswith("demo [1/3] done   x=2 (") and "ETA" in lines[1]
    assert lines[2].startswith("demo [2/3] FAILED x=3: ValueError: odd one (")
    quiet: list[str] = []
    run_tasks(_half, [2, 3], ["x=2", "x=3"], Where(serial=True), "demo", quiet=True, say=quiet.append)
    assert len(quiet) == 1 and "FAILED x=3" in quiet[0]  # failures are shown even when quiet
    assert failure_summary("swarm sweep", 3, [("x=3", "ValueError: odd one")]) == \
        "swarm sweep: 1 of 3 runs failed (the other 2 are kept): x=3: ValueError: odd one"


class _FakeClient:
    def __init__(self, reply):
        self.reply = reply

    def wait_for_workers(self, n, timeout=None):
        if not self.reply:
            raise TimeoutError

    def run(self, fn, on_error="raise"):
        assert on_error == "return"
        return self.reply


def test_workers_with_other_code_or_versions_or_none_are_refused():
    mine = _versions()
    gone = {"tcp://10.0.0.9:4000": OSError("Timed out trying to connect")}  # restarting: skipped
    assert _check_workers(_FakeClient({"tcp://10.0.0.2:4000": mine, "tcp://10.0.0.3:4000": mine, **gone})) == 2
    with pytest.raises(ClusterError, match=r"worker tcp://10.0.0.3:4000 runs other versions: numpy 1.0 \(here "):
        _check_workers(_FakeClient({"tcp://10.0.0.2:4000": mine, "tcp://10.0.0.3:4000": {**mine, "numpy": "1.0"}}))
    with pytest.raises(ClusterError, match="swarmsense code 0123"):
        _check_workers(_FakeClient({"tcp://10.0.0.2:4000": {**mine, "swarmsense code": "0123"}}))
    with pytest.raises(ClusterError, match=r"worker tcp://10.0.0.2:4000 cannot run swarmsense "
                                           r"\(ModuleNotFoundError: No module named 'world'\)"):
        _check_workers(_FakeClient({"tcp://10.0.0.2:4000": ModuleNotFoundError("No module named 'world'")}))
    with pytest.raises(ClusterError, match="no workers after 30 s"):
        _check_workers(_FakeClient({}))
    with pytest.raises(ClusterError, match="no workers"):
        _check_workers(_FakeClient(gone))


def test_a_task_refuses_to_run_on_other_versions():
    """What a worker that joins after the check does with a task (world/runs/cluster.py _guarded)."""
    assert _guarded(_half, _versions(), 4) == 2.0
    with pytest.raises(VersionMismatch, match=r"this worker runs other versions: numpy .* \(here 0.0\)"):
        _guarded(_half, {**_versions(), "numpy": "0.0"}, 4)


def test_a_tls_scheduler_without_client_certificates_fails_on_one_line(monkeypatch):
    for k in ("CA_FILE", "CLIENT__CERT", "CLIENT__KEY"):
        monkeypatch.delenv(f"DASK_DISTRIBUTED__COMM__TLS__{k}", raising=False)
    with pytest.raises(ScenarioError, match=r"^--cluster tls://127.0.0.1:1: TLS needs DASK_DISTRIBUTED__COMM__TLS__CA_FILE"):
        run_tasks(_half, [1, 2], ["a", "b"], Where(cluster="tls://127.0.0.1:1"), "t", say=lambda m: None)
