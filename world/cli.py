"""`swarm`: run scenarios on either engine, the embedded demo, list scenarios."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from world.scenario import Scenario, ScenarioError, load_scenario, scenario_names

__all__ = ["main"]


class _Bar:
    """A terminal progress bar (tqdm) that is silent when asked."""

    def __init__(self, total: int, desc: str, quiet: bool) -> None:
        self._bar = None
        if not quiet:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=desc, unit="step", file=sys.stderr, dynamic_ncols=True, mininterval=0.5)
        self._last = 0

    def __call__(self, done: int, total: int) -> None:
        if self._bar is not None and done > self._last:
            self._bar.update(done - self._last)
            self._last = done

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _run(sc: Scenario, engine: str, out: Path, quiet: bool, plots: bool) -> dict:
    from world.output import write_outputs

    bar = _Bar(sc.sim.steps, f"{sc.name} [{engine}, n={sc.swarm.n}, {sc.control.law}]", quiet)
    try:
        if engine == "batch":
            from world.batch import run_batch

            res = run_batch(sc, progress=bar)
        else:
            from world.launch import run_processes

            res = run_processes(sc, progress=bar, log=None if quiet else lambda m: print(m, file=sys.stderr))
    finally:
        bar.close()
    return write_outputs(res, out, plots=plots)


def _default_out(sc: Scenario, engine: str) -> Path:
    return Path("runs") / f"{sc.name}-{sc.control.law}-{engine}-{time.strftime('%Y%m%d-%H%M%S')}"


def _print_summary(doc: dict, out: Path) -> None:
    s = doc["summary"]
    keys = ("com_error_mean", "com_error_obstacle_mean", "connectivity_min", "connected_fraction",
            "collisions", "min_inter_agent_distance", "past_gap_obstacle_mean")
    line = ", ".join(f"{k}={s[k]:.3g}" if isinstance(s.get(k), float) else f"{k}={s.get(k)}" for k in keys if k in s)
    print(f"{doc['scenario']} [{doc['engine']}, {doc['law']}]: {line}")
    print(f"results in {out}/ (metrics.json, timeseries.csv, plots/)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="swarm", description="swarmsense: distributed mobile sensor networks over Zenoh")
    sub = ap.add_subparsers(dest="verb", required=True)

    run = sub.add_parser("run", help="run a scenario and write metrics.json, timeseries.csv, plots/")
    run.add_argument("scenario", help="scenario name (see `swarm scenarios`) or path to a .toml file")
    run.add_argument("--engine", choices=("batch", "processes"), default="batch")
    run.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-<law>-<engine>-<time>)")
    run.add_argument("--seed", type=int, default=None)
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario key, e.g. --set swarm.n=60 --set control.law=no_com")
    run.add_argument("--agents-per-process", type=int, default=None,
                     help="processes engine: node actors per OS process (each still a separate Zenoh node)")
    run.add_argument("--no-plots", action="store_true")
    run.add_argument("--quiet", action="store_true", help="no progress bar")

    demo = sub.add_parser("demo", help="the embedded demo: 30 Zenoh agent nodes, Multi-CoM through a gap")
    demo.add_argument("--out", type=Path, default=Path("runs/demo"))
    demo.add_argument("--engine", choices=("batch", "processes"), default="processes")
    demo.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    sub.add_parser("scenarios", help="list the bundled scenarios")
    bench = sub.add_parser("bench", help="throughput of both engines, ratios measured side by side (JSON)")
    bench.add_argument("--quick", action="store_true", help="small sizes only (a minute)")
    bench.add_argument("--out", type=Path, default=None, help="JSON file (default bench/results/bench-<time>.json)")
    args = ap.parse_args(argv)

    try:
        if args.verb == "scenarios":
            for name in scenario_names():
                print(f"{name:24s} {load_scenario(name).description}")
            return 0
        if args.verb == "bench":
            from bench.suite import main as bench_main

            return bench_main(quick=args.quick, out=args.out)
        if args.verb == "demo":
            sc = load_scenario("demo", args.overrides)
            print(f"swarm demo: {sc.swarm.n} agents, law {sc.control.law}, {sc.sim.steps} steps, engine {args.engine}")
            doc = _run(sc, args.engine, args.out, quiet=False, plots=True)
            _print_summary(doc, args.out)
            print(f"look at {args.out / 'plots' / 'snapshots.png'} and {args.out / 'plots' / 'com_error.png'}")
            return 0
        overrides = list(args.overrides)
        if args.agents_per_process is not None:
            if args.agents_per_process < 1:
                raise ScenarioError("--agents-per-process: must be >= 1")
            overrides.append(f"process.agents_per_process={args.agents_per_process}")
        sc = load_scenario(args.scenario, overrides, seed=args.seed)
        out = args.out or _default_out(sc, args.engine)
        doc = _run(sc, args.engine, out, quiet=args.quiet, plots=not args.no_plots)
        _print_summary(doc, out)
        return 0
    except ScenarioError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # LaunchError: a node failed to come up or died
        print(f"swarm: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("swarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
