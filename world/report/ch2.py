"""Claims C2.1-C2.3 (Chapter 2: flocking with No-, Single- and Multi-CoM tracking, obstacles) for the report."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from world.report.claims import Claim, MATCHED, MATCHED_TAG, Run, RunSpec, Verdict, find, plot_series

__all__ = ["CLAIMS"]

CLAIMS: list[Claim] = []
"""This chapter's claims, in the report's order (world/report/registry.py assembles every chapter's)."""


_C22_LAWS = ("no_com", "single_com", "multi_com")
_LATTICE_D_M = 7.5


def _catch_up(run: Run) -> tuple[int | None, float]:
    """(first recorded iteration from which the tracking error stays below 10 m, max error afterwards)."""
    err, steps = run.series["com_error"], run.series["step"]
    small = err < 10.0
    settle = next((i for i in range(len(err)) if small[i:].all()), None)
    return (None, math.nan) if settle is None else (int(steps[settle]), float(err[settle:].max()))


def _floor(run: Run, from_iteration: int) -> float:
    """Mean tracking error from ``from_iteration`` on (the error floor once caught up)."""
    keep = run.series["step"] >= from_iteration
    return float(np.mean(run.series["com_error"][keep]))


def _c21(runs: list[Run], figdir: Path) -> Verdict | None:
    run = find(runs, "ch2_single_sensor")
    if run is None or "com_error" not in run.series:
        return None
    err, steps = run.series["com_error"], run.series["step"]
    exact = find(runs, "ch2_single_sensor", "potential_field", "exact")
    curves = {"potential field, literal (u = (p_r - p) / dt)": run}
    if exact is not None and "com_error" in exact.series:
        curves["potential field, exact velocity command"] = exact
    fig = plot_series(curves, "com_error", figdir / "c2_1_tracking_error.png",
                       "C2.1 single sensor: tracking error", "error [m]", log=True, shade=None)
    at33 = float(err[np.argmin(abs(steps - 33))]) if len(err) else math.nan
    it, after = _catch_up(run)
    if it is None:
        return Verdict(f"error never stays below 10 m (final {err[-1]:.1f} m)", False, [fig],
                       parts={"small and stays small": False, "after ~33 iterations": False})
    parts = {"small (< 10 m) and stays small": after < 10.0, "after ~33 iterations (<= 36)": it <= 36}
    text = (f"literal command: error < 10 m for good from iteration {it} (t = {run.series['t'][steps == it][0]:.1f} s), "
            f"max afterwards {after:.1f} m, mean afterwards {_floor(run, it):.2f} m; at iteration 33: {at33:.1f} m")
    numbers = {"catch-up iteration": it, "mean error afterwards [m]": _floor(run, it)}
    if exact is not None and "com_error" in exact.series:
        ie, ae = _catch_up(exact)
        text += (f"; exact command (control.velocity_command = 'exact'): "
                 + (f"from iteration {ie}, max afterwards {ae:.1f} m, mean afterwards {_floor(exact, ie):.2f} m"
                    if ie is not None else "never below 10 m for good"))
        numbers["catch-up iteration, exact"] = ie if ie is not None else math.nan
        numbers["mean error afterwards, exact [m]"] = _floor(exact, ie) if ie is not None else math.nan
    return Verdict(text, all(parts.values()), [fig],
                   "the velocity cap ||p_max|| = 77.8 m/s vs the target's 70 m/s sets the catch-up "
                   "(~41 iterations at dt = 0.1 s, see ch2_single_sensor.toml); the literal command u = (p_r - p)/dt on "
                   "a zero-order hold acts half a step late, which leaves the error floor; the exact command does not",
                   parts=parts, numbers=numbers)


def _c22(runs: list[Run], figdir: Path) -> Verdict | None:
    parts: dict[str, bool] = {}
    text, figs, numbers, covered = [], [], {}, False

    def part(name: str, ok: bool) -> None:
        parts[name] = parts.get(name, True) and bool(ok)

    for name in ("ch2_sine", "ch2_circle"):
        got = {law: find(runs, name, law) for law in _C22_LAWS}
        if any(r is None for r in got.values()):
            continue
        covered = True
        matched = find(runs, name, "no_com", MATCHED_TAG)
        s = {law: r.summary for law, r in got.items()}
        err = {law: s[law].get("com_error_obstacle_mean") for law in _C22_LAWS}
        gap = {law: s[law].get("past_gap_after_target") for law in _C22_LAWS}
        short = name.removeprefix("ch2_")
        if None in err.values() or None in gap.values():
            text.append(f"{name}: obstacle window or gap crossing not reached")
            part("obstacle window reached", False)
            continue
        part("Single < 0.7 x No-CoM error", err["single_com"] < 0.7 * err["no_com"])
        part("Multi < 0.85 x No-CoM error", err["multi_com"] < 0.85 * err["no_com"])
        part("more agents past the gap", gap["single_com"] > gap["no_com"] and gap["multi_com"] > gap["no_com"])
        coll = {law: s[law].get("collisions") for law in _C22_LAWS}
        dev = {law: s[law].get("deviation_energy_final") for law in _C22_LAWS}
        part("no collisions", all(c == 0 for c in coll.values()))
        part("alpha-lattice", all(d is not None and d < 0.01 * _LATTICE_D_M**2 for d in dev.values()))
        line = (f"{name}: CoM error in the obstacle window No/Single/Multi "
                f"{err['no_com']:.1f} / {err['single_com']:.1f} / {err['multi_com']:.1f} m; "
                f"agents past the gap 1 s after the target {gap['no_com']} / {gap['single_com']} / {gap['multi_com']}; "
                f"collisions {'/'.join(str(coll[k]) for k in _C22_LAWS)}; final lattice deviation energy "
                f"{' / '.join(f'{dev[k]:.3f}' for k in _C22_LAWS)} m^2")
        numbers.update({f"{short} error No-CoM": err["no_com"], f"{short} Single": err["single_com"],
                        f"{short} Multi": err["multi_com"]})
        labels = {"No-CoM (2.38)": got["no_com"], "Single-CoM (2.42)": got["single_com"],
                  "Multi-CoM (2.43)": got["multi_com"]}
        if matched is not None:
            em, gm = matched.summary.get("com_error_obstacle_mean"), matched.summary.get("past_gap_after_target")
            # The two halves of "beats" apart, so the reason says which one fails (and on which target).
            for law, who in (("single_com", "Single"), ("multi_com", "Multi")):
                part(f"{who}: smaller error than gain-matched No-CoM", em is not None and err[law] < em)
                part(f"{who}: as many past the gap as gain-matched No-CoM ({short})",
                     gm is None or gap[law] >= gm)
            line += (f"; gain-matched No-CoM (c1_mt = 6, c2_mt = 4 sqrt 3): error {em:.1f} m, {gm} past the gap"
                     if em is not None and gm is not None else "; gain-matched No-CoM: window not reached")
            numbers[f"{short} matched No-CoM"] = em if em is not None else math.nan
            labels["No-CoM, gain-matched"] = matched
        text.append(line)
        figs.append(plot_series(labels, "com_error", figdir / f"c2_2_{name}_com_error.png",
                                 f"C2.2 {name}: CoM-to-target error", "CoM error [m]"))
        if all("past_gap" in r.series for r in labels.values()):
            figs.append(plot_series(labels, "past_gap", figdir / f"c2_2_{name}_past_gap.png",
                                     f"C2.2 {name}: agents past the gap", "agents", shade=None))
    if not covered:
        return None
    return Verdict("; ".join(text), all(parts.values()), figs,
                   "'clearly smaller': Single < 0.7 x No-CoM and Multi < 0.85 x No-CoM; lattice: deviation "
                   "energy < 0.01 d^2; 'beats the gain-matched No-CoM': a smaller obstacle-window error and at least "
                   "as many agents past the gap as No-CoM with c1_mt = 6, c2_mt = 4 sqrt 3 (the CoM laws' total gain)",
                   parts=parts, numbers=numbers)


def _c23(runs: list[Run], figdir: Path) -> Verdict | None:
    run = find(runs, "ch2_free_space", "single_com")
    if run is None or "com_error" not in run.series:
        return None
    err = run.series["com_error"]
    e0, ef = float(err[0]), float(err[-1])
    half = len(err) // 2
    # exponential: log error falls roughly linearly; report the fitted rate over the first half
    t = run.series["t"]
    ok = np.isfinite(err[:half]) & (err[:half] > 0)
    rate = float(-np.polyfit(t[:half][ok], np.log(err[:half][ok]), 1)[0]) if ok.sum() > 2 else math.nan
    fig = plot_series({"Single-CoM (2.42)": run}, "com_error", figdir / "c2_3_free_space_com_error.png",
                       "C2.3 free space: CoM error (log scale)", "CoM error [m]", log=True, shade=None)
    parts = {"converges (< 2% of the initial error)": ef < 0.02 * e0, "exponential (fitted rate > 0)": rate > 0}
    return Verdict(f"CoM error {e0:.1f} m -> {ef:.3f} m after {t[-1]:.1f} s ({ef / e0:.2%} of the initial); "
                   f"fitted decay rate {rate:.2f} 1/s", all(parts.values()), [fig], parts=parts,
                   numbers={"final / initial error": ef / e0, "decay rate [1/s]": rate})


_C21_EXACT = ("control.velocity_command='exact'",)

CLAIMS.append(Claim("C2.1", "Single sensor with the potential field (2.6)-(2.11), circle target, lambda1 = 9: the "
               "tracking error becomes small after ~33 iterations and stays small.",
               (RunSpec("ch2_single_sensor", "potential_field", seeded=False),
                RunSpec("ch2_single_sensor", "potential_field", _C21_EXACT, tag="exact", seeded=False)), _c21,
               theirs="error small after ~33 iterations (Figures 2.2-2.3)"))
CLAIMS.append(Claim("C2.2", "120 agents, sine and circle targets, two obstacles with a narrow gap: the CoM-to-target "
               "error of Single-CoM (2.42) and Multi-CoM (2.43) is clearly smaller than No-CoM's (2.38) in "
               "the obstacle space, more agents pass the gap at the same time; all form an alpha-lattice, "
               "no collisions. Baseline beside it: No-CoM with the same total tracking gain.",
               tuple(RunSpec(name, law, quick_overrides=("sim.record_every=20",))
                     for name in ("ch2_sine", "ch2_circle") for law in _C22_LAWS)
               + tuple(RunSpec(name, "no_com", MATCHED, ("sim.record_every=20",), tag=MATCHED_TAG)
                       for name in ("ch2_sine", "ch2_circle")), _c22,
               theirs="Single/Multi-CoM clearly smaller error than No-CoM near obstacles, more agents through the gap "
                      "(Figures 2.6-2.7, no numbers)"))
CLAIMS.append(Claim("C2.3", "In free space the CoM of Single-CoM converges exponentially to the target (Theorem 2).",
               (RunSpec("ch2_free_space", "single_com", quick_overrides=("sim.record_every=20",)),), _c23,
               theirs="exponential convergence (Theorem 2)"))
