"""`swarm bench` part ``routers``: the processes engine over three chained routers against the same
run on one router, side by side in one run.

``process.site_routers = 3`` (world/engines/launch.py): the launcher's router is the core (the
world's), three `swarm-router` processes are chained to it, and the agent processes are spread
over them by start position, so every message between two sites crosses three routers (site,
core, site) and every obs and cmd two. Same scenario, seed, packing and positions as the
single-router run; the row's ratio is chained / single (goal >= 0.8), and its extra says whether
the chained run was clean (0 deadline drops, nobody lost, no liveliness blip).

``python -m bench.routers [--n 1000] [--per 50] [--steps 100] [--repeats 1]`` runs it alone.
"""

from __future__ import annotations

import argparse
import sys

import msgspec

from bench.batch import scenario as batch_scenario
from bench.suite import Log, Row
from world.engines.launch import run_processes

__all__ = ["measure", "rows", "main"]

ORDER = 25
SITES = 3


def measure(n: int, per: int, steps: int, sites: int, law: str = "multi_com") -> dict:
    """One lockstep run of ``law`` at N = ``n`` (``per`` actors per process) over ``sites`` site
    routers chained to a core (1: one router): ticks/s and whether it was clean."""
    sc = batch_scenario(n, steps, law)
    sc = msgspec.structs.replace(sc, process=msgspec.structs.replace(sc.process, site_routers=sites))
    res = run_processes(sc, agents_per_process=per)
    return {"n": n, "agents_per_process": per, "steps": steps, "site_routers": sites, "law": law,
            "ticks_per_s": steps / res.wall_s, "startup_s": res.extra.get("startup_s"),
            "deadline_drops": res.extra.get("deadline_drops"), "lost": len(res.extra.get("lost_agents", {})),
            "blips": sum(res.extra.get("liveliness_blips", {}).values()), "recovered": res.extra.get("recovered")}


def _clean(m: dict) -> bool:
    return m["deadline_drops"] == 0 and m["lost"] == 0 and m["blips"] == 0


def rows(quick: bool, log: Log) -> list[Row]:
    n, per, steps = (120, 30, 60) if quick else (1000, 50, 100)
    one = measure(n, per, steps, 1)
    chained = measure(n, per, steps, SITES)
    log(f"  N={n}, {per} actors/process: one router {one['ticks_per_s']:.2f} ticks/s, {SITES} chained "
        f"{chained['ticks_per_s']:.2f} ticks/s (clean: {_clean(chained)})")
    return [Row(f"routers/chained/n={n}/per={per}", f"processes over {SITES} chained routers / one router, ticks/s, "
                f"N = {n}, {per} actors/process (Multi-CoM)", chained["ticks_per_s"], "ticks/s",
                reference=one["ticks_per_s"], reference_name="one router, same run", goal=">= 0.8", n=n,
                ticks_per_s=chained["ticks_per_s"], extra={"chained": chained, "one_router": one,
                                                           "chained_clean": _clean(chained)})]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.routers", description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--per", type=int, default=50, help="node actors per OS process")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=1, help="single/chained pairs, alternating")
    args = ap.parse_args(argv)
    if min(args.n, args.per, args.steps, args.repeats) < 1:
        print("python -m bench.routers: error: --n, --per, --steps and --repeats must be >= 1", file=sys.stderr)
        return 2
    try:
        for r in range(args.repeats):
            one = measure(args.n, args.per, args.steps, 1)
            chained = measure(args.n, args.per, args.steps, SITES)
            print(f"repeat {r + 1}: N = {args.n}, {args.per} actors/process, {args.steps} ticks: one router "
                  f"{one['ticks_per_s']:.2f} ticks/s (start-up {one['startup_s']} s), {SITES} chained "
                  f"{chained['ticks_per_s']:.2f} ticks/s (start-up {chained['startup_s']} s), ratio "
                  f"{chained['ticks_per_s'] / one['ticks_per_s']:.2f}; chained: {chained['deadline_drops']} deadline "
                  f"drops, {chained['lost']} lost, {chained['blips']} blips; one router: {one['deadline_drops']} "
                  f"deadline drops, {one['lost']} lost", flush=True)
    except KeyboardInterrupt:
        print("python -m bench.routers: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
