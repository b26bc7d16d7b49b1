"""`swarm-agent`: run one sensor node (or, for the launcher, a few node actors) against
any world or bridge reachable over Zenoh.

An agent runs from an agent config (``--config agent.toml``; agent/config.py), which is all
a robot with only agent/ installed needs. ``--scenario NAME`` also works where the simulator
(world/) is installed: the scenario -> agent config converter is found through the
``swarmsense.agent_config`` entry point group, so this package never imports world/.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import sys
from dataclasses import replace
from pathlib import Path
from agent.learning.qlearning import n_states
from agent.config import ConfigError
from agent import protocol as proto
from agent.config import load_agent_config, node_settings
from agent.runtime.connect import ConnectTimeout, connected
from agent.runtime.node import HandshakeMismatch
from agent.runtime.host import Host
from agent.runtime.transport import make_config, tls_files
from agent.control import kernel

__all__ = ["main", "parse_ids", "scenario_converter", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "swarmsense.agent_config"
"""Entry point group of the scenario -> AgentConfig converters (name ``scenario``)."""

NO_WORLD = ("--scenario needs the world package installed (the swarmsense simulator); "
            "use --config agent.toml (made by `swarm agent-config SCENARIO` where world is installed)")


def parse_ids(text: str) -> list[int]:
    """'3' -> [3]; '0-9' -> [0..9]; '1,4,7' -> [1, 4, 7]."""
    out: list[int] = []
    for part in text.split(","):
        if "-" in part:
            lo, hi = part.split("-", 1)
            out.extend(range(int(lo), int(hi) + 1))
        else:
            out.append(int(part))
    return out


def load_q_table(path: str, agent_id: int, cfg) -> "np.ndarray":
    """The (S, A) Q table of ``agent_id`` from a file or a ``q/`` folder; ValueError if it does not fit."""
    import numpy as np


    p = Path(path)
    if p.is_dir():
        p = p / f"agent-{agent_id}.npy"
    if not p.is_file():
        raise ValueError(f"--q-table: {p} not found")
    if cfg.control.law != "predator_avoidance":
        raise ValueError(f"--q-table: the law is {cfg.control.law!r}; only predator_avoidance learns a Q table")
    try:
        table = np.load(p, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ValueError(f"--q-table: {p}: {exc}") from None
    lp = cfg.learning
    want = (n_states(lp.max_predators, lp.max_neighbours_for(cfg.n_agents)), lp.n_actions)
    if table.shape != want or not np.isfinite(table).all():
        raise ValueError(f"--q-table: {p} holds a {table.shape} table; this config needs {want}, all finite")
    return table


def scenario_converter():
    """``f(spec, overrides) -> AgentConfig`` from the installed ``swarmsense.agent_config``
    entry point named ``scenario``; a ConfigError saying what to do when there is none."""
    from importlib.metadata import entry_points


    for ep in entry_points(group=ENTRY_POINT_GROUP, name="scenario"):
        try:
            return ep.load()
        except ImportError:
            break
    raise ConfigError(NO_WORLD)


WAITING_EVERY_S = 15.0
"""Repeat the "waiting for the world" line this often while nothing comes."""


async def say_waiting(host, who: str, run: str, connect: list[str], say, every_s: float = WAITING_EVERY_S) -> None:
    """Say what this process waits for until the world's first observation (its start-up
    handshake) reaches one of its node actors; again every ``every_s`` while it does not."""

    waited = 0.0
    while True:
        if any(node.tick > -2 for node in host.nodes):
            return
        if waited == 0.0:
            say(f"swarm-agent: {who} connected to {' '.join(connect)}; waiting for the world on run {run!r} "
                f"(its first observation on {proto.obs_key(run, host.nodes[0].s.id) if host.nodes else 'obs/<id>'}; "
                f"start `swarm-world --run {run}` with the same scenario)")
        elif waited % every_s < 0.5:
            say(f"swarm-agent: {who} still waiting for the world on run {run!r} after {waited:.0f} s")
        await asyncio.sleep(0.5)
        waited += 0.5


def die_with_launcher() -> None:
    """Started by the launcher (``SWARM_LAUNCHER_PID`` set): on Linux ask the kernel for SIGTERM
    when the launcher dies, even by SIGKILL (PR_SET_PDEATHSIG), so an agent is never orphaned
    waiting for a world that is gone; if the launcher is already gone, exit at once."""
    launcher = os.environ.get("SWARM_LAUNCHER_PID")
    if not launcher or not sys.platform.startswith("linux"):
        return
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1 = PR_SET_PDEATHSIG
    # The parent is the launcher, or its fork server (world/engines/spawn.py), which exits with it.
    try:
        os.kill(int(launcher), 0)
    except ProcessLookupError:
        sys.exit(f"swarm-agent: the launcher (pid {launcher}) is gone; exiting")
    except PermissionError:  # alive, another user's
        pass


def main(argv: list[str] | None = None) -> int:
    die_with_launcher()
    ap = argparse.ArgumentParser(prog="swarm-agent", description="one swarmsense sensor node")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--id", type=int, help="this node's agent id")
    g.add_argument("--ids", help="several node actors in this process, e.g. 0-9 (launcher use)")
    ap.add_argument("--compiled-kernels", action="store_true",
                    help="run the law kernels compiled with numba, not interpreted (the same results; pays "
                         "numba's start-up once, worth it for many actors in one process)")
    ap.add_argument("--per-actor-plan", action="store_true",
                    help="with --ids, lockstep: each actor runs its own one-row tick plan, not one plan over all "
                         "of them (the same results; for comparing their cost, bench/procperf.py)")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                    help="Zenoh router/peer to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    ap.add_argument("--run", default="default", help="run name: the swarm/<run>/ key prefix")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", metavar="FILE",
                     help="agent config: a TOML file (see `swarm agent-config`) or the launcher's .msgpack")
    src.add_argument("--scenario", metavar="NAME",
                     help="scenario name or path, converted to an agent config (needs the world package)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a key of the agent config (with --config) or of the scenario (with --scenario)")
    ap.add_argument("--q-table", metavar="FILE", default=None,
                    help="learned Q table to start from (law predator_avoidance): an agent-<id>.npy from "
                         "`swarm learn`'s q/ folder, or that folder (each actor loads its own id)")
    ap.add_argument("--save-q", metavar="DIR", default=None,
                    help="when the run stops, write each actor's learned Q table as DIR/agent-<id>.npy "
                         "(law predator_avoidance; what --q-table loads)")
    ap.add_argument("--log-level", default="WARNING")
    ap.add_argument("--lease-ms", type=int, default=None,
                    help="Zenoh link lease [ms] (default 10000): how soon the router notices this node is gone")
    ap.add_argument("--tls", metavar="DIR", default=None,
                    help="mutual TLS with DIR/ca.crt and DIR/agent-<id>.crt/.key (`swarm certs`); "
                         "--connect must then be tls/HOST:PORT")
    ap.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                    help="keep retrying (with back-off) to reach the router for up to S seconds (default 30; 0: once)")
    ap.add_argument("--quiet", action="store_true", help="no start-up messages (errors only)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")

    from zenoh import ZError

    try:
        if args.config is not None:
            cfg = load_agent_config(args.config, args.overrides)
        else:
            cfg = scenario_converter()(args.scenario, args.overrides)
        ids = [args.id] if args.id is not None else parse_ids(args.ids)
        bad = [i for i in ids if not 0 <= i < cfg.n_agents]
        if bad:
            raise ValueError(f"--id: {bad} outside 0..{cfg.n_agents - 1} (n_agents = {cfg.n_agents})")
        settings = [node_settings(cfg, args.run, i) for i in ids]
        if args.q_table is not None:
            settings = [replace(s, q_table=load_q_table(args.q_table, s.id, cfg)) for s in settings]
        if args.save_q is not None:
            if cfg.control.law != "predator_avoidance":
                raise ValueError(f"--save-q: the law is {cfg.control.law!r}; only predator_avoidance learns a Q table")
            settings = [replace(s, save_q=args.save_q) for s in settings]
        connect = args.connect or ["tcp/127.0.0.1:7447"]
        tls = None
        if args.tls is not None:
            if len(ids) != 1:
                raise ValueError("--tls: one certificate is one node: use --id K (not --ids)")
            tls = tls_files(args.tls, f"agent-{ids[0]}")
        zconfig = make_config("client", connect, lease_ms=args.lease_ms, tls=tls)
        if args.connect_timeout < 0:
            raise ValueError("--connect-timeout: must be >= 0")
    except ValueError as exc:  # ConfigError, ScenarioError, a bad --ids, --q-table or --tls
        print(f"swarm-agent: error: {exc}", file=sys.stderr)
        return 2
    say = (lambda _m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    who = f"agent {ids[0]}" if len(ids) == 1 else f"agents {args.ids}"

    if args.compiled_kernels:

        kernel.compile()  # numba's start-up (~1 s a process) for ~30x faster law kernels (the same bits)

    async def main_async() -> None:
        loop = asyncio.get_running_loop()
        task = asyncio.current_task()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        try:
            async with connected(zconfig, connect, args.connect_timeout, say, "swarm-agent") as tr:
                host = Host(tr, args.run, shared_plan=not args.per_actor_plan)
                waiting = asyncio.create_task(say_waiting(host, who, args.run, connect, say))
                try:
                    await host.serve(settings)
                finally:
                    waiting.cancel()
                for node in host.nodes:  # the run ended normally: one line each (a mismatch raised above)
                    say(f"swarm-agent: {node.exit_line()}")
        except asyncio.CancelledError:
            pass

    try:
        asyncio.run(main_async())
    except HandshakeMismatch as exc:
        print(f"swarm-agent: error: {exc}", file=sys.stderr)
        return 3
    except ConnectTimeout as exc:
        print(f"swarm-agent: error: {exc}" + (" (with --tls: does the router trust this node's certificate?)"
                                              if tls else ""), file=sys.stderr)
        return 1
    except ZError as exc:  # the router refused us (TLS) or is not there
        print(f"swarm-agent: error: cannot connect to {' '.join(connect)}: {exc}"
              + (" (is the router up, and does it trust this node's certificate?)" if tls else ""), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
