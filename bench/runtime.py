"""`swarm bench` part: the processes engine, learning, mapping and the bridges.

* processes engine, lockstep ticks/s at N = 20, 50, 120 (packed: 10-30 node actors per OS
  process) for the Multi-CoM law and for the ``idle`` law (the full message exchange, u = 0):
  law / idle is the law's share of the cost (goal at N = 120: >= 0.9);
* one OS process per node at N = 20 (and 50), start-up of those nodes; N = 500 packed (full run);
* each processes figure is divided by the transport floor's row of the same N and packing when a
  part of the suite measures it (keys ``floor/n=<N>/per=<agents per process>``, e.g.
  ``floor/n=20/per=1``): goal >= 0.8; the packed Multi-CoM rows also by the discovery floor's
  (``floor_cells/...``: the engine's cell keys, bench/floor.py), goal >= 0.8;
* Chapter 5 learning, Chapter 6 mapping (cf messages per agent per step), ``swarm-bridge mocap``
  (bench/mocap.py) and the MAVLink bridges' latency on the simulated fleet.
"""

from __future__ import annotations

import contextlib
import os
import time

from bench.batch import scenario as batch_scenario
from bench.suite import Log, Row
from world.engines.launch import run_processes
from world.engines.batch import run_batch
from world.runs.learn import run_episodes
from world.scenario import load_scenario
from bench.mocap import measure
from world.engines.vehicles import run_vehicles
from world.engines.spawn import AGENT_START_ENV

ORDER = 20


def _processes(n: int, steps: int, law: str, per: int) -> dict:

    res = run_processes(batch_scenario(n, steps, law), agents_per_process=per)
    return {"n": n, "steps": steps, "law": law, "agents_per_process": per, "ticks_per_s": steps / res.wall_s,
            "startup_s": res.extra.get("startup_s"), "recovered": res.extra.get("recovered"),
            "deadline_drops": res.extra.get("deadline_drops")}


def _batch_ticks(n: int, steps: int) -> float:

    t0 = time.perf_counter()
    run_batch(batch_scenario(n, steps, "multi_com"), record_steps=False)
    return steps / (time.perf_counter() - t0)


def _packing(per: int) -> str:
    return "one OS process per agent" if per == 1 else f"{per} actors/process"


def _processes_rows(quick: bool, log: Log) -> list[Row]:
    out: list[Row] = []
    runs = [(20, 100 if quick else 300, 10)] if quick else [(20, 300, 10), (50, 200, 30), (120, 150, 30)]
    for n, steps, per in runs:
        law, idle = _processes(n, steps, "multi_com", per), _processes(n, steps, "idle", per)
        log(f"  N={n}, {_packing(per)}: processes {law['ticks_per_s']:.1f} ticks/s (idle {idle['ticks_per_s']:.1f})")
        floor = f"floor/n={n}/per={per}"
        out.append(Row(f"processes/multi_com/n={n}/per={per}", f"processes, ticks/s, N = {n}, {_packing(per)} "
                       "(Multi-CoM)", law["ticks_per_s"], "ticks/s", reference_key=floor, goal=">= 0.8", n=n,
                       series="processes Multi-CoM, packed", ticks_per_s=law["ticks_per_s"], extra=law))
        out.append(Row(f"processes/multi_com_vs_cells/n={n}/per={per}", f"processes / discovery floor, ticks/s, N = {n}, "
                       f"{_packing(per)} (Multi-CoM)", law["ticks_per_s"], "ticks/s",
                       reference_key=f"floor_cells/n={n}/per={per}", goal=">= 0.8", extra=law))
        out.append(Row(f"processes/idle/n={n}/per={per}", f"processes, ticks/s, N = {n}, {_packing(per)} (idle)",
                       idle["ticks_per_s"], "ticks/s", reference_key=floor, n=n, series="processes idle, packed",
                       ticks_per_s=idle["ticks_per_s"], extra=idle))
        out.append(Row(f"processes/law_over_idle/n={n}", f"processes, law / idle, N = {n}", law["ticks_per_s"],
                       "ticks/s", reference=idle["ticks_per_s"], reference_name="idle law, same run",
                       goal=">= 0.9" if n == 120 else None))
        b = _batch_ticks(n, 500)
        out.append(Row(f"batch_over_processes/n={n}", f"batch / processes, ticks/s, N = {n} (Multi-CoM)", b,
                       "ticks/s", reference=law["ticks_per_s"], reference_name="processes engine, same run"))
    for n, steps in ([(20, 100)] if quick else [(20, 300), (50, 100)]):
        one = _processes(n, steps, "multi_com", 1)
        log(f"  N={n}, one OS process per node: {one['ticks_per_s']:.1f} ticks/s, start-up {one['startup_s']} s")
        out.append(Row(f"processes/multi_com/n={n}/per=1", f"processes, ticks/s, N = {n}, one OS process per agent "
                       "(Multi-CoM)", one["ticks_per_s"], "ticks/s", reference_key=f"floor/n={n}/per=1", goal=">= 0.8",
                       n=n, series="processes Multi-CoM, one process per agent", ticks_per_s=one["ticks_per_s"],
                       extra=one))
        if one["startup_s"] is not None:
            out.append(Row(f"startup/n={n}/per=1", f"start-up, {n} one-per-process nodes", one["startup_s"], "s"))
    if not quick:
        big = _processes(500, 20, "multi_com", 50)
        log(f"  N=500, 50 actors/process: {big['ticks_per_s']:.2f} ticks/s, start-up {big['startup_s']} s")
        out.append(Row("processes/multi_com/n=500/per=50", "processes, ticks/s, N = 500, 50 actors/process (Multi-CoM)",
                       big["ticks_per_s"], "ticks/s", reference_key="floor/n=500/per=50", goal=">= 0.8", n=500,
                       series="processes Multi-CoM, packed", ticks_per_s=big["ticks_per_s"], extra=big))
    return out


def _learn_row(episodes: int, log: Log) -> Row:
    """Chapter 5: CPU seconds per simulated second of a 15-agent learning episode (batch engine)."""

    sc = load_scenario("ch5_predator", [])
    cpu0, wall0 = time.process_time(), time.perf_counter()
    run_episodes(sc, episodes)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    sim_s = episodes * sc.sim.steps * sc.sim.dt_s
    log(f"  swarm learn, {sc.swarm.n} agents: {cpu / sim_s:.3f} CPU s per simulated s, {wall / episodes:.2f} s per "
        f"episode (100 episodes: ~{100 * wall / episodes / 60.0:.1f} min)")
    return Row("learn/ch5_predator", f"swarm learn ch5_predator ({sc.swarm.n} agents), CPU s per simulated s",
               cpu / sim_s, "CPU s / sim s", extra={"episodes": episodes, "wall_s_per_episode": wall / episodes,
                                                     "projected_100_episodes_min": 100 * wall / episodes / 60.0})


def _mapping_row(n: int, steps: int, rounds: int, engine: str, log: Log) -> Row:
    """Chapter 6: cf messages per agent per step of a 625-cell mapping run (ch6_mapping)."""

    sc = load_scenario("ch6_mapping", [f"swarm.n={n}", f"sim.steps={steps}", f"sensing.cf_rounds={rounds}",
                                       "sensing.measure_every=1", "sim.record_every=1000000",
                                       "swarm.box_min_m=[-6.0, -6.0]", "swarm.box_max_m=[-1.0, -1.0]"])
    t0 = time.perf_counter()
    res = run_batch(sc) if engine == "batch" else run_processes(sc, agents_per_process=max(1, n // 2))
    ticks = steps / (time.perf_counter() - t0)
    if engine == "batch":
        s = res.extra["map_summary"]
        extra = {"cf_messages_per_agent_step": s["cf_messages_per_agent_step"],
                 "cf_bytes_per_agent_step": s["cf_bytes_per_agent_step"],
                 "cells_per_message": s["cf_cells"] / max(1, s["messages"])}
    else:
        extra = {"cf_messages_per_agent_step": res.extra["messages"]["sent"].get("cf", 0) / (n * steps)}
    log(f"  mapping 625 cells, N={n}, l_c={rounds}: {engine} {ticks:.1f} ticks/s, "
        f"{extra['cf_messages_per_agent_step']:.2f} cf messages per agent per step")
    return Row(f"mapping/{engine}/n={n}", f"{engine}, ticks/s, ch6_mapping (625 cells), N = {n}, l_c = {rounds}", ticks,
               "ticks/s", extra=extra)


def _mocap_rows(seconds: float, log: Log) -> list[Row]:

    m = measure(seconds=seconds)
    log(f"  swarm-bridge mocap, {m['bodies']} bodies at {m['server_rate_hz']:g} Hz: {m['rate_hz']} Hz seen, "
        f"obs latency p50 {m['obs_latency_p50_ms']} ms p99 {m['obs_latency_p99_ms']} ms")
    return [Row("mocap/rate_hz", f"swarm-bridge mocap, frame rate seen, {m['bodies']} bodies", m["rate_hz"], "Hz",
                reference=m["server_rate_hz"], reference_name="emulated server's rate", extra=m),
            Row("mocap/obs_latency_p99_ms", "swarm-bridge mocap, frame -> obs received, p99", m["obs_latency_p99_ms"],
                "ms")]


def _bridge_rows(n: int, seconds: float, log: Log) -> list[Row]:
    """MAVLink bridge latency: vehicle LOCAL_POSITION_NED in -> the setpoint answering it out,
    through the agent (``swarm run --engine vehicles``: simulated fleet, one bridge process per
    vehicle, realtime agents at 50 Hz); ``internal``: the bridge's own share of it."""

    steps = round(seconds / 0.02)
    sc = load_scenario("ch2_sine", [f"swarm.n={n}", "swarm.box_max_m=[15.0, 15.0]", "sim.dt_s=0.02",
                                    f"sim.steps={steps}", "sim.realtime_hz=50.0", "control.c1_alpha=20.0",
                                    "targets.0.offset_m=[25.0, 25.0]", "targets.0.velocity_mps=[1.0, 0.0]",
                                    "targets.0.amplitude_m=[0.0, -2.0]"])
    res = run_vehicles(sc)
    b = res.extra["bridges"]
    extra = {"internal_p50_ms": b["internal_p50_ms_median"], "internal_p99_ms": b["internal_p99_ms_max"],
             "refused": b["refused"], "failsafes": b["failsafes"], "collisions": res.recorder.summary()["collisions"]}
    log(f"  MAVLink bridges, {n} simulated vehicles at 50 Hz: obs in -> setpoint out p50 {b['latency_p50_ms_median']} "
        f"ms, p99 {b['latency_p99_ms_max']} ms")
    return [Row("mavlink/latency_p50_ms", f"MAVLink bridges ({n} vehicles, 50 Hz), obs in -> setpoint out, p50",
                b["latency_p50_ms_median"], "ms", extra=extra),
            Row("mavlink/latency_p99_ms", f"MAVLink bridges ({n} vehicles, 50 Hz), obs in -> setpoint out, p99",
                b["latency_p99_ms_max"], "ms")]


@contextlib.contextmanager
def _agent_start(how: str):
    """Within: the launcher starts agent processes ``how`` (``fork`` or ``exec``, spawn.AGENT_START_ENV)."""
    old = os.environ.get(AGENT_START_ENV)
    os.environ[AGENT_START_ENV] = how
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(AGENT_START_ENV, None)
        else:
            os.environ[AGENT_START_ENV] = old


STARTUP_GOALS = {(120, 1): "<= 10", (1000, 50): "<= 5"}
"""Issue 22's start-up goals on an idle 2-core machine [s]: launch -> every agent up."""


def _startup_rows(quick: bool, log: Log) -> list[Row]:
    """Start-up (launch -> every agent up) with agents forked from the fork server, and the same
    launch with a new interpreter per agent process (``exec``) just before it as the reference."""
    out: list[Row] = []
    for (n, per), goal in ([((20, 1), None)] if quick else STARTUP_GOALS.items()):
        got = {}
        for how in ("exec", "fork"):
            with _agent_start(how):
                got[how] = _processes(n, 10, "idle", per)
        log(f"  start-up, N={n}, {_packing(per)}: forked {got['fork']['startup_s']} s, "
            f"new interpreters {got['exec']['startup_s']} s")
        out.append(Row(f"startup/fork/n={n}/per={per}", f"start-up, N = {n}, {_packing(per)}, forked agents",
                       got["fork"]["startup_s"], "s", reference=got["exec"]["startup_s"],
                       reference_name="a new interpreter per agent process (SWARM_AGENT_START=exec), same run",
                       extra={"goal_s": goal, "fork": got["fork"], "exec": got["exec"]}))
        if goal is not None:
            out.append(Row(f"startup/fork/n={n}/per={per}/goal", f"start-up, N = {n}, {_packing(per)} [s]",
                           got["fork"]["startup_s"], "s", goal=goal))
    return out


def _apps_rows(quick: bool, log: Log) -> list[Row]:
    out = [_learn_row(1 if quick else 3, log)]
    for n in ([20] if quick else [20, 50]):
        out.append(_mapping_row(n, 20 if quick else 50, 5, "batch", log))
    out.append(_mapping_row(20, 10 if quick else 30, 5, "processes", log))
    return out


PARTS = {
    "processes": _processes_rows,
    "apps": _apps_rows,
    "startup": _startup_rows,
    "mocap": lambda quick, log: _mocap_rows(2.0 if quick else 5.0, log),
    "mavlink": lambda quick, log: _bridge_rows(3 if quick else 10, 8.0 if quick else 20.0, log),
}
"""The parts of this module (``swarm bench --only runtime.processes`` ...)."""
