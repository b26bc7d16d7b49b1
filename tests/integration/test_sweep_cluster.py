"""`swarm sweep` and `swarm run --repeat` on Dask (world/runs/cluster.py): the same bytes as the serial
run, failed runs reported with their cause and the others kept, a killed worker's run too."""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path

import pytest

from world.cli.swarm import main
from world.runs.cluster import Where, run_tasks

pytestmark = pytest.mark.integration

TINY = ["swarm.n=8", "swarm.box_max_m=[20.0, 20.0]", "sim.steps=60"]


@pytest.fixture(scope="module")
def scheduler():
    """A 2-worker cluster on loopback standing for a scheduler on other machines; a task whose
    worker dies fails at once (no retry on the other worker); no work stealing (a task stays on
    the worker it was sent to)."""
    import logging

    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": 0, "distributed.scheduler.work-stealing": False}):
        cluster = LocalCluster(host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True,
                               dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def _sets(items):
    return [w for o in items for w in ("--set", o)]


def _runs_without_wall(path):
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert all(float(r.pop("wall_s")) > 0 for r in rows)
    return rows


def test_sweep_on_a_cluster_matches_the_serial_sweep_and_keeps_the_runs_around_a_failed_one(tmp_path, scheduler,
                                                                                             capsys):
    """noise.sigma = 1e300 passes validation and fails in the run (cKDTree on overflowed positions)."""
    args = ["sweep", "ch4_sine", "--grid", "noise.sigma=0,1,1e300", "--grid", "radio.loss=0,0.3", "--laws", "no_com",
            *_sets(TINY)]
    assert main([*args, "--cluster", scheduler, "--out", str(tmp_path / "dask")]) == 1
    err = capsys.readouterr().err
    assert "6 runs on the Dask scheduler tcp://127.0.0.1:" in err and "2 worker(s)" in err
    assert err.count(" done   no_com ") == 4 and err.count(" FAILED no_com noise.sigma=1e300 ") == 2
    assert "ETA" in err
    summary = [ln for ln in err.splitlines() if ln.startswith("swarm sweep: 2 of 6 runs failed (the other 4 are kept)")]
    assert len(summary) == 1 and "no_com noise.sigma=1e300 radio.loss=0 seed=1: ValueError: " in summary[0]
    assert main([*args, "--serial", "--quiet", "--out", str(tmp_path / "serial")]) == 1
    dask_dir, serial_dir = tmp_path / "dask", tmp_path / "serial"
    assert (dask_dir / "table.csv").read_bytes() == (serial_dir / "table.csv").read_bytes()
    assert (dask_dir / "failed.csv").read_bytes() == (serial_dir / "failed.csv").read_bytes()
    runs = _runs_without_wall(dask_dir / "runs.csv")
    assert runs == _runs_without_wall(serial_dir / "runs.csv")
    assert sorted((r["noise.sigma"], r["radio.loss"]) for r in runs) == [("0", "0"), ("0", "0.3"), ("1", "0"), ("1", "0.3")]
    with (dask_dir / "failed.csv").open() as fh:
        failed = list(csv.DictReader(fh))
    assert [(f["noise.sigma"], f["radio.loss"], f["seed"]) for f in failed] == [("1e300", "0", "1"), ("1e300", "0.3", "1")]
    assert all(f["error"].startswith("ValueError: ") for f in failed)
    with (dask_dir / "table.csv").open() as fh:
        table = {(r["noise.sigma"], r["radio.loss"]): r for r in csv.DictReader(fh)}
    assert table[("1e300", "0")]["runs"] == "0" and table[("1", "0.3")]["runs"] == "1"
    assert table[("0", "0")]["com_error_mean"] != table[("1", "0")]["com_error_mean"]  # the noise did act


def test_repeat_on_a_cluster_writes_the_serial_runs_bytes(tmp_path, scheduler, capsys):
    """Each run's files come back from its worker, and equal the serial run's."""
    args = ["run", "ch4_sine", "--repeat", "3", *_sets(TINY), "--set", "radio.loss=0.2"]
    assert main([*args, "--cluster", scheduler, "--out", str(tmp_path / "dask")]) == 0
    err = capsys.readouterr().err
    assert f"repeat seed: 3 runs on the Dask scheduler {scheduler}, 2 worker(s)" in err
    assert sorted(ln.split("] done   ")[1].split(" (")[0] for ln in err.splitlines() if "] done" in ln) == \
        ["seed=1", "seed=2", "seed=3"]
    assert main([*args, "--serial", "--quiet", "--out", str(tmp_path / "serial")]) == 0
    for i in range(3):
        a, b = tmp_path / "dask" / f"run-00{i}", tmp_path / "serial" / f"run-00{i}"
        assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()
        ma, mb = json.loads((a / "metrics.json").read_text()), json.loads((b / "metrics.json").read_text())
        assert ma.pop("wall_s") > 0 and mb.pop("wall_s") > 0
        assert json.dumps(ma) == json.dumps(mb) and ma["seed"] == 1 + i
        assert ma["provenance"]["overrides"] == [*TINY, "radio.loss=0.2", f"seed={1 + i}"]  # each run as made
        assert (a / "recording.rrd").stat().st_size > 1000
    agg = [json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("dask", "serial")]
    assert [a.pop("runs") for a in agg] == [[str(tmp_path / d / f"run-00{i}") for i in range(3)] for d in ("dask", "serial")]
    assert json.dumps(agg[0]) == json.dumps(agg[1]) and agg[0]["failed"] == [] and agg[0]["repeat"] == 3
    assert agg[0]["overrides"] == [*TINY, "radio.loss=0.2"]


def _where_am_i(_: int) -> tuple[str, str]:
    from distributed import get_worker

    w = get_worker()
    return w.address, w.scheduler.address


def test_the_default_local_cluster_listens_on_loopback_only():
    lines: list[str] = []
    outs = run_tasks(_where_am_i, [0, 1], ["a", "b"], Where(workers=2), "t", say=lines.append)
    assert lines[0] == "t: 2 runs on a local Dask cluster (127.0.0.1), 2 worker(s)"
    assert all(o.ok for o in outs)
    assert all(w.startswith("tcp://127.0.0.1:") and s.startswith("tcp://127.0.0.1:") for w, s in (o.value for o in outs))


def test_a_killed_worker_fails_its_run_only(scheduler):
    """A task that kills its worker process: that run fails with KilledWorker, the others finish
    (the nanny restarts the worker). The killer comes last: any task the scheduler sent to the
    same worker runs before it (with no retries, a task waiting there would die with it)."""
    def task(x: int) -> int:
        if x == 2:
            time.sleep(1.0)  # the others' results leave their workers first (a dead worker's results are lost)
            os._exit(3)
        return 10 * x

    lines: list[str] = []
    outs = run_tasks(task, [0, 1, 3, 2], ["a", "b", "d", "c"], Where(cluster=scheduler), "t", say=lines.append)
    assert [o.value for o in outs] == [0, 10, 30, None]
    assert [o.ok for o in outs] == [True, True, True, False]
    assert outs[3].error.startswith("KilledWorker: ")
    assert sum("FAILED c: KilledWorker" in ln for ln in lines) == 1 and len(lines) == 5  # start line + 4 runs


def test_processes_repeats_refuse_a_cluster(capsys):
    assert main(["run", "ch4_sine", "--engine", "processes", "--repeat", "2", "--cluster", "tcp://127.0.0.1:1"]) == 2
    assert "--engine processes repeats run one after the other" in capsys.readouterr().err


def _without_wall(path):
    """A run folder's file with its wall times taken out (they are the only thing that may differ)."""
    if path.name == "metrics.json":
        doc = json.loads(path.read_text())
        doc.pop("wall_s", None)
        return doc
    if path.name == "episodes.csv":
        with path.open() as fh:
            rows = list(csv.DictReader(fh))
        assert all(float(r.pop("episode_s")) > 0 for r in rows)
        return rows
    return path.read_bytes()


def test_reproduce_on_a_cluster_writes_what_the_serial_reproduce_writes(tmp_path, scheduler, capsys):
    """`swarm report --reproduce` hands each run (a batch run per seed, a learning history per seed) to
    the workers; the files that come back equal the serial run's, and the learning summary over the
    seeds is the same. recording.rrd holds its recording id and time, so it is only checked to exist."""
    from world.report.registry import CLAIMS
    from world.runs.cluster import Where
    from world.report.reproduce import reproduce

    specs = [*CLAIMS["C2.3"].runs, CLAIMS["C5.2"].runs[0]]
    a = reproduce(tmp_path / "serial", quick=True, specs=specs, seeds=2, quiet=True)
    b = reproduce(tmp_path / "dask", quick=True, specs=specs, seeds=2, where=Where(cluster=scheduler))
    err = capsys.readouterr().err
    assert "4 runs on the Dask scheduler" in err and err.count("] done   ") == 4
    assert [p.relative_to(tmp_path / "serial") for p in a] == [p.relative_to(tmp_path / "dask") for p in b] == \
        [Path("runs/ch2_free_space-single_com"), Path("runs/ch2_free_space-single_com/seed-1"),
         Path("runs/ch5_predator-predator_avoidance-independent")]
    files = sorted(p.relative_to(tmp_path / "serial") for p in (tmp_path / "serial").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "dask") for p in (tmp_path / "dask").rglob("*") if p.is_file())
    assert any(f.suffix == ".png" for f in files) and any(f.name == "episodes.csv" for f in files)
    for rel in files:
        if rel.suffix == ".rrd":
            assert (tmp_path / "dask" / rel).stat().st_size > 100_000
            continue
        assert _without_wall(tmp_path / "serial" / rel) == _without_wall(tmp_path / "dask" / rel), rel
    learning = json.loads((tmp_path / "dask" / "runs/ch5_predator-predator_avoidance-independent/metrics.json").read_text())
    assert learning["seeds"] == [1, 2] and set(learning["learning"]) == {"1", "2"}


def test_report_cluster_flags_go_with_reproduce(tmp_path, capsys):
    (tmp_path / "r").mkdir()
    assert main(["report", str(tmp_path / "r"), "--serial"]) == 2
    assert "--cluster, --workers and --serial go with --reproduce" in capsys.readouterr().err
