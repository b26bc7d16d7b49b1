"""Claim C4.1 (Chapter 4: noise-robust flocking) for the report."""

from __future__ import annotations

import math
from pathlib import Path


from world.report.claims import Claim, MATCHED, MATCHED_TAG, Run, RunSpec, Verdict, find, plot_series

__all__ = ["CLAIMS"]

CLAIMS: list[Claim] = []
"""This chapter's claims, in the report's order (world/report/registry.py assembles every chapter's)."""


_C41_LAWS = ("no_com", "multi_com_shrink", "multi_com_cohesion")
_GATE = ("radio.gate='estimated'",)


def _c41(runs: list[Run], figdir: Path) -> Verdict | None:
    parts: dict[str, bool] = {}
    text, figs, numbers, covered = [], [], {}, False

    def part(name: str, ok: bool) -> None:
        parts[name] = parts.get(name, True) and bool(ok)

    for name in ("ch4_sine", "ch4_circle"):
        got = {law: find(runs, name, law) for law in _C41_LAWS}
        if any(r is None for r in got.values()):
            continue
        covered = True
        short = name.removeprefix("ch4_")
        s = {law: r.summary for law, r in got.items()}
        no, sh, co = (s[k] for k in _C41_LAWS)
        part("No-CoM loses connectivity (connected < 60%)", (no.get("connected_fraction") or 0) < 0.6)
        part("Shrink connects and stays connected", sh.get("connected_from_step") is not None)
        part("Shrink and Cohesion connected > 75%", (co.get("connected_fraction") or 0) > 0.75
             and (sh.get("connected_fraction") or 0) > 0.75)
        part("Shrink's network smaller", (sh.get("rms_radius_late") or 1e9) < (co.get("rms_radius_late") or 0))
        numbers.update({f"{short} connected No-CoM": no["connected_fraction"], f"{short} Shrink": sh["connected_fraction"],
                        f"{short} Cohesion": co["connected_fraction"]})
        line = (f"{name}: connected fraction No / Shrink / Cohesion {no['connected_fraction']:.2f} / "
                f"{sh['connected_fraction']:.2f} / {co['connected_fraction']:.2f}; first C = 1 at step "
                f"{no.get('first_connected_step')} / {sh.get('first_connected_step')} / {co.get('first_connected_step')}; "
                f"late RMS radius {no.get('rms_radius_late', math.nan):.1f} / {sh.get('rms_radius_late', math.nan):.1f} / "
                f"{co.get('rms_radius_late', math.nan):.1f} m; late CoM error {no.get('com_error_mean_late', math.nan):.1f} / "
                f"{sh.get('com_error_mean_late', math.nan):.1f} / {co.get('com_error_mean_late', math.nan):.1f} m")
        curves = {"No-CoM": got["no_com"], "Shrink (4.16)": got["multi_com_shrink"],
                  "Cohesion (4.18)": got["multi_com_cohesion"]}
        matched = find(runs, name, "no_com", MATCHED_TAG)
        if matched is not None:
            mx = matched.summary
            part("Cohesion connected more than gain-matched No-CoM",
                 (co.get("connected_fraction") or 0) > (mx.get("connected_fraction") or 0))
            line += (f"; gain-matched No-CoM (c1_mt = 6, c2_mt = 4 sqrt 3): connected {mx['connected_fraction']:.2f}, "
                     f"late CoM error {mx.get('com_error_mean_late', math.nan):.1f} m")
            numbers[f"{short} matched No-CoM"] = mx["connected_fraction"]
            curves["No-CoM, gain-matched"] = matched
        gated = {law: find(runs, name, law, "estgate") for law in _C41_LAWS}
        if all(r is not None for r in gated.values()):
            g = {law: r.summary.get("connected_fraction") or 0.0 for law, r in gated.items()}
            part("No-CoM loses connectivity with the estimated-distance gate", g["no_com"] < 0.6)
            line += (f"; estimated-distance gate (radio.gate = 'estimated', Figure 4.1): connected No / Shrink / "
                     f"Cohesion {g['no_com']:.2f} / {g['multi_com_shrink']:.2f} / {g['multi_com_cohesion']:.2f}")
            numbers[f"{short} No-CoM, estimated gate"] = g["no_com"]
            curves["No-CoM, estimated-distance gate"] = gated["no_com"]
        text.append(line)
        figs.append(plot_series(curves, "connectivity", figdir / f"c4_1_{name}_connectivity.png",
                                 f"C4.1 {name}: C(t) under N(0,1) noise", "C(t)", shade=None))
    if not covered:
        return None
    return Verdict("; ".join(text), all(parts.values()), figs,
                   "'connected after ~5-6 iterations' is not literal: from random placement the agents need "
                   "80-345 steps at dt = 0.002 to gather; 'more neighbours' holds on the estimated-position "
                   "graph only. Default radio: a neighbour needs true distance <= r (the link) and estimated distance "
                   "<= r; the dissertation gates on the estimated distance only (radio.gate = 'estimated')",
                   parts=parts, numbers=numbers)


_Q41 = ("sim.record_every=10",)
CLAIMS.append(Claim("C4.1", "Under N(0,1) noise No-CoM loses connectivity; Multi-CoM-Cohesion (4.18) and Multi-CoM-Shrink "
               "(4.16) connect and stay connected, Shrink with a smaller network. Baselines beside it: a gain-matched "
               "No-CoM and the estimated-distance radio gate.",
               tuple(RunSpec(name, law, quick_overrides=_Q41) for name in ("ch4_sine", "ch4_circle") for law in _C41_LAWS)
               + tuple(RunSpec(name, "no_com", MATCHED, _Q41, tag=MATCHED_TAG) for name in ("ch4_sine", "ch4_circle"))
               + tuple(RunSpec(name, law, _GATE, _Q41, tag="estgate", full_only=True)
                       for name in ("ch4_sine", "ch4_circle") for law in _C41_LAWS), _c41,
               theirs="No-CoM C(t) < 1; Cohesion and Shrink connected after ~5-6 iterations, Shrink smaller "
                      "(Figures 4.2, 4.4)"))
