"""The processes engine: a Zenoh router, the world, and N agent nodes as OS processes.

Start-up is staggered (one agent process at a time, a short pause between them); every
agent announces itself with a liveliness token and the world waits for all of them. An
agent process that dies, or a swarm that does not come up in ``process.startup_timeout_s``,
is a clear error and everything started is torn down.
"""

from __future__ import annotations

import asyncio
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import msgspec

from agent.control import kernel
from world.engines.batch import RunResult
from world.engines.faults import FaultRunner, process_groups
from world.engines.server import StartupError, serve
from world.sim.radio import warm_link_edges
from world.net.router import Router
from world.scenario import Scenario
from world.to_agent import agent_config
from world.words import packing

__all__ = ["run_processes", "launch", "reap", "LaunchError", "free_port"]

STAGGER_S = 0.02
"""Pause between starting two agent processes."""


class LaunchError(RuntimeError):
    pass


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def reap(procs: list[subprocess.Popen], grace_s: float = 10.0, term_s: float = 3.0) -> None:
    """Let ``procs`` exit on their own for ``grace_s`` in all, then terminate the rest, then kill
    whatever still runs ``term_s`` later."""
    deadline = time.monotonic() + grace_s
    for pr in procs:
        try:
            pr.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pr.terminate()
    for pr in procs:
        try:
            pr.wait(timeout=term_s)
        except subprocess.TimeoutExpired:
            pr.kill()
            pr.wait()


def _groups(n: int, per: int, q=None) -> list[list[int]]:
    """Agent ids per OS process, ``per`` at most. With start positions ``q`` (n, dim): spatial
    groups (recursive bisection along the widest axis), so that the actors of a process listen to
    the same cells and its session receives each cell's messages once for all of them. By id
    (the old way) the actors of every process are scattered over the whole swarm: every process
    then hears nearly every agent's state each tick, a cost that grows with N per agent."""
    if q is None or per <= 1:
        return [list(range(a, min(a + per, n))) for a in range(0, n, per)]
    import numpy as np

    def split(idx: np.ndarray) -> list[list[int]]:
        if len(idx) <= per:
            return [sorted(idx.tolist())]
        cut = (-(-len(idx) // per) // 2) * per
        axis = int(np.argmax(np.ptp(q[idx], axis=0)))
        order = idx[np.argsort(q[idx, axis], kind="stable")]
        return split(order[:cut]) + split(order[cut:])

    return split(np.arange(n))


def _ids_arg(ids: list[int]) -> str:
    """``[0, 1, 2, 7, 9, 10]`` -> ``"0-2,7,9-10"`` (what ``swarm-agent --ids`` parses)."""
    runs: list[list[int]] = []
    for i in ids:
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ",".join(f"{a}-{b}" if b > a else f"{a}" for a, b in runs)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["SWARM_LAUNCHER_PID"] = str(os.getpid())  # agents die with the launcher (agent/cli.py)
    # Small Zenoh runtimes: many sessions share 2 cores (TECH-NOTES: ~10% faster lockstep).
    env.setdefault("ZENOH_RUNTIME", "(app: (worker_threads: 1), tx: (worker_threads: 1), rx: (worker_threads: 1))")
    env.setdefault("PYTHONUNBUFFERED", "1")
    if env.pop("PYTHONDONTWRITEBYTECODE", None) and "PYTHONPYCACHEPREFIX" not in env:
        # Without bytecode every agent process compiles every module again (~0.2 s of CPU each, 30 s
        # for 120 processes on 2 cores): keep the bytecode, but out of the source tree.
        env["PYTHONPYCACHEPREFIX"] = str(Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
                                         / "swarmsense" / "pycache")
    return env


def _lease_args(sc: Scenario) -> list[str]:
    return ["--lease-ms", str(sc.process.lease_ms)] if sc.process.lease_ms is not None else []


def run_processes(sc: Scenario, progress: Callable[[int, int], None] | None = None,
                  log: Callable[[str], None] | None = None, agents_per_process: int | None = None,
                  extra_agent_args: list[str] | None = None, observers: list | None = None,
                  startup: Callable[[int, int], None] | None = None) -> RunResult:
    """Run ``sc`` with one world and ``sc.swarm.n`` agent nodes over Zenoh on loopback."""

    async def one_run(world):
        return await world.run()

    return launch(sc, one_run, progress, log, agents_per_process, extra_agent_args, observers, startup)


def launch(sc: Scenario, body, progress: Callable[[int, int], None] | None = None,
           log: Callable[[str], None] | None = None, agents_per_process: int | None = None,
           extra_agent_args: list[str] | None = None, observers: list | None = None,
           startup: Callable[[int, int], None] | None = None):
    """Start a router and the agent processes of ``sc`` on loopback, run ``await body(world)``
    with the world's ``WorldServer`` once every agent is up, stop and reap everything.
    ``startup(k, n)``: k of the n agents are up (start-up progress). A RunResult returned by the
    body gets the start-up figures in ``extra`` (``startup_s``: launch to every agent up)."""
    per = agents_per_process or sc.process.agents_per_process
    say = log or (lambda _m: None)
    warm_link_edges()  # the world's compiled neighbour search, before the agents wait on it
    kernel.compile()  # fills numba's cache before packed agent processes load from it (agent/cli.py)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run = f"{sc.name}-{secrets.token_hex(3)}"
    procs: list[tuple[list[int], subprocess.Popen]] = []
    with tempfile.TemporaryDirectory(prefix="swarm-") as tmp, Router([endpoint]) as router:
        spec = Path(tmp) / "agent.msgpack"  # the agents get an agent config, not the scenario
        spec.write_bytes(msgspec.msgpack.encode(agent_config(sc)))
        logs = Path(os.environ.get("SWARM_LOG_DIR") or tmp)
        logs.mkdir(parents=True, exist_ok=True)
        try:
            from world.sim.physics import initial_state

            groups = (process_groups(sc, per) if sc.faults  # fault targets in processes of their own
                      else _groups(sc.swarm.n, per, initial_state(sc)[0]))
            say(f"swarm: router on {endpoint}; starting {packing(groups)}, run {run!r}")
            t0 = time.perf_counter()
            for ids in groups:
                err = open(logs / f"agent-{ids[0]}.log", "wb")
                cmd = [sys.executable, "-m", "agent.cli", "--ids", _ids_arg(ids), "--connect", endpoint,
                       "--run", run, "--config", str(spec), *_lease_args(sc), *(extra_agent_args or [])]
                procs.append((ids, subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=err, stderr=err, env=_env())))
                time.sleep(STAGGER_S)

            def check() -> None:
                for ids, pr in procs:
                    code = pr.poll()
                    if code is not None:
                        tail = (logs / f"agent-{ids[0]}.log").read_text(errors="replace")[-800:]
                        raise LaunchError(f"agent process for ids {_ids_arg(ids)} exited with status {code} "
                                          f"during start-up:\n{tail}")

            up_at: list[float] = []

            def on_up(k: int, total: int) -> None:
                if k >= total and not up_at:
                    up_at.append(time.perf_counter())
                if startup is not None:
                    startup(k, total)

            res = asyncio.run(serve([endpoint], sc, run, body, progress, check=check, observers=observers,
                                    hooks=FaultRunner(sc, procs, router), startup=on_up))
            if isinstance(res, RunResult):
                res.extra["startup_s"] = round((up_at[0] if up_at else time.perf_counter()) - t0, 2)
                res.extra["agents_per_process"] = per
                res.extra["processes"] = len(groups)
            return res
        except StartupError as exc:
            raise LaunchError(str(exc)) from None
        finally:
            reap([pr for _, pr in procs])
