"""`swarm`: run scenarios on either engine, the embedded demo, list scenarios."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from importlib.metadata import entry_points
from pathlib import Path

from world.cli.target import add_arguments as add_target_arguments
from world.cli.target import main as target_main
from world.runs.single import Interrupted, is_vehicles_key, linger, open_run_dashboard, results_line, run_single
from world.runs.partial import exit_now
from world.runs.output import headline_line
from world.scenario import Scenario, ScenarioError, load_scenario, scenario_names
from world.runs.cluster import Where, failure_summary
from world.runs.repeat import run_repeat
from world.report.build import build_report
from world.report.registry import CLAIMS
from world.report.reproduce import ReproduceFailed, reproduce
from agent.config import dump_agent_config
from world.to_agent import agent_config
from world.runs.learn import run_episodes, run_episodes_processes, summary_line, write_learning_outputs
from world.viz.dashboard import watch_live
from world.scenario import Scenario as _Sc
from agent.runtime.transport import tls_files
from world.net.certs import make_certs
from world.runs.sweep import main as sweep_main
from world.runs.export_mcap import export_mcap
from agent.learning.predator import learned_memory

__all__ = ["main"]


def _add_dashboard_args(p: argparse.ArgumentParser, default_serve: bool = False) -> None:
    g = p.add_argument_group("dashboard (Rerun)")
    if not default_serve:
        g.add_argument("--dashboard", action="store_true",
                       help="serve the live Rerun web viewer on 127.0.0.1 and print its URL")
    g.add_argument("--spawn", action="store_true", help="open the native Rerun viewer instead (needs a display)")
    g.add_argument("--dashboard-expose", action="store_true",
                   help="bind the viewer's servers to all interfaces (0.0.0.0): reachable from other hosts")
    g.add_argument("--web-port", type=int, default=0, help="web viewer HTTP port (default: a free one)")
    g.add_argument("--grpc-port", type=int, default=0, help="Rerun gRPC port (default: a free one)")
    g.add_argument("--dashboard-hz", type=float, default=None, metavar="HZ",
                   help="scene frames per second sent to the viewer (default 2; recording.rrd keeps every frame)")
    g.add_argument("--dashboard-linger", type=float, default=0.0, metavar="S",
                   help="keep serving S seconds after the run (default 0; on a terminal: until Enter)")


def _add_cluster_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("where the runs go (world/runs/cluster.py, docs/deployment.md)")
    g.add_argument("--workers", type=int, default=None, metavar="W",
                   help="size of the local Dask cluster on 127.0.0.1 (default: one worker per core; 1: in this process)")
    g.add_argument("--cluster", default=None, metavar="tcp://HOST:8786",
                   help="an existing Dask scheduler: its workers, on any machines, run the runs")
    g.add_argument("--serial", action="store_true", help="run the runs one after the other in this process")


def _repeat(args: argparse.Namespace, sc: Scenario, overrides: list[str], out: Path) -> int:

    if args.repeat < 1:
        raise ScenarioError("--repeat: must be >= 1")
    where = Where(cluster=args.cluster, workers=args.workers, serial=args.serial)
    where.check()
    if args.engine != "batch" and (args.cluster is not None or (args.workers or 1) > 1):
        raise ScenarioError(f"--cluster/--workers: --engine {args.engine} repeats run one after the other in this "
                            "process (each run starts its own OS processes); use the batch engine on a cluster")
    base = sc.seed if args.repeat_key == "seed" else 0
    load_scenario(args.scenario, overrides + [f"{args.repeat_key}={base}"], seed=None)  # a bad key fails now
    seed_over = [f"seed={args.seed}"] if args.seed is not None and args.repeat_key != "seed" else []
    doc = run_repeat(lambda o: load_scenario(args.scenario, o), overrides + seed_over, args.repeat_key, base,
                     args.repeat, args.engine, out, where=where, quiet=args.quiet)
    s = doc["summary"]
    show = [k for k in ("com_error_mean", "connected_fraction", "collisions") if s.get(k) and s[k]["mean"] is not None]
    print(f"{doc['scenario']} x{doc['repeat']} ({doc['repeat_key']} = {doc['repeat_values'][0]}..): " +
          ", ".join(f"{k}={s[k]['mean']:.3g}+-{s[k]['std']:.2g}" for k in show))
    for g in doc["groups"]:
        tt, tf = g["tracking_time_s"], g["formation_time_s"]
        print(f"  group {g['id'] + 1}: t_T mean {tt['mean']} ({tt['missing']} never), t_F mean {tf['mean']} "
              f"({tf['missing']} never), D_tt mean {g['travel_distance']['mean']}")
    print(f"results in {out}/ (metrics.json with mean and spread, run-*/)")
    if doc["failed"]:
        print(failure_summary("swarm run --repeat", args.repeat,
                              [(f"{args.repeat_key}={f['value']}", f["error"]) for f in doc["failed"]]), file=sys.stderr)
        return 1
    return 0


def _export(run_dir: Path, mcap: Path) -> int:
    counts = export_mcap(run_dir, mcap)
    agents = sum(1 for t in counts if t.endswith("/odom"))
    print(f"swarm export: {mcap}: {sum(counts.values())} ROS 2 messages on {len(counts)} topics "
          f"({counts.get('/swarm/poses', 0)} PoseArray, {agents} agents' Odometry, "
          f"{counts.get('/diagnostics', 0)} metrics rows)")
    return 0


def _default_out(sc: Scenario, engine: str) -> Path:
    return Path("runs") / f"{sc.name}-{sc.control.law}-{engine}-{time.strftime('%Y%m%d-%H%M%S')}"


def _print_summary(doc: dict, out: Path) -> None:
    """The run's headline numbers with their units (world/runs/output.py), then where its files are."""
    print(headline_line(doc), flush=True)
    print(results_line(out), flush=True)


def _report(args: argparse.Namespace) -> int:

    if not args.reproduce and not args.dirs:
        raise ScenarioError("swarm report: give run folders, or --reproduce")
    if args.quick and not args.reproduce:
        raise ScenarioError("swarm report: --quick only goes with --reproduce")
    if args.seeds is not None and (args.seeds < 1 or not args.reproduce):
        raise ScenarioError("swarm report: --seeds K goes with --reproduce and needs K >= 1")
    where = Where(cluster=args.cluster, workers=args.workers, serial=args.serial)
    if not args.reproduce and (args.cluster is not None or args.workers is not None or args.serial):
        raise ScenarioError("swarm report: --cluster, --workers and --serial go with --reproduce")
    where.check()
    t0 = time.perf_counter()
    dirs = list(args.dirs)
    for d in dirs:  # before any run: a typo fails at once
        if not d.exists():
            raise ScenarioError(f"swarm report: {d}: no such folder")
    specs = None
    if args.claims is not None:
        if not args.reproduce:
            raise ScenarioError("swarm report: --claims goes with --reproduce")
        ids = [c.strip() for c in args.claims.split(",") if c.strip()]
        unknown = [c for c in ids if c not in CLAIMS]
        if unknown or not ids:
            raise ScenarioError(f"swarm report: --claims: unknown claim {', '.join(unknown) or '(none given)'} "
                                f"(known: {', '.join(CLAIMS)})")
        specs = list({(s.scenario, s.law, s.overrides, s.tag): s for c in ids for s in CLAIMS[c].runs}.values())
    if args.readme_table is not None and not args.readme_table.is_file():
        raise ScenarioError(f"swarm report: --readme-table {args.readme_table}: no such file")
    out = args.out
    if args.reproduce:
        out = out or Path("runs") / f"reproduce{'-quick' if args.quick else ''}-{time.strftime('%Y%m%d-%H%M%S')}"
        try:
            dirs += reproduce(out, quick=args.quick, quiet=args.quiet, specs=specs, seeds=args.seeds, where=where)
        except ReproduceFailed as exc:
            failed = str(exc)
            dirs += exc.dirs
        else:
            failed = ""
    path = build_report(dirs, out or Path("report"), quick=args.quick,
                        wall_s=time.perf_counter() - t0 if args.reproduce else None,
                        readme=args.readme_table)
    print(f"swarm report: {path} ({time.perf_counter() - t0:.0f} s)")
    if args.reproduce and failed:
        print(failed, file=sys.stderr)
        return 1
    return 0


def _agent_config(args: argparse.Namespace) -> int:
    """``swarm agent-config``: the agent config of a scenario, as TOML, for ``swarm-agent --config``."""
    import shlex


    sc = load_scenario(args.scenario, args.overrides, seed=args.seed)
    words = ["swarm", "agent-config", args.scenario, *(w for o in args.overrides for w in ("--set", o))]
    if args.seed is not None:
        words += ["--seed", str(args.seed)]
    header = (f"Agent config of scenario {sc.name!r}, made by: {shlex.join(words)}\n"
              f"Run a node with: swarm-agent --id K --connect tcp/ROUTER:7447 --run RUN --config FILE\n"
              "Every agent of the swarm needs the same file (and the world the same scenario).")
    text = dump_agent_config(agent_config(sc), header=header)
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.write_text(text)
        print(f"swarm agent-config: wrote {args.out} ({sc.swarm.n} agents, law {sc.control.law})", file=sys.stderr)
    return 0


def _learn(args: argparse.Namespace) -> int:
    """``swarm learn``: Chapter 5's learning episodes (batch or processes engine)."""
    import numpy as np


    overrides = list(args.overrides)
    if args.method is not None:
        overrides.append(f"learning.method={args.method!r}")
    sc = load_scenario(args.scenario, overrides, seed=args.seed)
    if sc.control.law != "predator_avoidance":
        raise ScenarioError(f"control.law: swarm learn runs the learning law predator_avoidance, not {sc.control.law!r}")
    episodes = args.episodes or sc.episodes.count
    if episodes < 1:
        raise ScenarioError("--episodes: must be >= 1")
    q0 = None
    if args.load_q is not None:
        files = sorted(args.load_q.glob("agent-*.npy"), key=lambda f: int(f.stem.split("-")[1]))
        if len(files) != sc.swarm.n:
            raise ScenarioError(f"--load-q: {args.load_q} holds {len(files)} agent tables, the scenario has "
                                f"{sc.swarm.n} agents")
        q0 = np.stack([np.load(f) for f in files])
    out = args.out or Path("runs") / f"{sc.name}-learn-{sc.learning.method}-{time.strftime('%Y%m%d-%H%M%S')}"
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=episodes, unit="episode", file=sys.stderr, dynamic_ncols=True)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        if args.engine == "processes":
            if q0 is not None:

                try:  # the batch engine's check, before any process starts
                    learned_memory(q0, sc.sim.dim, sc.learning, sc.swarm.n)
                except ValueError as exc:
                    raise ValueError(f"--load-q: {exc}") from None
            res = run_episodes_processes(sc, episodes, progress=progress, q0_dir=args.load_q,
                                         log=lambda m: print(m, file=sys.stderr))
        else:
            res = run_episodes(sc, episodes, progress=progress, q0=q0)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    finally:
        if bar is not None:
            bar.close()
    meta = write_learning_outputs(res, out, sc.learning.method, plots=not args.no_plots, overrides=overrides)
    print(summary_line(meta["summary"], sc.learning.method, sc.learning.divergence_bound))
    print(f"results in {out}/ (episodes.csv, metrics.json, q/{'' if args.no_plots else ', plots/'})")
    return 0


def _dashboard(args: argparse.Namespace) -> int:
    import asyncio

    import msgspec


    sc = load_scenario(args.scenario, args.overrides) if args.scenario else msgspec.convert({"name": "live"}, _Sc)
    out = args.out or Path("runs") / f"dashboard-{args.run}-{time.strftime('%Y%m%d-%H%M%S')}"

    tls = tls_files(str(args.tls), "dashboard") if args.tls is not None else None  # before the viewer opens
    dash = open_run_dashboard(sc, out / "recording.rrd", args, serve_default=True)
    try:
        n = asyncio.run(watch_live(args.connect, args.run, sc, dash, duration_s=args.duration,
                                   stop_on_end=not args.keep_after_stop, tls=tls))
        dash.close(keep_viewer=True)
        print(f"swarm dashboard: {n} frames; recording in {out / 'recording.rrd'}")
        linger(dash, args.dashboard_linger)
    except KeyboardInterrupt:
        pass
    finally:
        dash.close()
    return 0


def _bench_entry(name: str):
    """``swarm bench``'s code lives in bench/, above world/: found through the ``swarmsense.bench``
    entry points (pyproject.toml), never imported from here."""
    found = [ep for ep in entry_points(group="swarmsense.bench") if ep.name == name]
    if not found:
        raise ScenarioError("swarm bench: the bench package is not installed (install swarmsense from a source checkout)")
    return found[0].load()


def _log_to_stderr() -> None:
    """The world's warnings (an agent lost, a fault fired) as one ``swarm:`` line each on stderr;
    other libraries' log records keep Python's default handling."""
    sw = logging.getLogger("swarm")
    if not sw.handlers and not logging.getLogger().handlers:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(logging.Formatter("swarm: %(message)s"))
        sw.addHandler(h)
        sw.setLevel(logging.WARNING)
        sw.propagate = False


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="swarm", description="swarmsense: distributed mobile sensor networks over Zenoh")
    sub = ap.add_subparsers(dest="verb", required=True)

    run = sub.add_parser("run", help="run a scenario and write metrics.json, timeseries.csv, plots/")
    run.add_argument("scenario", help="scenario name (see `swarm scenarios`) or path to a .toml file")
    run.add_argument("--engine", choices=("batch", "processes", "vehicles"), default="batch",
                     help="vehicles: the world as simulated MAVLink vehicles (or Crazyflies under mocap: --set "
                          "vehicles.kind=crazyflie), bridges, realtime agents (world/engines/vehicles.py)")
    run.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>-<law>-<engine>-<time>)")
    run.add_argument("--seed", type=int, default=None)
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario key, e.g. --set swarm.n=60 --set control.law=no_com")
    run.add_argument("--repeat", type=int, default=None, metavar="R",
                     help="run R times varying --repeat-key; metrics.json gets mean and spread")
    run.add_argument("--repeat-key", default="seed", metavar="KEY",
                     help="the key varied by --repeat (default seed; e.g. partition.rs_seed)")
    _add_cluster_args(run)
    run.add_argument("--agents-per-process", type=int, default=None,
                     help="processes engine: node actors per OS process (each still a separate Zenoh node)")
    run.add_argument("--no-plots", action="store_true")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                     help="also write the run as a ROS 2 MCAP file (as swarm export --mcap)")
    _add_dashboard_args(run)

    demo = sub.add_parser("demo", help="the embedded demo: 30 Zenoh agent nodes, Multi-CoM through a gap")
    demo.add_argument("--out", type=Path, default=Path("runs/demo"))
    demo.add_argument("--engine", choices=("batch", "processes"), default="processes")
    demo.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    demo.add_argument("--no-plots", action="store_true")
    demo.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_dashboard_args(demo)

    dash = sub.add_parser("dashboard", help="watch a live deployment: subscribe to its truth and beliefs over Zenoh")
    dash.add_argument("--connect", action="append", required=True, metavar="ENDPOINT",
                      help="Zenoh router endpoint, e.g. tcp/127.0.0.1:7447")
    dash.add_argument("--run", required=True, help="the run id (key prefix swarm/<run>/)")
    dash.add_argument("--scenario", default=None, help="scenario of the run (obstacles, r = k d, metrics)")
    dash.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    dash.add_argument("--out", type=Path, default=None, help="folder for recording.rrd (default runs/dashboard-<run>-<time>)")
    dash.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    dash.add_argument("--keep-after-stop", action="store_true", help="do not end when the world broadcasts stop")
    dash.add_argument("--tls", type=Path, default=None, metavar="DIR",
                      help="mutual TLS with DIR/ca.crt and DIR/dashboard.crt/.key (`swarm certs`); tls/ endpoints")
    _add_dashboard_args(dash, default_serve=True)

    rep = sub.add_parser("report", help="figures and report.md comparing run folders with the claims of docs/claims.md")
    rep.add_argument("dirs", nargs="*", type=Path, help="run folders (or folders holding them)")
    rep.add_argument("--out", type=Path, default=None, help="report folder (default report/ or the --reproduce folder)")
    rep.add_argument("--reproduce", action="store_true", help="first run every scenario the claims need (batch engine)")
    rep.add_argument("--quick", action="store_true", help="with --reproduce: shrunk runs for CI (about a minute)")
    rep.add_argument("--seeds", type=int, default=None, metavar="K",
                     help="with --reproduce: run each scenario at K seeds, its own first (default 10; --quick: 1)")
    rep.add_argument("--claims", default=None, metavar="ID,ID,...",
                     help="with --reproduce: only the runs these claims need (e.g. C5.2,C5.2-visits)")
    rep.add_argument("--readme-table", type=Path, default=None, metavar="README",
                     help="also write the claims table into README (between its claims-table markers)")
    rep.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_cluster_args(rep)

    sub.add_parser("scenarios", help="list the bundled scenarios")
    ac = sub.add_parser("agent-config", help="write the agent config of a scenario (TOML for swarm-agent --config)")
    ac.add_argument("scenario", help="scenario name or .toml path")
    ac.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scenario key first, as for swarm run")
    ac.add_argument("--seed", type=int, default=None)
    ac.add_argument("--out", type=Path, default=None, help="file to write (default: standard output)")
    sw = sub.add_parser("sweep", help="grid of noise/radio settings x laws x repeats (batch engine, parallel)")
    sw.add_argument("scenario", help="scenario name or .toml path")
    sw.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="a scenario key and its values (repeatable); or a sweep-only alias, not a scenario key: "
                         "noise.sigma (every sensing.noise_*sigma* key, gaussian) or noise.bound "
                         "(sensing.noise_bound_m, bounded)")
    sw.add_argument("--laws", default="no_com,multi_com_shrink,multi_com_cohesion", help="comma-separated laws")
    sw.add_argument("--repeat", type=int, default=1, metavar="R", help="seeds seed..seed+R-1 per cell")
    sw.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    sw.add_argument("--out", type=Path, default=None, help="folder (default runs/sweep-<name>-<time>)")
    sw.add_argument("--quiet", action="store_true", help="only failed runs on the progress lines")
    _add_cluster_args(sw)
    learn = sub.add_parser("learn", help="Chapter 5 learning episodes: episodes.csv, metrics.json, q/")
    learn.add_argument("scenario", help="a scenario whose law is predator_avoidance, e.g. ch5_predator")
    learn.add_argument("--episodes", type=int, default=None, help="episodes to run (default: [episodes] count)")
    learn.add_argument("--method", default=None, choices=["independent", "independent_maf", "cooperative_literal",
                                                          "cooperative_sum", "cooperative_average"])
    learn.add_argument("--engine", choices=["batch", "processes"], default="batch",
                       help="batch: every agent in this process; processes: one Zenoh node per agent through "
                            "all episodes (the same numbers, slower)")
    learn.add_argument("--out", type=Path, default=None)
    learn.add_argument("--seed", type=int, default=None)
    learn.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    learn.add_argument("--load-q", type=Path, default=None, metavar="DIR",
                       help="start from the Q tables of an earlier run (its q/ folder)")
    learn.add_argument("--quiet", action="store_true")
    learn.add_argument("--no-plots", action="store_true")
    certs = sub.add_parser("certs", help="a private CA and mutual-TLS certificates for the router, world, "
                                         "bridge, dashboard and each agent (docs/security.md)")
    certs.add_argument("--out", type=Path, required=True, help="folder to write (keys mode 0600)")
    certs.add_argument("--agents", type=int, required=True, metavar="N", help="certificates agent-0 .. agent-N-1")
    certs.add_argument("--host", action="append", default=[], metavar="NAME_OR_IP",
                       help="another name or address the router is reached at (repeatable; "
                            "localhost and 127.0.0.1 are always in)")
    export = sub.add_parser("export", help="a run folder as a ROS 2 MCAP file (Foxglove, ros2 bag): truth, markers, metrics")
    export.add_argument("run_dir", type=Path, help="a run folder (swarm run --out)")
    export.add_argument("--mcap", type=Path, required=True, metavar="FILE", help="the .mcap file to write")
    bench = sub.add_parser("bench", help="throughput of both engines, ratios measured side by side (JSON)")
    bench.add_argument("--quick", action="store_true", help="small sizes only (a minute)")
    bench.add_argument("--out", type=Path, default=None, help="JSON file; the table (.md) and the plot (.png) "
                       "are written beside it (default bench/results/bench-<time>.json)")
    bench.add_argument("--only", action="append", default=None, metavar="PART",
                       help="run only this part of the suite (repeatable; e.g. batch, runtime)")
    bench.add_argument("--fuzz", action="store_true",
                       help="instead: fuzz every decoder and channel (bench/fuzz.py), crashes and rejections per channel")
    bench.add_argument("--payloads", type=int, default=100_000, metavar="N", help="--fuzz: payloads per channel")
    target = sub.add_parser("target", help="publish a scenario's [[targets]] paths as a virtual target (hardware runs)")
    add_target_arguments(target)
    args = ap.parse_args(argv)
    _log_to_stderr()

    try:
        if args.verb == "scenarios":
            for name in scenario_names():
                print(f"{name:24s} {load_scenario(name).description}")
            return 0
        if args.verb == "agent-config":
            return _agent_config(args)
        if args.verb == "certs":

            files = make_certs(args.out, args.agents, args.host)
            print(f"swarm certs: {len(files)} files in {args.out} (CA, router, world, bridge, dashboard, "
                  f"agent-0 .. agent-{args.agents - 1}); give each machine ca.crt and its own .crt/.key only")
            return 0
        if args.verb == "sweep":

            return sweep_main(args)
        if args.verb == "bench" and args.fuzz:
            if args.payloads < 1:
                raise ScenarioError(f"--payloads must be >= 1, got {args.payloads}")
            return _bench_entry("fuzz")(payloads=args.payloads, out=args.out)
        if args.verb == "bench":
            return _bench_entry("suite")(quick=args.quick, out=args.out, only=args.only)
        if args.verb == "target":
            return target_main(args)
        if args.verb == "report":
            return _report(args)
        if args.verb == "export":
            return _export(args.run_dir, args.mcap)
        if args.verb == "learn":
            return _learn(args)
        if args.verb == "dashboard":
            return _dashboard(args)
        if args.verb == "demo":
            sc = load_scenario("demo", args.overrides)
            print(f"swarm demo: {sc.swarm.n} agents, law {sc.control.law}, {sc.sim.steps} steps, engine {args.engine}")
            run_single(sc, args.engine, args.out, quiet=args.quiet, plots=not args.no_plots, args=args,
                       overrides=args.overrides, announce=lambda doc: _print_summary(doc, args.out))
            if not args.no_plots:
                print(f"look at {args.out / 'plots' / 'snapshots.png'} and {args.out / 'plots' / 'com_error.png'}")
            return 0
        overrides = [o for o in args.overrides if not is_vehicles_key(o)]
        vehicles = [o for o in args.overrides if is_vehicles_key(o)]
        if vehicles and (args.engine != "vehicles" or args.repeat is not None):
            raise ScenarioError(f"--set {vehicles[0].split('=', 1)[0]}: vehicles.* keys set the vehicles engine's "
                                "fleet; use them with --engine vehicles (and without --repeat)")
        if args.agents_per_process is not None:
            if args.agents_per_process < 1:
                raise ScenarioError("--agents-per-process: must be >= 1")
            overrides.append(f"process.agents_per_process={args.agents_per_process}")
        sc = load_scenario(args.scenario, overrides, seed=args.seed)
        out = args.out or _default_out(sc, args.engine)
        if args.repeat is not None:
            if args.mcap is not None:
                raise ScenarioError("--mcap goes with one run, not --repeat: export a run-*/ folder with swarm export")
            return _repeat(args, sc, overrides, out)
        if args.cluster is not None or args.workers is not None or args.serial:
            raise ScenarioError("--cluster, --workers and --serial go with --repeat (one run runs here)")
        run_single(sc, args.engine, out, quiet=args.quiet, plots=not args.no_plots, args=args,
                   overrides=overrides + vehicles, vehicle_overrides=vehicles,
                   announce=lambda doc: _print_summary(doc, out))
        if args.mcap is not None:
            _export(out, args.mcap)
        return 0
    except ValueError as exc:  # ScenarioError, CertError, TlsError
        print(f"swarm: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:  # LaunchError: a node failed to come up or died
        print(f"swarm: error: {exc}", file=sys.stderr)
        return 1
    except Interrupted as exc:  # the partial results are written and said so
        if argv is None:  # this is the process (console script, python -m): end it now (partial.exit_now)
            exit_now(exc.code)
        return exc.code
    except KeyboardInterrupt:
        print("swarm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
