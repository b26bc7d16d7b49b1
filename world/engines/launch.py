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
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import msgspec

from agent.control import kernel
from world.sim.record import RunResult
from world.engines.faults import FaultRunner, process_groups
from world.engines.server import StartupError, serve
from world.engines.spawn import STAGGER_S, Children, free_port
from world.sim.physics import initial_state
from world.sim.radio import warm_link_edges
from world.net.router import Router
from world.scenario import Scenario
from world.to_agent import agent_config
from world.words import packing

__all__ = ["run_processes", "launch", "LaunchError", "spatial_groups", "ids_arg"]

class LaunchError(RuntimeError):
    pass


def spatial_groups(n: int, per: int, q=None) -> list[list[int]]:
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


def ids_arg(ids: list[int]) -> str:
    """``[0, 1, 2, 7, 9, 10]`` -> ``"0-2,7,9-10"`` (what ``swarm-agent --ids`` parses)."""
    runs: list[list[int]] = []
    for i in ids:
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ",".join(f"{a}-{b}" if b > a else f"{a}" for a, b in runs)


def _lease_args(sc: Scenario) -> list[str]:
    return ["--lease-ms", str(sc.process.lease_ms)] if sc.process.lease_ms is not None else []


def _site_routers(sc: Scenario, core: str, children: Children) -> list[str]:
    """``process.site_routers`` > 1: that many `swarm-router` processes on free loopback ports,
    each chained to ``core``; their endpoints (none for a single router)."""
    if sc.process.site_routers <= 1:
        return []
    out = []
    for s in range(sc.process.site_routers):
        ep = f"tcp/127.0.0.1:{free_port()}"
        children.start(f"site-router-{s}", [sys.executable, "-m", "world.net.router", "--listen", ep,
                                            "--connect", core, *_lease_args(sc)])
        out.append(ep)
    return out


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
    procs: list[tuple[list[int], object]] = []  # (ids, Popen) per agent process: the faults act on them
    done = False
    with tempfile.TemporaryDirectory(prefix="swarm-") as tmp, Router([endpoint]) as router:
        spec = Path(tmp) / "agent.msgpack"  # the agents get an agent config, not the scenario
        spec.write_bytes(msgspec.msgpack.encode(agent_config(sc)))
        children = Children(Path(os.environ.get("SWARM_LOG_DIR") or tmp))
        try:
            groups = (process_groups(sc, per) if sc.faults  # fault targets in processes of their own
                      else spatial_groups(sc.swarm.n, per, initial_state(sc)[0]))
            t0 = time.perf_counter()
            sites = _site_routers(sc, endpoint, children)
            say(f"swarm: router on {endpoint}" + (f", {len(sites)} site routers chained to it" if sites else "")
                + f"; starting {packing(groups)}, run {run!r}")
            for g, ids in enumerate(groups):
                # chained: contiguous spatial groups share a site (its router), as nearby robots would
                agent_ep = sites[g * len(sites) // len(groups)] if sites else endpoint
                argv = ["--ids", ids_arg(ids), "--connect", agent_ep, "--run", run, "--config", str(spec),
                        *_lease_args(sc), *(extra_agent_args or [])]
                procs.append((ids, children.start_agent(f"agent-{ids[0]}", argv)))
                time.sleep(STAGGER_S)

            def exited(name: str, code: int, tail: str) -> LaunchError:
                ids = next((ids for ids, _ in procs if f"agent-{ids[0]}" == name), None)
                if ids is None:  # a site router
                    return LaunchError(f"{name} exited with status {code} during start-up:\n{tail}")
                return LaunchError(f"agent process for ids {ids_arg(ids)} exited with status {code} "
                                   f"during start-up:\n{tail}")

            def check() -> None:
                children.check(exited)

            up_at: list[float] = []

            def on_up(k: int, total: int) -> None:
                if k >= total and not up_at:
                    up_at.append(time.perf_counter())
                if startup is not None:
                    startup(k, total)

            res = asyncio.run(serve([endpoint], sc, run, body, progress, check=check, observers=observers,
                                    hooks=FaultRunner(sc, procs, router), startup=on_up))
            done = True
            if isinstance(res, RunResult):
                res.extra["startup_s"] = round((up_at[0] if up_at else time.perf_counter()) - t0, 2)
                res.extra["agents_per_process"] = per
                res.extra["processes"] = len(groups)
                res.extra["site_routers"] = max(1, len(sites))
            return res
        except StartupError as exc:
            raise LaunchError(str(exc)) from None
        except LaunchError:
            raise
        except RuntimeError as exc:  # e.g. every agent gone: say why, from a crashed node's own log
            if (crash := children.crashed()) is None:
                raise
            name, code, tail = crash
            ids = next((ids for ids, _ in procs if f"agent-{ids[0]}" == name), [])
            raise LaunchError(f"{exc}\nthe agent process for ids {ids_arg(ids)} exited with status {code}; the end "
                              f"of its log:\n{tail}") from None
        finally:
            for name, pr in children.procs:  # site routers never stop on their own: the run is over
                if name.startswith("site-router-") and pr.poll() is None:
                    pr.terminate()
            # A run that ended told its agents to stop: they get 10 s to report and go. An
            # interrupted or failed one does not wait (Ctrl-C ends the run within ~2 s).
            children.reap(grace_s=10.0 if done else 0.5, term_s=3.0 if done else 1.0)
