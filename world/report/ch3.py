"""Claims C3.1-C3.4 (Chapter 3: informed minorities, adaptive flocking, SGGP split and merge) for the report."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from world.report.claims import Claim, MATCHED, MATCHED_TAG, Run, RunSpec, Verdict, find, plot_series

__all__ = ["CLAIMS"]

CLAIMS: list[Claim] = []
"""This chapter's claims, in the report's order (world/report/registry.py assembles every chapter's)."""


def _c31(runs: list[Run], figdir: Path) -> Verdict | None:
    base, mia, nodamp = (find(runs, "ch3_mia", "informed_baseline"), find(runs, "ch3_mia", "mia"),
                         find(runs, "ch3_mia", "mia", "nodamp"))
    if base is None or mia is None:
        return None
    sb, sm = base.summary, mia.summary
    parts = {"Algorithm 3 keeps C = 1": sm.get("connectivity_min_from") == 1.0,
             "(3.1) breaks the network": (sb.get("connectivity_min_from") or 1.0) < 1.0}
    numbers = {"min C (3.1)": sb.get("connectivity_min_from", math.nan),
               "min C Algorithm 3": sm.get("connectivity_min_from", math.nan)}
    text = (f"after the rendezvous: (3.1) connected {sb.get('connected_fraction_from', 0):.0%} of the time "
            f"(min C = {sb.get('connectivity_min_from', 0):.2f}), Algorithm 3 {sm.get('connected_fraction_from', 0):.0%} "
            f"(min C = {sm.get('connectivity_min_from', 0):.2f})")
    note = "connectivity holds in a band of tracking gain (c1_t = 3 here; from c1_t = 5 Algorithm 3 also breaks, then reconnects)"
    if nodamp is not None and mia.doc.get("informed") and nodamp.doc.get("informed"):
        od, om = nodamp.doc["informed"]["overshoot_ratio"], mia.doc["informed"]["overshoot_ratio"]
        text += f"; informed agents' overshoot {od:.2f} x the initial distance without damping, {om:.2f} with it"
        parts["damping removes the overshoot (< 0.1 x)"] = om < 0.1
        numbers.update({"overshoot, no damping": od, "overshoot, damping": om})
        note += "; the overshoot is not '(almost) gone' with the damping term (Algorithm 2 damps absolute velocity)"
    figs = [plot_series({"(3.1)": base, "Algorithm 3": mia}, "connectivity", figdir / "c3_1_connectivity.png",
                         "C3.1: connectivity C(t), 2 of 50 informed", "C(t)", shade=None)]
    return Verdict(text, all(parts.values()), figs, note, parts=parts, numbers=numbers)


_C32_MATCHED = ("control.c1_mt=6.0",)
"""The regular law with the adaptive law's boosted tracking gain c1_mt' = 2 c1_mt (its c2 = 2 sqrt 6)."""


def _c32(runs: list[Run], figdir: Path) -> Verdict | None:
    ada, reg = find(runs, "ch3_adaptive", "adaptive"), find(runs, "ch3_adaptive", "no_com")
    if ada is None or reg is None:
        return None
    matched = find(runs, "ch3_adaptive", "no_com", MATCHED_TAG)
    sa, sr = ada.summary, reg.summary
    parts = {"adaptive stays connected": sa["connectivity_final"] == 1.0,
             "regular (2.38) fragments": sr["connectivity_final"] < 1.0,
             "adaptive error < 0.3 x regular": sa["com_error_final"] < 0.3 * sr["com_error_final"]}
    shrink = ""
    if "d_alpha_min" in ada.series:
        d = ada.series["d_alpha_min"]
        shrink = f"; smallest d_i^alpha {np.nanmin(d):.2f} vs {np.nanmax(d):.2f} (sigma-norm units), recovered at the end"
    numbers = {"final C adaptive": sa["connectivity_final"], "final C regular": sr["connectivity_final"],
               "final error adaptive [m]": sa["com_error_final"], "final error regular [m]": sr["com_error_final"]}
    curves = {"adaptive (3.12)": ada, "regular (2.38)": reg}
    extra = ""
    if matched is not None:
        sm = matched.summary
        parts["adaptive beats the regular law at c1_mt' = 2 c1_mt"] = (
            sa["connectivity_final"] >= sm["connectivity_final"] and sa["com_error_final"] < sm["com_error_final"])
        numbers["final error regular, c1_mt = 6 [m]"] = sm["com_error_final"]
        extra = (f"; regular law with the adaptive law's gain (c1_mt = 6): final C {sm['connectivity_final']:.2f}, "
                 f"final error {sm['com_error_final']:.1f} m, {sm.get('past_gap_final')} past the gap")
        curves["regular (2.38), c1_mt = 6"] = matched
    figs = [plot_series(curves, "com_error", figdir / "c3_2_com_error.png",
                         "C3.2: CoM error through an 18 m gap", "CoM error [m]")]
    return Verdict(f"final C = {sa['connectivity_final']:.2f} (adaptive) vs {sr['connectivity_final']:.2f} (regular); "
                   f"final CoM error {sa['com_error_final']:.1f} vs {sr['com_error_final']:.1f} m; agents past the gap "
                   f"{sa.get('past_gap_final')} vs {sr.get('past_gap_final')}{shrink}{extra}", all(parts.values()), figs,
                   "gap layout ours (18 m, ~2.6 d): with 12 m both laws leave agents stuck, with 24 m both pass. "
                   "Where the adaptive law fragments (seed 21: final C 0.65, 135 m) it is the law as written, not a "
                   "bug: agents squeezed into the gap drop below 3 alpha-neighbours and switch to the weak gains "
                   "(3.7)-(3.8), half the cohesion (c1_alpha' = c1_alpha / 2, our choice of the unspecified value) and "
                   "twice the tracking gain; the 15 agents through first race after the 130 m/s target while 35 stay "
                   "jammed in front of the obstacles for ~1.2 s. With c1_alpha' = c1_alpha seed 21 passes whole "
                   "(C 1.00, 13.8 m) but seeds 4 and 27 get worse (45 and 42 m), so no corrected variant is offered",
                   parts=parts, numbers=numbers)


def _group_line(doc: dict) -> str:
    def fmt(x: float | None, unit: str = " s") -> str:
        return "never" if x is None else f"{x:.2f}{unit}"

    return "; ".join(f"G{g['id'] + 1}: n = {g['size']}, t_T = {fmt(g['tracking_time_s'])}, t_F = "
                     f"{fmt(g['formation_time_s'])}, D_tt as summed path / per-agent path / CoM path / summed "
                     f"distance to the target at the split = {fmt(g['travel_distance'], '')} / "
                     f"{fmt(g.get('travel_distance_mean'), '')} / {fmt(g.get('travel_distance_com'), '')} / "
                     f"{fmt(g.get('target_distance_sum'), ' m')}"
                     for g in doc.get("groups", []))


_DTT_READINGS = (("travel_distance", "summed path"), ("travel_distance_mean", "per-agent path"),
                 ("travel_distance_com", "CoM path"), ("target_distance_sum", "summed distance to target"))
"""The readings of Table 3.1's D_tt (world/sim/groups.py group_summary): each is reported, none is chosen."""


def _dtt_total(doc: dict, key: str) -> float | None:
    """D_SGGP^t = D_tt^G1 + D_tt^G2 under one reading (None if a group has no value)."""
    vals = [g.get(key) for g in doc.get("groups", [])]
    return float(sum(vals)) if vals and all(v is not None for v in vals) else None


_C33_ITER840 = ("targets.1.appear_s=1.68",)
"""Target 2 at "iteration 840" (1.68 s at dt = 0.002), the dissertation's other statement of the time."""


def _split_line(run: Run, when: str) -> tuple[bool, str]:
    """Whether SGGP selected exactly n/2, and one line: how many, and why not (components)."""
    part, gs = run.doc.get("partition", {}), run.doc.get("groups", [])
    seeds = part.get("seeds") or ([part["seed"]] if part.get("seed") is not None else [])
    n = len(part.get("selected", []))
    exact = [g["size"] for g in gs] == [60, 60]
    line = f"target 2 at {when}: SGGP selected {n}"
    if len(seeds) > 1:
        line += (f" (the protocol graph had {len(seeds)} components when target 2 appeared: each elects its own "
                 f"seed, and a component smaller than Theta_S joins whole)")
    return exact, line


_C33_VARIANTS = ("sggp_wait", "sggp_connected")
"""C3.3's corrected variants (partition.method; agent/partition/reference.py)."""


def _c33_runs(method: str) -> tuple[RunSpec, ...]:
    over = (f"partition.method={method!r}",)
    return (RunSpec("ch3_sggp", "no_com", over, _Q, tag=method),
            RunSpec("ch3_sggp", "no_com", ("partition.method='rs'",), _Q, tag="rs"),
            RunSpec("ch3_sggp", "no_com", (*over, *_C33_ITER840), _Q, tag=f"{method}-iter840"))


def _c33(runs: list[Run], figdir: Path) -> Verdict | None:
    return _c33_check(runs, figdir, "")


def _c33_wait(runs: list[Run], figdir: Path) -> Verdict | None:
    return _c33_check(runs, figdir, "sggp_wait")


def _c33_connected(runs: list[Run], figdir: Path) -> Verdict | None:
    return _c33_check(runs, figdir, "sggp_connected")


def _c33_check(runs: list[Run], figdir: Path, method: str) -> Verdict | None:
    sg, rs = find(runs, "ch3_sggp", "no_com", method), find(runs, "ch3_sggp", "no_com", "rs")
    if sg is None or rs is None:
        return None
    gs = sg.doc.get("groups", [])
    part = sg.doc.get("partition", {})
    exact, split = _split_line(sg, "1.26 s")
    late = find(runs, "ch3_sggp", "no_com", f"{method}-iter840" if method else "iter840")
    formed = all(g["formation_time_s"] == 0.0 for g in gs)
    t_sggp = sum(max(g["tracking_time_s"] or math.inf, g["formation_time_s"] or 0.0) for g in gs)
    t_rs = sum(max(g["tracking_time_s"] or math.inf, g["formation_time_s"] or math.inf) for g in rs.doc.get("groups", []))
    parts = {"exactly n/2 by message passing": exact, "t_F = 0 for both groups": formed,
             "SGGP faster than RS (sum of max(t_T, t_F))": t_sggp < t_rs}
    if late is not None:
        exact_late, split_late = _split_line(late, "iteration 840 (1.68 s)")
        split += "; " + split_late
        parts["ours: exactly n/2 with target 2 at iteration 840"] = exact_late
        parts["ours: t_F = 0 for both groups at iteration 840"] = all(g["formation_time_s"] == 0.0
                                                                       for g in late.doc.get("groups", []))
    totals = []
    for key, what in _DTT_READINGS:
        a, b = _dtt_total(sg.doc, key), _dtt_total(rs.doc, key)
        if a is not None and b is not None and b > 0:
            totals.append(f"{what} {a:.0f} vs {b:.0f} ("
                          + (f"{1.0 - a / b:.0%} shorter)" if a <= b else f"{a / b - 1.0:.0%} longer)"))
            parts[f"ours: total D_tt ({what}) SGGP < RS"] = a < b
        else:
            totals.append(f"{what}: {'RS gives none (it never tracks within the run)' if a is not None else 'none'}")
    rs_dtt = "total D_tt SGGP vs RS (Table 3.1: 14311.6 vs 15378.7, 7% shorter): " + "; ".join(totals)
    label = f"SGGP ({method})" if method else "SGGP"
    figs = [plot_series({label: sg, "RS (one draw)": rs}, "com_error_g1",
                        figdir / f"c3_3{'_' + method if method else ''}_group2_error.png",
                        f"C3.3: group 2's CoM error to target 2{' (' + method + ')' if method else ''}", "error [m]",
                        shade=None)]
    numbers = {f"G{g['id'] + 1} t_T [s]": g["tracking_time_s"] if g["tracking_time_s"] is not None else math.nan
               for g in gs}
    numbers["SGGP selected"] = len(part.get("selected", []))
    if late is not None:
        numbers["SGGP selected, iteration 840"] = len(late.doc.get("partition", {}).get("selected", []))
    for key, what in _DTT_READINGS:  # Table 3.1's G1: 1185.6
        numbers[f"G1 D_tt as {what}"] = gs[0].get(key) if gs and gs[0].get(key) is not None else math.nan
    if method:
        return Verdict(f"{split}; {label} ({part.get('rounds')} rounds, {part.get('messages')} messages): "
                       f"{_group_line(sg.doc)}; RS: {_group_line(rs.doc)}; sum of max(t_T, t_F): {label} {t_sggp:.2f} s "
                       f"vs RS {'not reached in the run' if math.isinf(t_rs) else f'{t_rs:.2f} s'}; {rs_dtt}",
                       all(v for k, v in parts.items() if not k.startswith("ours:")), figs,
                       f"Corrected variant partition.method = '{method}' (agent/partition/reference.py): "
                       + ("a component smaller than Theta_S selects nobody; its agents wait and join their nearest "
                          "new neighbour's group once connected."
                          if method == "sggp_wait" else
                          "sggp_wait's straggler rule, and the group grows only by agents whose leaving keeps the "
                          "rest connected (no cut vertex of the remainder); the growth may stop short of Theta_S.")
                       + " Same scenario, thresholds and RS draw as the method as written.",
                       parts=parts, numbers=numbers)
    return Verdict(f"{split}; SGGP ({part.get('rounds')} rounds, {part.get('messages')} messages): {_group_line(sg.doc)}; "
                   f"RS: {_group_line(rs.doc)}; sum of max(t_T, t_F): SGGP {t_sggp:.2f} s vs RS "
                   f"{'not reached in the run' if math.isinf(t_rs) else f'{t_rs:.2f} s'}; {rs_dtt}",
                   all(v for k, v in parts.items() if not k.startswith("ours:")), figs,
                   "Theta_T = 40 m, Theta_F = 1 m^2 (ours); RS here is one draw (swarm run --repeat 50 "
                   "--repeat-key partition.rs_seed averages it): its random halves stay interleaved, held by the "
                   "alpha cohesion, so Table 3.1's finite RS times do not reproduce. D_tt four ways: the members' summed "
                   "path (what Table 3.1's 1185.6 cannot be: 60 agents x ~36 m/s x 1.2 s > 2,600 m), per agent, the "
                   "CoM's own path, and the members' summed distance to the target at the split (Table 3.1's wording: "
                   "'the total travel distance between all sensors in the each group and its target'). The text puts "
                   "target 2's appearance at t = 1.26 s and at iteration 840 (1.68 s at dt = 0.002): ch3_sggp.toml "
                   "uses the time; SGGP assumes a connected network, and at 1.26 s the swarm (random start at t = 0) "
                   "may still have stragglers, each its own component; the run at iteration 840 is beside it. SGGP keeps the "
                   "selected group connected, not the rest: at iteration 840 group 1 (the agents left) falls into 3-5 "
                   "pieces in seeds 1-3 (0.3 s after the split), so its t_F, which needs a connected group, never comes",
                   parts=parts, numbers=numbers)


def _window(run: Run, key: str) -> float:
    near = run.series.get("near_obstacle")
    vals = run.series.get(key)
    return float(np.nanmean(vals[near > 0])) if vals is not None and near is not None and (near > 0).any() else math.nan


def _c34(runs: list[Run], figdir: Path) -> Verdict | None:
    merge = find(runs, "ch3_sggp_merge", "no_com")
    multi, no = find(runs, "ch3_sggp_multi_com", "multi_com"), find(runs, "ch3_sggp_multi_com", "no_com")
    matched = find(runs, "ch3_sggp_multi_com", "no_com", MATCHED_TAG)
    if merge is None:
        return None
    final = [g["final_size"] for g in merge.doc.get("groups", [])]
    sm = merge.summary
    parts = {"groups merge, whole network tracks target 1": final[:1] == [sum(final)] and sm["connectivity_final"] == 1.0
             and sm["com_error_final"] < 15.0}
    text = (f"after target 2 vanishes: final group sizes {final}, C = {sm['connectivity_final']:.2f}, "
            f"CoM error to target 1 {sm['com_error_final']:.1f} m")
    numbers = {"merge: final CoM error [m]": sm["com_error_final"]}
    figs = []
    if multi is not None and no is not None:
        wm = [_window(multi, f"com_error_g{g}") for g in (0, 1)]
        wn = [_window(no, f"com_error_g{g}") for g in (0, 1)]
        parts["Multi-CoM beats No-CoM"] = all(a < b for a, b in zip(wm, wn))
        text += (f"; 60 agents, group CoM errors near obstacles Multi-CoM {wm[0]:.1f} / {wm[1]:.1f} m vs No-CoM "
                 f"{wn[0]:.1f} / {wn[1]:.1f} m")
        numbers.update({"G1 error Multi-CoM": wm[0], "G2 Multi-CoM": wm[1], "G1 No-CoM": wn[0], "G2 No-CoM": wn[1]})
        curves = {"SGGP + Multi-CoM": multi, "SGGP + No-CoM": no}
        if matched is not None:
            wx = [_window(matched, f"com_error_g{g}") for g in (0, 1)]
            parts["Multi-CoM beats gain-matched No-CoM"] = all(a < b for a, b in zip(wm, wx))
            text += f"; gain-matched No-CoM (c1_mt = 6, c2_mt = 4 sqrt 3) {wx[0]:.1f} / {wx[1]:.1f} m"
            numbers.update({"G1 matched No-CoM": wx[0], "G2 matched No-CoM": wx[1]})
            curves["SGGP + No-CoM, gain-matched"] = matched
        figs.append(plot_series(curves, "com_error_g0", figdir / "c3_4_multi_com_group1.png",
                                 "C3.4: group 1 CoM error", "error [m]"))
    return Verdict(text, all(parts.values()), figs, parts=parts, numbers=numbers)


_Q = ("sim.record_every=20",)
CLAIMS.append(Claim("C3.1", "Minority of informed agents: Algorithm 3 keeps C(t) = 1, (3.1) breaks the network; the "
               "damping term removes (almost) the informed agents' overshoot.",
               (RunSpec("ch3_mia", "informed_baseline", quick_overrides=_Q), RunSpec("ch3_mia", "mia", quick_overrides=_Q),
                RunSpec("ch3_mia", "mia", ("control.K_dam=0",), _Q, tag="nodamp")), _c31,
               theirs="Algorithm 3: C(t) = 1 throughout; (3.1): C(t) < 1; overshoot (almost) gone with damping"))
CLAIMS.append(Claim("C3.2", "Adaptive flocking shrinks through a gap narrower than the lattice and recovers; regular "
               "flocking (2.38) gets stuck or fragments. Baseline beside it: the regular law with the adaptive law's "
               "boosted tracking gain (c1_mt = 6).",
               (RunSpec("ch3_adaptive", "adaptive", quick_overrides=_Q), RunSpec("ch3_adaptive", "no_com", quick_overrides=_Q),
                RunSpec("ch3_adaptive", "no_com", _C32_MATCHED, _Q, tag=MATCHED_TAG)), _c32,
               theirs="shrinks, passes, recovers; regular flocking stuck or fragmented (no numbers)"))
CLAIMS.append(Claim("C3.3", "SGGP splits off exactly n/2 agents by message passing; both groups keep their lattice "
               "(t_F = 0), versus random selection that needs time to re-form (Table 3.1).",
               (RunSpec("ch3_sggp", "no_com", quick_overrides=_Q),
                RunSpec("ch3_sggp", "no_com", ("partition.method='rs'",), _Q, tag="rs"),
                RunSpec("ch3_sggp", "no_com", _C33_ITER840, _Q, tag="iter840")), _c33,
               theirs="Table 3.1, G1 / G2: SGGP D_tt 1185.6 / 13126, t_T 1.20 / 9.01 s, t_F 0 / 0; RS (mean of 50) "
                      "D_tt 1184.7 / 14194, t_T 1.00 / 11.77 s, t_F 8.35 / 11.13 s; sum of max(t_T, t_F) 10.2 vs 20.1 s"))
for _m, _why in (("sggp_wait", "At t = 1.26 s stragglers are separate components of the protocol graph: as written each "
                              "elects itself seed and joins whole, so 61-64 are selected instead of 60 (the as-written row counts the "
                              "seeds)."),
                 ("sggp_connected", "SGGP keeps the selected group connected, not the rest: at iteration 840 the agents "
                                    "left behind fall into 3-5 pieces and group 1's t_F never comes (the as-written row: t_F = 0 "
                                    "for both groups at iteration 840).")):
    CLAIMS.append(Claim(f"C3.3-{_m}", f"C3.3 with partition.method = '{_m}': exactly n/2 by message passing, both "
                        "groups keep their lattice (t_F = 0), faster than random selection (Table 3.1).",
                        _c33_runs(_m), {"sggp_wait": _c33_wait, "sggp_connected": _c33_connected}[_m],
                        theirs="Table 3.1: sum of max(t_T, t_F) SGGP 10.2 s vs RS 20.1 s; t_F 0 / 0",
                        variant_of="C3.3", variant=f"partition.method='{_m}'",
                        baseline="random selection (RS, one draw), the same scenario", why=_why))
CLAIMS.append(Claim("C3.4", "SGGP merge: when target 2 disappears its group rejoins group 1 and the whole network tracks "
               "target 1; SGGP + Multi-CoM tracks better than SGGP + No-CoM in the obstacle space (and than a "
               "gain-matched No-CoM, the fair baseline).",
               (RunSpec("ch3_sggp_merge", "no_com", quick_overrides=_Q),
                RunSpec("ch3_sggp_multi_com", "multi_com", quick_overrides=_Q),
                RunSpec("ch3_sggp_multi_com", "no_com", quick_overrides=_Q),
                RunSpec("ch3_sggp_multi_com", "no_com", MATCHED, _Q, tag=MATCHED_TAG)), _c34,
               theirs="merge, whole network tracks target 1; Multi-CoM better than No-CoM (Figures 3.21-3.22)"))
