"""The processes engine against the transport floor (bench/floor.py), side by side in one run.

For each configuration (N, node actors per OS process) and each repeat, in this order: the
floor (state to exactly the links), the discovery floor (the same exchange on the engine's cell
keys and cell subscriptions, bench/floor.py ``cells=True``; the same positions), the processes
engine with the ``idle`` law (full exchange, u = 0), the processes engine
with ``multi_com``. Each figure is the median over the repeats; each ratio is the median of the
per-repeat ratios (the three runs of a repeat are minutes apart at most, so a busy neighbour
slows them alike). Also measured per engine run: launch -> all agents discovered (start-up),
inbound ``state`` messages per agent per tick, peak RSS and PSS of each agent process.

``--plans``: also run idle and Multi-CoM with one tick plan per node actor (``swarm-agent
--per-actor-plan``, the engine before agent/runtime/hostplan.py) in each repeat, and print the shared
plan's ratios to it (docs/benchmarks.md, "one tick plan per process").

``python -m bench.procperf --n 20:1 --n 120:30 --repeats 3 [--plans]`` (N:per).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import sys
import time
from pathlib import Path

from bench.floor import children_cpu_s, run_floor
import world.engines.launch as launch_mod
import world.to_agent as to_agent
from world.engines.launch import launch
from world.scenario import load_scenario
from agent import protocol as proto
from agent.config import node_settings
from world.engines.launch import spatial_groups
from world.engines.spawn import AGENT_NAME, descendants
from world.sim.physics import initial_state
from world.to_agent import agent_config
from bench.suite import Row

__all__ = ["compare", "engine_row", "agent_memory", "rows", "main"]

ORDER = 25
"""Place in ``swarm bench`` (``rows``): after the floor and the processes engine's own part."""


def _box(n: int) -> str:
    side = max(30.0, 8.2 * n**0.5)  # ~ the 120-agent [0, 90]^2 density
    return f"swarm.box_max_m=[{side:.1f}, {side:.1f}]"


def agent_memory(parent: int | None = None) -> dict[str, float]:
    """Peak RSS (VmHWM) and PSS of every live agent process below ``parent`` (default: this one) [MB]."""
    hwm, pss = [], []
    for pid in descendants(parent):
        d = Path(f"/proc/{pid}")
        try:
            if (d / "comm").read_bytes().strip() != AGENT_NAME and b"agent.cli" not in (d / "cmdline").read_bytes():
                continue
            status = (d / "status").read_text()
            hwm.append(int(next(ln for ln in status.splitlines() if ln.startswith("VmHWM:")).split()[1]) / 1024)
            roll = (d / "smaps_rollup").read_text()
            pss.append(int(next(ln for ln in roll.splitlines() if ln.startswith("Pss:")).split()[1]) / 1024)
        except (OSError, StopIteration, ValueError, IndexError):
            continue
    if not hwm:
        return {}
    return {"agent_processes": len(hwm), "rss_peak_mb_max": round(max(hwm), 1),
            "rss_peak_mb_median": round(statistics.median(hwm), 1), "pss_mb_median": round(statistics.median(pss), 1)}


@contextlib.contextmanager
def cell_side(ratio: float | None):
    """Within: agents publish and listen on cells of side ``ratio`` x the comm range (default 1)."""
    if ratio is None:
        yield
        return
    import msgspec


    orig = to_agent.agent_config

    def finer(sc):
        cfg = orig(sc)
        return msgspec.structs.replace(cfg, cell_side_m=ratio * cfg.comm_m)

    launch_mod.agent_config = to_agent.agent_config = finer  # the world's handshake hash follows
    try:
        yield
    finally:
        launch_mod.agent_config = to_agent.agent_config = orig


def engine_row(n: int, per: int, steps: int, law: str, overrides: list[str] = (), agent_args: list[str] = ()) -> dict:
    """One processes-engine run of the bench scenario (ch2_sine at the bench density)."""

    sc = load_scenario("ch2_sine", [f"swarm.n={n}", _box(n), f"sim.steps={steps}", f"control.law={law!r}",
                                    "sim.record_every=1000000", "process.startup_timeout_s=300", *overrides])
    seen: dict = {}
    t_launch = time.perf_counter()

    async def body(world):
        seen["startup_s"] = time.perf_counter() - t_launch
        cpu0, world0 = children_cpu_s(), time.process_time()
        res = await world.run()
        cpu1, world1 = children_cpu_s(), time.process_time()
        seen["agent_cpu_ms_per_agent_tick"] = round(
            1e3 * sum(cpu1[p] - cpu0[p] for p in cpu1 if p in cpu0) / (n * steps), 3)
        seen["world_cpu_ms_per_tick"] = round(1e3 * (world1 - world0) / steps, 3)
        seen.update(agent_memory())
        return res

    res = launch(sc, body, agents_per_process=per, extra_agent_args=list(agent_args))
    got = res.extra["messages"]["received"]
    return {"engine": "processes", "n": n, "per": per, "law": law, "steps": steps,
            "ticks_per_s": round(steps / res.wall_s, 2), "startup_s": round(seen["startup_s"], 2),
            "inbound_state_per_agent_tick": round(got.get("state", 0) / (n * steps), 2),
            "recovered": res.extra.get("recovered"), "deadline_drops": res.extra.get("deadline_drops"),
            **{k: v for k, v in seen.items() if k != "startup_s"}}


def session_inbound(n: int, per: int) -> dict[str, float]:
    """State messages each Zenoh session (OS process) receives per tick at the start positions,
    per agent, with the actors grouped by id (the old launcher) and spatially (world/engines/launch.py):
    a session receives every message of every cell one of its actors listens to, once."""

    sc = load_scenario("ch2_sine", [f"swarm.n={n}", _box(n)])
    q = initial_state(sc)[0]
    s = node_settings(agent_config(sc), "bench", 0)
    in_cell: dict = {}
    for x in q.tolist():
        c = proto.cell_of(x, s.cell_side_m)
        in_cell[c] = in_cell.get(c, 0) + 1
    out = {}
    for name, groups in (("by_id", spatial_groups(n, per)), ("spatial", spatial_groups(n, per, q))):
        total = 0
        for g in groups:
            cells = set().union(*(proto.cells_covering(q[i].tolist(), s.listen_radius_m, s.cell_side_m) for i in g))
            total += sum(in_cell.get(c, 0) for c in cells)
        out[f"session_inbound_per_agent_tick_{name}"] = round(total / n, 2)
    return out


def _median(rows: list[dict], key: str):
    vals = [r[key] for r in rows if r.get(key) is not None]
    return round(statistics.median(vals), 3) if vals else None


PER_ACTOR = "--per-actor-plan"
"""swarm-agent's switch back to one tick plan per node actor (the processes engine before
agent/runtime/hostplan.py): ``compare(plans=True)`` runs both, side by side."""


def compare(configs: list[tuple[int, int]], repeats: int = 3, steps: dict[int, int] | None = None,
            law: str = "multi_com", log=print, plans: bool = False) -> list[dict]:
    """Median figures and ratios per (N, per) configuration; see the module docstring.
    ``plans``: also run idle and ``law`` with one plan per actor (``--per-actor-plan``) in each
    repeat, and report the shared plan against it (``*_per_actor`` keys, ``*_shared_over_per_actor``)."""
    out = []
    for n, per in configs:
        st = (steps or {}).get(n) or min(300, max(100, 6000 // n))
        runs: dict[str, list[dict]] = {"floor": [], "floor_cells": [], "idle": [], law: []}
        if plans:
            runs.update({"idle_per_actor": [], f"{law}_per_actor": []})
        for r in range(repeats):
            runs["floor"].append(run_floor(n, per, st))
            runs["floor_cells"].append(run_floor(n, per, st, cells=True))
            runs["idle"].append(engine_row(n, per, st, "idle"))
            runs[law].append(engine_row(n, per, st, law))
            f, i, m = runs["floor"][-1]["ticks_per_s"], runs["idle"][-1]["ticks_per_s"], runs[law][-1]["ticks_per_s"]
            line = (f"  N={n} per={per} repeat {r + 1}/{repeats}: floor {f}, discovery floor "
                    f"{runs['floor_cells'][-1]['ticks_per_s']}, idle {i}, {law} {m} ticks/s")
            if plans:
                runs["idle_per_actor"].append(engine_row(n, per, st, "idle", agent_args=[PER_ACTOR]))
                runs[f"{law}_per_actor"].append(engine_row(n, per, st, law, agent_args=[PER_ACTOR]))
                line += (f"; per-actor plans: idle {runs['idle_per_actor'][-1]['ticks_per_s']}, "
                         f"{law} {runs[f'{law}_per_actor'][-1]['ticks_per_s']} ticks/s")
            log(line)
        ratio = lambda a, b: statistics.median(x["ticks_per_s"] / y["ticks_per_s"] for x, y in zip(runs[a], runs[b]))
        row = {"n": n, "agents_per_process": per, "steps": st, "repeats": repeats,
               "floor_ticks_per_s": _median(runs["floor"], "ticks_per_s"),
               "idle_ticks_per_s": _median(runs["idle"], "ticks_per_s"),
               "law_ticks_per_s": _median(runs[law], "ticks_per_s"),
               "floor_cells_ticks_per_s": _median(runs["floor_cells"], "ticks_per_s"),
               "law_over_floor": round(ratio(law, "floor"), 3), "idle_over_floor": round(ratio("idle", "floor"), 3),
               "cells_over_floor": round(ratio("floor_cells", "floor"), 3),
               "law_over_cells": round(ratio(law, "floor_cells"), 3),
               "idle_over_cells": round(ratio("idle", "floor_cells"), 3),
               "law_over_idle": round(ratio(law, "idle"), 3),
               "startup_s": _median(runs[law] + runs["idle"], "startup_s"),
               "floor_startup_s": _median(runs["floor"], "startup_s"),
               "inbound_state_per_agent_tick": _median(runs[law], "inbound_state_per_agent_tick"),
               "floor_inbound_state_per_agent_tick": _median(runs["floor"], "inbound_state_per_agent_tick"),
               "floor_cells_inbound_state_per_agent_tick": _median(runs["floor_cells"], "inbound_state_per_agent_tick"),
               "rss_peak_mb_max": _median(runs[law], "rss_peak_mb_max"),
               **{f"{k}_{what}": _median(runs[k], what) for k in runs
                  for what in ("agent_cpu_ms_per_agent_tick", "world_cpu_ms_per_tick")},
               "pss_mb_median": _median(runs[law], "pss_mb_median")}
        if plans:
            row.update({"law_over_floor_per_actor": round(ratio(f"{law}_per_actor", "floor"), 3),
                        "idle_over_floor_per_actor": round(ratio("idle_per_actor", "floor"), 3),
                        "law_shared_over_per_actor": round(ratio(law, f"{law}_per_actor"), 3),
                        "idle_shared_over_per_actor": round(ratio("idle", "idle_per_actor"), 3)})
        out.append(row)
        log("  " + json.dumps(row))
    return out


def scale_row(n: int, per: int, steps: int) -> dict:
    """The processes engine at scale (no floor run): ticks/s, messages, memory."""
    return engine_row(n, per, steps, "multi_com")


def rows(quick: bool, log) -> list:
    """``swarm bench`` rows: start-up of one-per-process nodes, inbound messages per agent at
    N = 120 vs 50, peak RSS per agent process, N = 1,000 packed."""

    out = []
    for n, per in ([(120, 30)] if quick else [(120, 30), (500, 50), (1000, 50)]):
        d = session_inbound(n, per)
        out.append(Row(f"procperf/session_inbound/n={n}/per={per}", f"state messages into each process per agent per "
                       f"tick, N = {n}, {per} actors/process, spatial groups", d["session_inbound_per_agent_tick_spatial"],
                       "messages", reference=d["session_inbound_per_agent_tick_by_id"],
                       reference_name="actors grouped by id", extra=d))
    n_up = 20 if quick else 120
    up = engine_row(n_up, 1, 10, "idle")
    log(f"  start-up, {n_up} one-per-process nodes: {up['startup_s']} s; peak RSS per agent process "
        f"{up.get('rss_peak_mb_max')} MB (PSS {up.get('pss_mb_median')} MB)")
    out.append(Row(f"procperf/startup/n={n_up}/per=1", f"start-up, launch to all {n_up} one-per-process nodes up",
                   up["startup_s"], "s", goal="<= 10" if n_up == 120 else None, extra=up))
    out.append(Row(f"procperf/rss/n={n_up}/per=1", f"peak RSS per agent process, N = {n_up}, one per agent",
                   up.get("rss_peak_mb_max") or 0.0, "MB", goal="<= 80", extra=up))
    mid, big = engine_row(50, 10, 50, "multi_com"), engine_row(120, 30, 50, "multi_com")
    out.append(Row("procperf/inbound/n=120_over_n=50", "inbound state messages per agent per tick, N = 120 / N = 50",
                   big["inbound_state_per_agent_tick"], "messages", reference=mid["inbound_state_per_agent_tick"],
                   reference_name="N = 50, same run", goal="<= 1.2", extra={"n50": mid, "n120": big}))
    if not quick:
        k = scale_row(1000, 50, 30)
        log(f"  N=1000, 50 actors/process: {k['ticks_per_s']} ticks/s, {k['inbound_state_per_agent_tick']} state "
            f"messages in per agent per tick, peak RSS {k.get('rss_peak_mb_max')} MB per process")
        out.append(Row("procperf/multi_com/n=1000/per=50", "processes, ticks/s, N = 1,000, 50 actors/process (Multi-CoM)",
                       k["ticks_per_s"], "ticks/s", n=1000, series="processes Multi-CoM, packed",
                       ticks_per_s=k["ticks_per_s"], extra=k))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench.procperf", description=__doc__.splitlines()[0])
    ap.add_argument("--n", action="append", default=[], metavar="N:PER",
                    help="swarm size and node actors per process (repeatable; default 20:1 50:1 120:30)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--scale", metavar="N:PER", default=None, help="only one engine run at this size (e.g. 1000:50)")
    ap.add_argument("--out", default=None, help="also write the rows as JSON here")
    ap.add_argument("--plans", action="store_true",
                    help="also run every engine configuration with one tick plan per node actor (the old way: "
                         "swarm-agent --per-actor-plan) and print the shared plan's ratios to it")
    ap.add_argument("--cell-ratio", type=float, default=None,
                    help="radio cells of this side / comm range (default 1: an agent hears its 3 x 3 cells)")
    a = ap.parse_args(argv)
    with cell_side(a.cell_ratio):
        return _main(a)


def _main(a: argparse.Namespace) -> int:
    if a.scale:
        n, per = (int(x) for x in a.scale.split(":"))
        rows = [scale_row(n, per, a.steps or 30)]
        print(json.dumps(rows[0]))
    else:
        configs = [tuple(int(x) for x in c.split(":")) for c in (a.n or ["20:1", "50:1", "120:30"])]
        rows = compare(configs, a.repeats, {n: a.steps for n, _ in configs} if a.steps else None, plans=a.plans)
        print(f"{'N':>5} {'per':>4} {'floor':>8} {'cells':>8} {'idle':>8} {'law':>8} {'law/floor':>9} {'idle/floor':>10} "
              f"{'cells/floor':>11} {'law/cells':>9} {'idle/cells':>10} {'law/idle':>8} {'start s':>7} "
              f"{'in/agent/tick':>13} {'RSS MB':>7}")
        for r in rows:
            print(f"{r['n']:>5} {r['agents_per_process']:>4} {r['floor_ticks_per_s']:>8} "
                  f"{r['floor_cells_ticks_per_s']:>8} {r['idle_ticks_per_s']:>8} "
                  f"{r['law_ticks_per_s']:>8} {r['law_over_floor']:>9} {r['idle_over_floor']:>10} "
                  f"{r['cells_over_floor']:>11} {r['law_over_cells']:>9} {r['idle_over_cells']:>10} {r['law_over_idle']:>8} "
                  f"{r['startup_s']:>7} {r['inbound_state_per_agent_tick']:>13} {r['rss_peak_mb_max']:>7}")
        if a.plans:
            print(f"\n{'N':>5} {'per':>4} {'law/floor':>9} {'(per actor)':>11} {'idle/floor':>10} {'(per actor)':>11} "
                  f"{'law shared/per-actor':>20} {'CPU ms/agent/tick':>17} {'(per actor)':>11}")
            for r in rows:
                print(f"{r['n']:>5} {r['agents_per_process']:>4} {r['law_over_floor']:>9} "
                      f"{r['law_over_floor_per_actor']:>11} {r['idle_over_floor']:>10} {r['idle_over_floor_per_actor']:>11} "
                      f"{r['law_shared_over_per_actor']:>20} {r['multi_com_agent_cpu_ms_per_agent_tick']!s:>17} "
                      f"{r['multi_com_per_actor_agent_cpu_ms_per_agent_tick']!s:>11}")
    if a.out:
        Path(a.out).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
