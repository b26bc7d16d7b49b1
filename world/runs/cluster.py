"""Independent runs (the grid points of ``swarm sweep``, the runs of ``swarm run --repeat``) in
this process or on a Dask cluster (``dask.distributed``), with one progress line per finished run.

Where they run (``Where``):

* ``serial`` (``--serial`` or ``--workers 1``): one after the other in this process; Dask is
  not imported.
* a local cluster (the default): ``LocalCluster`` on 127.0.0.1 only (scheduler, workers,
  nannies and the scheduler's HTTP port all bind to loopback, the HTTP port a free one),
  one single-threaded worker process per core (``--workers W`` to choose).
* an existing scheduler (``--cluster tcp://HOST:8786``): its workers, on any machines
  (docs/deployment.md, "Sweeps on many machines").

A task is a module-level function of one picklable payload. Callers ship the *resolved*
scenario (``msgspec.msgpack.encode(Scenario)``) in the payload, never a path: a worker on
another machine has no scenario files of ours. Before the first task, every worker reports
its Python, numpy and scipy versions and a fingerprint of its swarmsense code; a worker that
differs from this process is refused with its address and the difference, because its
numbers would not be the serial run's to the last bit.

A task that raises, or whose worker dies (``KilledWorker`` after Dask's retries on other
workers), becomes a failed ``Outcome`` with its cause; the others run on.
"""

from __future__ import annotations

import functools
import hashlib
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence
from world.scenario import ScenarioError

__all__ = ["Where", "Outcome", "ClusterError", "run_tasks", "code_fingerprint", "machine_workers",
           "failure_summary", "folder_files", "write_files"]


class ClusterError(RuntimeError):
    """The cluster cannot be used (scheduler unreachable, a worker without our code or with other
    versions). ``swarm`` prints it on one line and exits 1."""


@dataclass(frozen=True)
class Where:
    cluster: str | None = None
    """Scheduler address (``tcp://HOST:8786``, ``tls://...``); None: a local cluster."""
    workers: int | None = None
    """Local cluster size; None: one worker per core of this machine."""
    serial: bool = False
    """Run in this process, one after the other."""

    def check(self) -> None:
        """One-line errors (exit 2) for bad flags."""

        if self.workers is not None and self.workers < 1:
            raise ScenarioError("--workers: must be >= 1")
        if self.cluster is not None:
            if self.serial:
                raise ScenarioError("--cluster and --serial: choose one")
            if self.workers is not None:
                raise ScenarioError("--workers sizes the local cluster; the workers of --cluster are the "
                                    "scheduler's (start them with `dask worker`)")
            if not self.cluster.startswith(("tcp://", "tls://")) or ":" not in self.cluster.split("://", 1)[1]:
                raise ScenarioError(f"--cluster {self.cluster!r}: expected tcp://HOST:PORT or tls://HOST:PORT "
                                    "(the scheduler's address)")

    def in_process(self, tasks: int) -> bool:
        return self.cluster is None and (self.serial or self.workers == 1 or tasks <= 1)


@dataclass
class Outcome:
    label: str
    value: Any = None
    error: str | None = None
    """``Type: message`` of what failed, None when the task returned ``value``."""

    @property
    def ok(self) -> bool:
        return self.error is None


def machine_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def code_fingerprint() -> str:
    """sha1 over the source of agent/ and world/ (paths and bytes, sorted): equal on two machines
    when they run the same swarmsense code."""
    h = hashlib.sha1()
    root = Path(__file__).resolve().parent.parent
    for pkg in ("agent", "world"):
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:12]


@functools.cache
def _versions() -> dict[str, str]:
    """What makes a run's numbers (Python, numpy, scipy, our code), once per process."""
    import numpy
    import scipy

    return {"python": sys.version.split()[0], "numpy": numpy.__version__, "scipy": scipy.__version__,
            "swarmsense code": code_fingerprint()}


class VersionMismatch(RuntimeError):
    """A worker's versions are not the client's (its results would not be the serial run's)."""


def _differences(theirs: dict[str, str], mine: dict[str, str]) -> str:
    return ", ".join(f"{k} {theirs.get(k)} (here {mine[k]})" for k in mine if theirs.get(k) != mine[k])


def _guarded(fn: Callable[[Any], Any], want: dict[str, str], payload: Any) -> Any:
    """The task as a worker runs it: refuse to compute on other versions (a worker that joined
    after the check at the start, world/runs/cluster.py docstring)."""
    diff = _differences(_versions(), want)
    if diff:
        raise VersionMismatch(f"this worker runs other versions: {diff}")
    return fn(payload)


def _describe(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


class _Progress:
    """One line per finished run on stderr: count, what, wall time so far and an ETA.
    Failures are always shown; ``quiet`` hides the others."""

    def __init__(self, what: str, total: int, quiet: bool, say: Callable[[str], None]) -> None:
        self.what, self.total, self.quiet, self.say = what, total, quiet, say
        self.done = 0
        self.t0 = time.perf_counter()

    def start(self, where: str) -> None:
        """The runs start now (after the cluster came up): the clock of the ETA."""
        if not self.quiet:
            self.say(f"{self.what}: {self.total} runs {where}")
        self.t0 = time.perf_counter()

    def __call__(self, out: Outcome) -> None:
        self.done += 1
        if out.ok and self.quiet:
            return
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done)
        status = "done  " if out.ok else "FAILED"
        tail = "" if out.ok else f": {out.error}"
        self.say(f"{self.what} [{self.done:{len(str(self.total))}d}/{self.total}] {status} {out.label}{tail} "
                 f"({el:.1f} s, ETA {eta:.0f} s)")


def _serial(fn: Callable[[Any], Any], payloads: Sequence[Any], labels: Sequence[str], bar: _Progress) -> list[Outcome]:
    bar.start("one after the other in this process")
    outs = []
    for payload, label in zip(payloads, labels):
        try:
            out = Outcome(label, value=fn(payload))
        except Exception as exc:  # noqa: BLE001 - any failure of one run is that run's outcome
            out = Outcome(label, error=_describe(exc))
        outs.append(out)
        bar(out)
    return outs


def _client(where: Where, n_tasks: int):
    """(client, cluster or None): a connected ``distributed.Client``."""
    import logging

    from distributed import Client, LocalCluster

    if where.cluster is not None:
        import dask


        if where.cluster.startswith("tls://") and not all(
                dask.config.get(f"distributed.comm.tls.{k}", None) for k in ("ca-file", "client.cert", "client.key")):
            raise ScenarioError(f"--cluster {where.cluster}: TLS needs DASK_DISTRIBUTED__COMM__TLS__CA_FILE, "
                                "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT and DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY "
                                "(docs/deployment.md)")
        try:
            return Client(where.cluster, timeout=10), None
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"--cluster {where.cluster}: cannot reach the scheduler ({_describe(exc)})") from None
    n = min(where.workers or machine_workers(), n_tasks)
    cluster = LocalCluster(host="127.0.0.1", n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address="127.0.0.1:0", silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


def _check_workers(client, wait_s: float = 30.0) -> int:
    """Refuse workers whose numbers would differ from this process's (see the module docstring).
    -> how many workers there are."""
    try:
        client.wait_for_workers(1, timeout=wait_s)
    except (OSError, TimeoutError):
        raise ClusterError(f"the cluster has no workers after {wait_s:.0f} s (start some with "
                           "`dask worker tcp://SCHEDULER:8786`)") from None
    mine = _versions()
    theirs = client.run(_versions, on_error="return")
    alive = 0
    for addr, v in theirs.items():
        if isinstance(v, (ImportError, AttributeError)):  # no world.runs.cluster (or an old one) on that machine
            raise ClusterError(f"worker {addr} cannot run swarmsense ({_describe(v)}): install the same "
                               "swarmsense (pip install) on every worker machine")
        if isinstance(v, BaseException):  # it went away meanwhile (a restart): its tasks go elsewhere
            continue
        diff = _differences(v, mine)
        if diff:
            raise ClusterError(f"worker {addr} runs other versions: {diff}; its results would not match a "
                               "serial run, install the same swarmsense, numpy and scipy everywhere")
        alive += 1
    if not alive:
        raise ClusterError("the cluster has no workers (start some with `dask worker tcp://SCHEDULER:8786`)")
    return alive


def _on_dask(fn: Callable[[Any], Any], payloads: Sequence[Any], labels: Sequence[str], where: Where,
             bar: _Progress) -> list[Outcome]:
    from distributed import as_completed

    client, cluster = _client(where, len(payloads))
    try:
        n = _check_workers(client)
        place = f"on the Dask scheduler {where.cluster}" if where.cluster else "on a local Dask cluster (127.0.0.1)"
        bar.start(f"{place}, {n} worker(s)")
        want = _versions()
        futures = [client.submit(_guarded, fn, want, p, pure=False, key=f"swarmsense-{i}-{os.urandom(4).hex()}")
                   for i, p in enumerate(payloads)]
        index = {f.key: i for i, f in enumerate(futures)}
        outs: list[Outcome | None] = [None] * len(futures)
        try:
            for fut in as_completed(futures):
                i = index[fut.key]
                if fut.status == "finished":
                    out = Outcome(labels[i], value=fut.result())
                else:
                    try:
                        out = Outcome(labels[i], error=_describe(fut.exception()))
                    except Exception as exc:  # noqa: BLE001 - cancelled: the scheduler dropped it
                        out = Outcome(labels[i], error=f"{fut.status} ({_describe(exc)})")
                fut.release()
                outs[i] = out
                bar(out)
        except BaseException:
            client.cancel(futures)
            raise
        return outs  # type: ignore[return-value]
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_tasks(fn: Callable[[Any], Any], payloads: Sequence[Any], labels: Sequence[str], where: Where,
              what: str, quiet: bool = False, say: Callable[[str], None] | None = None) -> list[Outcome]:
    """``fn(payload)`` for every payload, in order of ``payloads``; ``labels`` name them in the
    progress lines. ``fn`` must be importable on the workers (a module-level function)."""
    where.check()
    bar = _Progress(what, len(payloads), quiet, say or (lambda m: print(m, file=sys.stderr, flush=True)))
    if where.in_process(len(payloads)):
        return _serial(fn, payloads, labels, bar)
    return _on_dask(fn, payloads, labels, where, bar)


def folder_files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` as {relative path: bytes}: how a task on a worker sends the run
    folder it wrote back to the caller (a worker's disk is not the caller's)."""
    return {str(f.relative_to(folder)): f.read_bytes() for f in sorted(folder.rglob("*")) if f.is_file()}


def write_files(files: dict[str, bytes], dest: Path) -> None:
    """The other end of ``folder_files``: write them under ``dest``."""
    for rel, data in files.items():
        (dest / rel).parent.mkdir(parents=True, exist_ok=True)
        (dest / rel).write_bytes(data)


def failure_summary(verb: str, total: int, failed: Sequence[tuple[str, str]]) -> str:
    """One line: how many of ``total`` runs failed, and each (label, cause)."""
    listed = "; ".join(f"{label}: {error}" for label, error in failed[:5])
    more = f"; and {len(failed) - 5} more" if len(failed) > 5 else ""
    return f"{verb}: {len(failed)} of {total} runs failed (the other {total - len(failed)} are kept): {listed}{more}"
