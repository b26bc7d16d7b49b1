"""`swarm bench`: runtime throughput, measured side by side in one run.

* processes engine, lockstep ticks/s at N = 20, 50, 120 for the Multi-CoM law and for the
  ``idle`` law (full message exchange, u = 0): the ratio is the law's share of the cost;
* processes engine at N = 20 with one OS process per node vs node actors packed per process;
* batch engine agent-steps/s at N = 120 and 10,000, and the batch/processes speed ratio;
* `swarm-bridge mocap`: frame rate, dropout and obs latency from an emulated OptiTrack server
  (bench/mocap.py).
* MAVLink bridge latency (vehicle message in -> setpoint out, through the agent) p50/p99 on the
  simulated fleet (``--engine vehicles``).

Machines here are noisy: compare ratios taken in the same run, not absolute numbers across runs.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

from world.scenario import load_scenario

__all__ = ["run_suite", "main"]


def _box(n: int) -> str:
    side = max(30.0, 8.2 * n**0.5)  # ~ the 120-agent [0, 90]^2 density
    return f"swarm.box_max_m=[{side:.1f}, {side:.1f}]"


def _processes(n: int, steps: int, law: str, per: int) -> dict:
    from world.launch import run_processes

    sc = load_scenario("ch2_sine", [f"swarm.n={n}", _box(n), f"sim.steps={steps}", f"control.law={law!r}",
                                    "sim.record_every=1000000"])
    res = run_processes(sc, agents_per_process=per)
    return {"engine": "processes", "n": n, "steps": steps, "law": law, "agents_per_process": per,
            "ticks_per_s": round(steps / res.wall_s, 2), "startup_s": res.extra.get("startup_s"),
            "recovered": res.extra.get("recovered"), "deadline_drops": res.extra.get("deadline_drops")}


def _batch(n: int, steps: int, law: str = "multi_com") -> dict:
    from world.batch import run_batch

    sc = load_scenario("ch2_sine", [f"swarm.n={n}", _box(n), f"sim.steps={steps}", f"control.law={law!r}",
                                    "sim.record_every=1000000"])
    t0 = time.perf_counter()
    run_batch(sc, record_steps=False)
    wall = time.perf_counter() - t0
    return {"engine": "batch", "n": n, "steps": steps, "law": law, "ticks_per_s": round(steps / wall, 2),
            "agent_steps_per_s": round(n * steps / wall)}


def _learn(episodes: int) -> dict:
    """Chapter 5: CPU seconds per simulated second of a 15-agent learning episode (batch engine)."""
    from world.learn import run_episodes

    sc = load_scenario("ch5_predator", [])
    cpu0, wall0 = time.process_time(), time.perf_counter()
    run_episodes(sc, episodes)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    sim_s = episodes * sc.sim.steps * sc.sim.dt_s
    return {"engine": "batch", "what": "swarm learn ch5_predator", "n": sc.swarm.n, "episodes": episodes,
            "sim_s": sim_s, "cpu_s": round(cpu, 2), "cpu_s_per_sim_s": round(cpu / sim_s, 3),
            "wall_s_per_episode": round(wall / episodes, 2),
            "projected_100_episodes_min": round(100 * wall / episodes / 60.0, 1)}


def _mapping(n: int, steps: int, rounds: int, engine: str) -> dict:
    """Chapter 6: cf messages and bytes per agent per step of a 625-cell mapping run (ch6_mapping)."""
    from world.batch import run_batch
    from world.launch import run_processes

    sc = load_scenario("ch6_mapping", [f"swarm.n={n}", f"sim.steps={steps}", f"sensing.cf_rounds={rounds}",
                                       "sensing.measure_every=1", "sim.record_every=1000000",
                                       "swarm.box_min_m=[-6.0, -6.0]", "swarm.box_max_m=[-1.0, -1.0]"])
    t0 = time.perf_counter()
    res = run_batch(sc) if engine == "batch" else run_processes(sc, agents_per_process=max(1, n // 2))
    wall = time.perf_counter() - t0
    row = {"engine": engine, "what": "ch6_mapping (625 cells)", "n": n, "steps": steps, "cf_rounds": rounds,
           "ticks_per_s": round(steps / wall, 2)}
    if engine == "batch":
        s = res.extra["map_summary"]
        row.update({"cf_messages_per_agent_step": round(s["cf_messages_per_agent_step"], 2),
                    "cf_bytes_per_agent_step": round(s["cf_bytes_per_agent_step"], 1),
                    "cells_per_message": round(s["cf_cells"] / max(1, s["messages"]), 1)})
    else:
        row["cf_messages_per_agent_step"] = round(res.extra["messages"]["sent"].get("cf", 0) / (n * steps), 2)
    return row


def _bridge_latency(n: int, seconds: float) -> dict:
    """MAVLink bridge latency: vehicle LOCAL_POSITION_NED in -> the setpoint answering it out,
    through the agent (``swarm run --engine vehicles``: simulated fleet, one bridge process per
    vehicle, realtime agents at 50 Hz); ``internal``: the bridge's own share of it."""
    from world.vehicles import run_vehicles

    steps = round(seconds / 0.02)
    sc = load_scenario("ch2_sine", [f"swarm.n={n}", "swarm.box_max_m=[15.0, 15.0]", "sim.dt_s=0.02",
                                    f"sim.steps={steps}", "sim.realtime_hz=50.0", "control.c1_alpha=20.0",
                                    "targets.0.offset_m=[25.0, 25.0]", "targets.0.velocity_mps=[1.0, 0.0]",
                                    "targets.0.amplitude_m=[0.0, -2.0]"])
    res = run_vehicles(sc)
    b = res.extra["bridges"]
    return {"engine": "vehicles", "what": "MAVLink bridge latency, obs in -> setpoint out", "n": n,
            "seconds": seconds, "latency_p50_ms": b["latency_p50_ms_median"], "latency_p99_ms": b["latency_p99_ms_max"],
            "internal_p50_ms": b["internal_p50_ms_median"], "internal_p99_ms": b["internal_p99_ms_max"],
            "refused": b["refused"], "failsafes": b["failsafes"], "collisions": res.recorder.summary()["collisions"]}


def run_suite(quick: bool = False, log=print) -> dict:
    sizes = [20] if quick else [20, 50, 120]
    steps = {20: 100 if quick else 300, 50: 200, 120: 150}
    rows: list[dict] = []
    ratios: dict[str, float] = {}
    for n in sizes:
        per = 10 if n <= 20 else 30
        law_row = _processes(n, steps[n], "multi_com", per)
        idle_row = _processes(n, steps[n], "idle", per)
        rows += [law_row, idle_row]
        ratios[f"processes_n{n}_law_over_idle"] = round(law_row["ticks_per_s"] / idle_row["ticks_per_s"], 3)
        b = _batch(n, 500)
        rows.append(b)
        ratios[f"batch_over_processes_n{n}"] = round(b["ticks_per_s"] / law_row["ticks_per_s"], 1)
        log(f"  N={n}: processes {law_row['ticks_per_s']} ticks/s (idle {idle_row['ticks_per_s']}), "
            f"batch {b['ticks_per_s']} ticks/s")
    one = _processes(20, steps[20], "multi_com", 1)
    rows.append(one)
    packed = next(r for r in rows if r["engine"] == "processes" and r["n"] == 20 and r["law"] == "multi_com")
    ratios["processes_n20_packed_over_one_per_process"] = round(packed["ticks_per_s"] / one["ticks_per_s"], 2)
    log(f"  N=20, one OS process per node: {one['ticks_per_s']} ticks/s")
    for n, st in ([(10000, 10)] if quick else [(120, 2000), (10000, 50)]):
        b = _batch(n, st)
        rows.append(b)
        log(f"  batch N={n}: {b['agent_steps_per_s']} agent-steps/s")
    learn = _learn(1 if quick else 3)
    rows.append(learn)
    log(f"  swarm learn, 15 agents: {learn['cpu_s_per_sim_s']} CPU s per simulated s, "
        f"{learn['wall_s_per_episode']} s per episode (100 episodes: ~{learn['projected_100_episodes_min']} min)")
    from bench.mocap import measure as mocap_measure

    mocap = mocap_measure(seconds=2.0 if quick else 5.0)
    rows.append(mocap)
    log(f"  swarm-bridge mocap, {mocap['bodies']} bodies at {mocap['server_rate_hz']:g} Hz: {mocap['rate_hz']} Hz seen, "
        f"~{mocap['frames_missed_est']} frames missed, obs latency p50 {mocap['obs_latency_p50_ms']} ms "
        f"p99 {mocap['obs_latency_p99_ms']} ms")
    for n in ([20] if quick else [20, 50]):
        m = _mapping(n, 20 if quick else 50, 5, "batch")
        rows.append(m)
        log(f"  mapping 625 cells, N={n}, l_c=5: batch {m['ticks_per_s']} ticks/s, "
            f"{m['cf_messages_per_agent_step']} cf messages and {m['cf_bytes_per_agent_step']} bytes per agent per step")
    mp = _mapping(20, 10 if quick else 30, 5, "processes")
    rows.append(mp)
    log(f"  mapping 625 cells, N=20, l_c=5: processes {mp['ticks_per_s']} ticks/s")
    lat = _bridge_latency(3 if quick else 10, 8.0 if quick else 20.0)
    rows.append(lat)
    log(f"  MAVLink bridges, {lat['n']} simulated vehicles at 50 Hz: obs in -> setpoint out p50 "
        f"{lat['latency_p50_ms']} ms, p99 {lat['latency_p99_ms']} ms (bridge's own share p50 {lat['internal_p50_ms']}, "
        f"p99 {lat['internal_p99_ms']} ms)")
    return {"suite": "swarm bench", "quick": quick, "when": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "python": sys.version.split()[0], "machine": platform.machine(), "rows": rows, "ratios": ratios}


def main(quick: bool = False, out: Path | None = None) -> int:
    print(f"swarm bench{' --quick' if quick else ''}: lockstep over Zenoh on 127.0.0.1, then the batch engine")
    doc = run_suite(quick)
    out = out or Path("bench") / "results" / f"bench-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    print("ratios (same run):")
    for k, v in doc["ratios"].items():
        print(f"  {k}: {v}")
    print(f"written {out}")
    return 0
