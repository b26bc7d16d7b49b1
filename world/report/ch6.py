"""Claims C6.1-C6.4 (Chapter 6) for the report (world/report/registry.py), over several seeds.

Each claim runs its scenario at seeds 1..10 (``--quick``: seeds 1, 2 and shorter runs) and
reports each part of the claim as "holds in k of n". A claim holds only if every part holds
in every seed; the figure says which parts do not.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from world.report.claims import Claim, Run, RunSpec, Verdict, find

__all__ = ["CLAIMS"]

CLAIMS: list[Claim] = []
"""This chapter's claims, in the report's order (world/report/registry.py assembles every chapter's)."""

SEEDS = tuple(range(1, 11))
QUICK_SEEDS = (1,)
"""``--quick`` runs seed 1 only (C6.1: seeds 1 and 2, it is cheap): the suite stays fast."""
FILTERS = ("wd1", "wd2", "metropolis", "ratio")
ACTIVE = ("mapping_multi_com", "active_distance", "active_attract", "active_attract_repulse")


def _specs(scenario: str, law: str, tag: str, overrides: tuple[str, ...] = (), quick: tuple[str, ...] = (),
           quick_seeds: tuple[int, ...] = QUICK_SEEDS) -> tuple[RunSpec, ...]:
    return tuple(RunSpec(scenario, law, overrides=(*overrides, f"seed={s}"), quick_overrides=quick,
                         tag=f"{tag}s{s}", full_only=s not in quick_seeds) for s in SEEDS)


def _get(runs: list[Run], scenario: str, law: str, tag: str) -> dict[int, Run]:
    out = {}
    for s in SEEDS:
        hit = find(runs, scenario, law, f"{tag}s{s}")
        if hit is not None:
            out[s] = hit
    return out


def _k(flags: list[bool]) -> str:
    return f"{sum(flags)} of {len(flags)}"


def _parts(flags: dict[str, list[bool]]) -> dict[str, tuple[int, int]]:
    """Verdict.parts: each part's "holds in k of n" over the seeds."""
    return {name: (sum(v), len(v)) for name, v in flags.items()}


def _mean(xs) -> float:
    xs = [x for x in xs if x is not None]
    return float(np.mean(xs)) if xs else math.nan


def _spread(xs) -> str:
    xs = [x for x in xs if x is not None]
    if not xs:
        return "n/a"
    return f"{np.mean(xs):.3g} ({min(xs):.3g}-{max(xs):.3g})"


# --------------------------------------------------------------------------- C6.1

def _c61(runs: list[Run], figdir: Path) -> Verdict | None:
    got = _get(runs, "ch6_cf_test", "mapping_multi_com", "cf")
    if not got:
        return None
    f = {s: r.summary["filters"] for s, r in got.items()}
    deg = {s: r.summary["cf_test"]["degrees"] for s, r in got.items()}
    it = lambda name, key: [f[s][name][key] for s in f]  # noqa: E731
    wd2_fast = [v is not None and v <= 10 for v in it("wd2", "iterations_to_1e-3")]
    wd1_300 = [v is not None and 100 <= v <= 1000 for v in it("wd1", "iterations_to_1e-3")]
    to_67 = [abs(f[s][n]["limit_minus_weighted_average"]) < 1e-6 for s in f for n in ("wd1", "wd2")]
    slowest = [all(f[s][n]["slowest_node"] == int(np.argmin(deg[s])) for n in FILTERS) for s in f]
    metro = [abs(f[s]["metropolis"]["limit"] - f[s]["metropolis"]["plain_average"]) < 1e-9
             and (f[s]["metropolis"]["iterations_to_1e-6"] or 1e9) <= 60 for s in f]
    ratio = [abs(f[s]["ratio"]["limit_minus_weighted_average"]) < 1e-9 for s in f]
    parts = [
        f"iterations to 1e-3 / 1e-6 of each filter's own limit, mean (min-max) over {len(f)} seeds: "
        + "; ".join(f"{n} {_spread(it(n, 'iterations_to_1e-3'))} / {_spread(it(n, 'iterations_to_1e-6'))}"
                    for n in FILTERS),
        f"WD2 within ~5 (<= 10) iterations: {_k(wd2_fast)}",
        f"WD1 in ~300 (100-1000) iterations: {_k(wd1_300)}",
        f"WD1 and WD2 converge to (6.7): {_k(to_67)} (limit - E(6.7): WD1 "
        f"{_spread(it('wd1', 'limit_minus_weighted_average'))}, WD2 {_spread(it('wd2', 'limit_minus_weighted_average'))}; "
        f"WD1 reaches the plain average, WD2 pi^T m)",
        f"the node with fewest neighbours (node 3, 4 neighbours) is the slowest for every filter: {_k(slowest)}",
        f"Metropolis reaches the plain average within ~40 (<= 60) iterations: {_k(metro)}",
        f"ours: the ratio filter reaches (6.7) exactly: {_k(ratio)}",
    ]
    holds = all(wd2_fast) and all(wd1_300) and all(to_67) and all(slowest) and all(metro)
    return Verdict("; ".join(parts), holds, [], parts=_parts(
                       {"WD2 in ~5 iterations": wd2_fast, "WD1 in ~300": wd1_300, "WD1/WD2 reach (6.7)": to_67,
                        "fewest neighbours slowest": slowest, "Metropolis to the plain average": metro,
                        "ours: the ratio filter reaches (6.7)": ratio}),
                   numbers={f"{n} iterations to 1e-3": it(n, "iterations_to_1e-3") for n in ("wd1", "wd2", "metropolis")},
                   note=
                   "W is row-stochastic: CF1 converges to pi^T m, which is (6.7) only if pi ~ diag(W); the ratio "
                   "filter (sensing.filter = 'ratio') is the corrected filter")


CLAIMS.append(Claim("C6.1", "Consensus filter 1 on a 10-node graph, one cell (truth 50): every node converges to the weighted "
               "average (6.7); WD2 in ~5 iterations, WD1 in ~300; the node with fewest neighbours is the slowest; "
               "consensus filter 2 (Metropolis) reaches the plain average in ~40 iterations.",
               _specs("ch6_cf_test", "mapping_multi_com", "cf", quick=("metrics.cf_test_iterations=6000",),
                      quick_seeds=(1, 2)), _c61,
               theirs="all nodes reach (6.7); WD2 ~5 iterations, WD1 ~300, Metropolis ~40", per_seed=False))


# --------------------------------------------------------------------------- C6.2

_C62_QUICK = ("sim.steps=1500", "sim.record_every=500")


def _c62_runs() -> tuple[RunSpec, ...]:
    # --quick: wd2 (the claim's filter) and ratio only
    return tuple(spec for name in FILTERS
                 for spec in _specs("ch6_mapping", "mapping_multi_com", f"{name}",
                                    (f"sensing.filter={name!r}",), _C62_QUICK,
                                    QUICK_SEEDS if name in ("wd2", "ratio") else ()))


def _c62(runs: list[Run], figdir: Path) -> Verdict | None:
    per = {name: _get(runs, "ch6_mapping", "mapping_multi_com", name) for name in FILTERS}
    wd2 = per["wd2"]
    if not wd2:
        return None
    s = {k: r.summary for k, r in wd2.items()}
    close = [v["map_rmse"] <= 1.5 * v["map_rmse_centralized"] for v in s.values()]
    better = [v["map_rmse"] < v["map_rmse_normal_average"] for v in s.values()]
    border = [v["confidence_mean_border"] < v["confidence_mean_interior"]
              and v["map_rmse_border"] > v["map_rmse_interior"] for v in s.values()]
    table = "; ".join(f"{n}: {_spread([r.summary['map_rmse'] for r in per[n].values()])}" for n in FILTERS if per[n])
    parts = [
        f"filter wd2 (the dissertation's), weighted fusion, over {len(s)} seeds: map RMSE "
        f"{_spread([v['map_rmse'] for v in s.values()])}, centralized {_spread([v['map_rmse_centralized'] for v in s.values()])}, "
        f"normal average {_spread([v['map_rmse_normal_average'] for v in s.values()])}",
        f"close to centralized (<= 1.5x): {_k(close)}",
        f"smaller than the normal average: {_k(better)}",
        f"border cells lower confidence and larger error: {_k(border)} (confidence border / interior "
        f"{_mean([v['confidence_mean_border'] for v in s.values()]):.3g} / "
        f"{_mean([v['confidence_mean_interior'] for v in s.values()]):.3g}; RMSE "
        f"{_mean([v['map_rmse_border'] for v in s.values()]):.3g} / {_mean([v['map_rmse_interior'] for v in s.values()]):.3g})",
        f"map RMSE per filter: {table}",
        f"cells unobserved {_spread([v['cells_unobserved'] for v in s.values()])} of 625",
    ]
    return Verdict("; ".join(parts), all(close) and all(better) and all(border), [], parts=_parts(
        {"close to centralized": close, "better than the normal average": better, "border effect": border}),
        numbers={"map RMSE wd2": [v["map_rmse"] for v in s.values()],
                 "centralized": [v["map_rmse_centralized"] for v in s.values()],
                 "normal average": [v["map_rmse_normal_average"] for v in s.values()]})


CLAIMS.append(Claim("C6.2", "Mapping a 625-cell field with Algorithm 6 (weighted temporal average) behind a boustrophedon "
               "leader: error close to a centralized fusion and smaller than with a normal average; border cells "
               "have lower confidence and larger error.", _c62_runs(), _c62,
               theirs="error close to centralized fusion, below the normal average; border cells worse", per_seed=False))


# --------------------------------------------------------------------------- C6.3

def _c63(runs: list[Run], figdir: Path) -> Verdict | None:
    got = _get(runs, "ch6_mapping_mia", "mapping_mia", "")
    if not got:
        return None
    s = {k: r.summary for k, r in got.items()}
    conn = [(v.get("connectivity_min_from", v["connectivity_min"]) or 0) >= 1.0 for v in s.values()]
    follow = [(v.get("com_error_mean_late") or 1e9) <= 2.0 for v in s.values()]
    built = [v["cells_unobserved"] <= 0.1 * v["cells"] for v in s.values()]
    parts = [
        f"stays connected after the rendezvous: {_k(conn)}",
        f"the network's CoM follows the leader (late mean error <= 2 m): {_k(follow)} "
        f"({_spread([v.get('com_error_mean_late') for v in s.values()])} m)",
        f"map built (<= 10% of the 483 cells unobserved): {_k(built)} "
        f"(unobserved {_spread([v['cells_unobserved'] for v in s.values()])}; RMSE "
        f"{_spread([v['map_rmse'] for v in s.values()])} vs centralized "
        f"{_spread([v['map_rmse_centralized'] for v in s.values()])})",
    ]
    return Verdict("; ".join(parts), all(conn) and all(follow) and all(built), [], parts=_parts(
                       {"connected": conn, "follows the leader": follow, "map built": built}),
                   numbers={"late CoM error [m]": [v.get("com_error_mean_late") for v in s.values()],
                            "cells unobserved": [v["cells_unobserved"] for v in s.values()],
                            "map RMSE": [v["map_rmse"] for v in s.values()]}, note=
                   "with Algorithm 3's rendezvous first (option 2): from a random 2 m box the network is not "
                   "connected at the start and the uninformed agents drift off")


CLAIMS.append(Claim("C6.3", "Mapping with a minority of informed agents (Algorithm 3 + Algorithm 6), 483 cells: the network "
               "follows two informed agents, stays connected and builds the map.",
               _specs("ch6_mapping_mia", "mapping_mia", "", quick=("sim.steps=3000", "sim.record_every=500")), _c63,
               theirs="follows the 2 informed agents, stays connected, builds the map", per_seed=False))


# --------------------------------------------------------------------------- C6.4

_C64_QUICK = ("sim.steps=1500", "sim.record_every=500")


_MEAN_SCALE = "sensing.confidence_scale='mean'"
"""C6.4's corrected variant: W_d^L / W_d^H in the run's own confidence scale (agent/mapping/active.py)."""


def _c64_runs(tag: str = "", overrides: tuple[str, ...] = ()) -> tuple[RunSpec, ...]:
    return tuple(spec for law in ACTIVE for spec in _specs("ch6_active", law, tag, overrides, quick=_C64_QUICK))


def _c64(runs: list[Run], figdir: Path) -> Verdict | None:
    return _c64_check(runs, "")


def _c64_mean(runs: list[Run], figdir: Path) -> Verdict | None:
    return _c64_check(runs, "mean")


def _c64_check(runs: list[Run], tag: str) -> Verdict | None:
    per = {law: _get(runs, "ch6_active", law, tag) for law in ACTIVE}
    seeds = sorted(set.intersection(*(set(v) for v in per.values())))
    if not seeds:
        return None
    s = {law: [per[law][k].summary for k in seeds] for law in ACTIVE}
    normal, dist, att, ar = (s[law] for law in ACTIVE)
    raise_d = [d["confidence_min"] > n["confidence_min"] for d, n in zip(dist, normal)]
    raise_a = [a["confidence_min"] > n["confidence_min"] for a, n in zip(att, normal)]
    uniform = [min(ACTIVE, key=lambda law, i=i: s[law][i]["confidence_cv"] or 1e9) == "active_attract_repulse"
               for i in range(len(seeds))]
    fewer = [r["wasted_measurements"] < a["wasted_measurements"] for r, a in zip(ar, att)]
    corr = [(r.get("confidence_error_spearman") or 0) < 0 for r in ar]
    row = lambda key: ", ".join(f"{law} {_spread([v[key] for v in s[law]])}" for law in ACTIVE)  # noqa: E731
    parts = [
        f"over {len(seeds)} seeds, confidence min: {row('confidence_min')}",
        f"confidence CV: {row('confidence_cv')}",
        f"wasted measurements (> W_d^H): {row('wasted_measurements')}",
        f"map RMSE: {row('map_rmse')}",
        f"Distance Controller raises the lowest confidence: {_k(raise_d)}",
        f"attraction (6.46) raises it: {_k(raise_a)}",
        f"attraction + repulsion (6.48) the most uniform (lowest CV): {_k(uniform)}",
        f"(6.48) fewer wasted measurements than (6.46): {_k(fewer)}",
        f"higher confidence, lower error (Spearman rho < 0 over cells, (6.48)): {_k(corr)} "
        f"(rho {_spread([r.get('confidence_error_spearman') for r in ar])})",
    ]
    holds = all(raise_d) and all(raise_a) and all(uniform) and all(fewer) and all(corr)
    return Verdict("; ".join(parts), holds, [], parts=_parts(
                       {"Distance Controller raises the minimum": raise_d, "attraction raises the minimum": raise_a,
                        "(6.48) most uniform": uniform, "(6.48) fewer wasted": fewer, "confidence vs error": corr}),
                   numbers={**{f"min confidence {law.removeprefix('active_').replace('mapping_multi_com', 'normal')}":
                               [v["confidence_min"] for v in s[law]] for law in ACTIVE},
                            "CV (6.46)": [v["confidence_cv"] for v in att], "CV (6.48)": [v["confidence_cv"] for v in ar]},
                   note=
                   "Corrected variant sensing.confidence_scale = 'mean': W_d^L / W_d^H are the printed pair over its "
                   "midpoint (0.417 and 1.583) times each agent's mean confidence over the cells it has seen, so the "
                   "bounds are in the run's own confidence scale and (6.48)'s repulsion acts; the wasted measurements "
                   "count against that W_d^H (for every law, so they compare)." if tag else
                   "bounds W_d^L / W_d^H are the printed 0.5e5 / 1.9e5 divided by 100 (our confidence unit: "
                   "sum over measurement steps of the observers' average 1/V, one step every 0.05 s); with them no "
                   "cell under (6.46) exceeds W_d^H, so (6.48) equals (6.46); with W_d^H = 700 (seed 1) the repulsion "
                   "lowers the CV 0.65 -> 0.58 and the wasted measurements 2295 -> 1701")


CLAIMS.append(Claim("C6.4", "Active sensing on a 110-cell field: the Distance Controller (Algorithm 7) and attraction (6.46) "
               "raise the lowest confidences over normal cooperative sensing; attraction + repulsion (6.48) gives "
               "the most uniform confidence and fewer wasted measurements; higher confidence, lower error.",
               _c64_runs(), _c64,
               theirs="Algorithm 7 and (6.46) raise the lowest confidence; (6.48) most uniform with fewer wasted "
                      "measurements", per_seed=False))
CLAIMS.append(Claim("C6.4-mean", "C6.4 with W_d^L / W_d^H in the run's own confidence scale: (6.48) gives the most "
               "uniform confidence and fewer wasted measurements; Algorithm 7 and (6.46) raise the lowest confidences.",
               _c64_runs("mean", (_MEAN_SCALE,)), _c64_mean,
               theirs="Algorithm 7 and (6.46) raise the lowest confidence; (6.48) most uniform with fewer wasted "
                      "measurements", per_seed=False, variant_of="C6.4", variant=_MEAN_SCALE,
               baseline="normal cooperative sensing (6.40) and attraction alone (6.46), the same bounds",
               why="With the printed bounds (in our unit) no cell ever exceeds W_d^H, so (6.48) equals (6.46) and "
                   "'most uniform, fewer wasted' never holds (the as-written row)."))
