"""Claims C5.1-C5.2 (Chapter 5: cooperative Q-learning for predator avoidance) for the report."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from world.report.claims import Claim, Run, RunSpec, Verdict, find

__all__ = ["CLAIMS"]

CLAIMS: list[Claim] = []
"""This chapter's claims, in the report's order (world/report/registry.py assembles every chapter's)."""


_C5_METHODS = ("independent", "independent_maf", "cooperative_sum", "cooperative_literal")
_C5_SOFT_METHODS = ("independent", "independent_maf", "cooperative_sum")
"""Methods run on ch5_predator_soft, where disagreement can break the network (C5.1's connectivity)."""
_C5_EPISODES, _C5_SEEDS = 10, tuple(range(1, 11))


_VISITS = "learning.alpha_schedule='visits'"
"""C5.2's corrected variant: the decaying learning rate alpha / n_i(s, a) (agent/learning/params.py)."""
_C52_VISITS_METHODS = ("independent", "cooperative_sum")


def _c5_runs(scenario: str = "ch5_predator", methods: tuple[str, ...] = _C5_METHODS, extra: tuple[str, ...] = (),
             suffix: str = "") -> tuple[RunSpec, ...]:
    return tuple(RunSpec(scenario, "predator_avoidance", overrides=(f"learning.method={m!r}", *extra), tag=m + suffix,
                         episodes=_C5_EPISODES, seeds=_C5_SEEDS, quick_episodes=3, quick_seeds=(1, 2),
                         quick_overrides=("sim.steps=3000",))
                 for m in methods)


def _learning(runs: list[Run], scenario: str = "ch5_predator", methods: tuple[str, ...] = _C5_METHODS,
              suffix: str = "") -> dict[str, dict]:
    out = {}
    for m in methods:
        r = find(runs, scenario, "predator_avoidance", tag=m + suffix)
        if r is not None and r.doc.get("learning"):
            out[m] = r.doc["learning"]
    return out


def _late(per_seed: dict, key: str) -> list[float]:
    """Per seed, the mean of ``key`` over the second half of the episodes."""
    vals = []
    for s in per_seed.values():
        xs = s[key]
        vals.append(float(np.mean(xs[len(xs) // 2:])))
    return vals


def _plot_learning(got: dict[str, dict], key: str, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 3.4))
    for m, per_seed in got.items():
        arr = np.array([s[key] for s in per_seed.values()], dtype=float)
        ep = np.arange(arr.shape[1])
        mean = arr.mean(axis=0)
        ax.plot(ep, mean, marker="o", ms=3, label=f"{m} (mean of {arr.shape[0]} seeds)")
        ax.fill_between(ep, arr.min(axis=0), arr.max(axis=0), alpha=0.15)
    ax.set_xlabel("episode")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel(key)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _c51(runs: list[Run], figdir: Path) -> Verdict | None:
    got = _learning(runs)
    if "independent" not in got or "cooperative_sum" not in got:
        return None
    agree = {m: _late(s, "agreement") for m, s in got.items()}
    conn = {m: _late(s, "connectivity_final") for m, s in got.items()}
    group = {m: _late(s, "largest_group_final") for m, s in got.items() if all("largest_group_final" in x
                                                                               for x in s.values())}
    n = len(agree["cooperative_sum"])
    coop_ok = sum(a >= 0.9 for a in agree["cooperative_sum"])
    ind_ok = sum(a < 0.6 for a in agree["independent"])
    parts = [f"agreement over the second half of the episodes, per seed (mean): "
             + "; ".join(f"{m} {', '.join(f'{a:.2f}' for a in v)} ({np.mean(v):.2f})" for m, v in agree.items()),
             "final connectivity (mean over seeds): "
             + ", ".join(f"{m} {np.mean(v):.2f}" for m, v in conn.items()),
             "largest group at the end, share of the swarm (mean over seeds): "
             + ", ".join(f"{m} {np.mean(v):.2f}" for m, v in group.items()),
             f"cooperative_sum agrees (>= 0.9) in {coop_ok} of {n} seeds; independent stays below 0.6 in "
             f"{ind_ok} of {len(agree['independent'])}"]
    note = ("All gains, alpha, gamma, R2, speeds and the safe-place distance are ours (ch5_predator.toml). "
            "c1_alpha = 100: the network stays mostly connected even when agents disagree, so connectivity "
            "separates the methods less than agreement does; the connectivity part is judged on "
            "ch5_predator_soft (c1_alpha = 30, c1_mt = 5, prey capped at 25 m/s), where it can break.")
    soft = _learning(runs, "ch5_predator_soft", _C5_SOFT_METHODS)
    conn_ok = None
    if "independent" in soft and "cooperative_sum" in soft:
        s_conn = {m: _late(s, "connectivity_final") for m, s in soft.items()}
        s_group = {m: _late(s, "largest_group_final") for m, s in soft.items()}
        s_agree = {m: _late(s, "agreement") for m, s in soft.items()}
        better = sum(c > i for c, i in zip(s_group["cooperative_sum"], s_group["independent"]))
        conn_ok = np.mean(s_conn["cooperative_sum"]) > np.mean(s_conn["independent"])
        parts.append("ch5_predator_soft, second half of the episodes (mean over seeds): "
                     + "; ".join(f"{m} agreement {np.mean(s_agree[m]):.2f}, final C {np.mean(s_conn[m]):.2f}, "
                                 f"largest group {np.mean(s_group[m]):.2f}" for m in soft)
                     + f"; cooperative_sum keeps a larger group than independent in {better} of "
                       f"{len(s_group['cooperative_sum'])} seeds")
    if "independent_maf" in got:
        d = np.mean(agree["cooperative_sum"]) - np.mean(agree["independent_maf"])
        winner = "Q sharing (cooperative_sum)" if d > 0.05 else ("MAF alone (independent_maf)" if d < -0.05 else
                                                                "neither: a tie within 0.05")
        parts.append(f"ablation: independent_maf {np.mean(agree['independent_maf']):.2f} vs cooperative_sum "
                     f"{np.mean(agree['cooperative_sum']):.2f}, the better: {winner}")
        note += (" The fair baseline for the cooperative update is independent_maf (the same MAF, no Q sharing): "
                 "the claim credits (5.4) with agreement that the majority rounds produce.")
    figs = [_plot_learning(got, "agreement", figdir / "c5_1_agreement.png", "C5.1: agreement per episode"),
            _plot_learning(got, "connectivity_final", figdir / "c5_1_connectivity.png",
                           "C5.1: final connectivity per episode")]
    if soft:
        figs.append(_plot_learning(soft, "largest_group_final", figdir / "c5_1_soft_largest_group.png",
                                   "C5.1, ch5_predator_soft: largest group at the end (share of the swarm)"))
    holds = coop_ok == n and ind_ok == len(agree["independent"]) and conn_ok is not False
    verdict_parts: dict[str, object] = {"cooperative_sum agrees (>= 0.9)": (coop_ok, n),
                                        "independent does not agree (< 0.6)": (ind_ok, len(agree["independent"]))}
    if conn_ok is not None:
        verdict_parts["cooperative keeps more connectivity (soft lattice)"] = bool(conn_ok)
    if "independent_maf" in got:
        verdict_parts["Q sharing beats the MAF-only ablation (independent_maf) by > 0.05"] = bool(d > 0.05)
    return Verdict("; ".join(parts), bool(holds), figs, note, parts=verdict_parts,
                   numbers={f"agreement {m}": [float(a) for a in v] for m, v in agree.items()})


def _detector(runs: list[Run]) -> tuple[int, int, str] | None:
    """The divergence detector on the literal write-back: (seeds flagged where |Q| passed the bound,
    seeds where it passed, one line), from the per-episode q_abs_max / diverged of the learning run."""
    r = find(runs, "ch5_predator", "predator_avoidance", tag="cooperative_literal")
    if r is None or not r.doc.get("learning"):
        return None
    spec = next(s for s in _c5_runs() if s.tag == "cooperative_literal")
    bound = spec.resolve().learning.divergence_bound
    passed = flagged = 0
    first = []
    for s in r.doc["learning"].values():
        over = [e for e, q in enumerate(s["q_abs_max"]) if q > bound]
        if over:
            passed += 1
            flagged += bool(s.get("q_diverged"))
            first.append(s.get("q_diverged_episode"))
    return flagged, passed, (f"the divergence detector (|Q| > {bound:.3g} = 2 r_max / (1 - gamma)) flags "
                             f"cooperative_literal in {flagged} of the {passed} seeds where |Q| passes the bound "
                             f"(first flagged in episode {', '.join(str(e) for e in first)})")


def _c52(runs: list[Run], figdir: Path) -> Verdict | None:
    return _c52_check(runs, figdir, "")


def _c52_visits(runs: list[Run], figdir: Path) -> Verdict | None:
    return _c52_check(runs, figdir, "-visits")


def _c52_check(runs: list[Run], figdir: Path, suffix: str) -> Verdict | None:
    got = _learning(runs, methods=_C52_VISITS_METHODS if suffix else _C5_METHODS, suffix=suffix)
    if "cooperative_sum" not in got or "independent" not in got:
        return None
    parts, numbers = [], {}
    for m, per_seed in got.items():
        first = np.mean([s["dq_mean"][0] for s in per_seed.values()])
        last = np.mean([s["dq_mean"][-1] for s in per_seed.values()])
        reward = max(max(s["reward_final"]) for s in per_seed.values())
        qmax = max(max(s["q_abs_max"]) for s in per_seed.values())
        div = sum(bool(s["q_diverged"]) for s in per_seed.values())
        numbers[f"|dQ| last / first {m}"] = [s["dq_mean"][-1] / s["dq_mean"][0] for s in per_seed.values()
                                              if s["dq_mean"][0]]
        parts.append(f"{m}: mean |dQ| first -> last episode {first:.3g} -> {last:.3g}, max R {reward:.0f}, "
                     f"max |Q| {qmax:.3g}" + (f", diverged in {div} of {len(per_seed)} seeds" if div else ""))
    # Per seed: does each method's mean |dQ| fall below 0.1 x its first episode's?
    falls = {m: [s["dq_mean"][-1] < 0.1 * s["dq_mean"][0] for s in per_seed.values()] for m, per_seed in got.items()}
    # The claim is the contrast: one part, per seed (a plateau of every method is no contrast).
    contrast = [c and not i for c, i in zip(falls["cooperative_sum"], falls["independent"])]
    holds = all(contrast)
    verdict_parts = {"cooperative_sum Delta Q to zero (< 0.1 x the first episode's), independent's not":
                     (sum(contrast), len(contrast))}
    for m, f in falls.items():
        verdict_parts[f"ours: {m} Delta Q to zero (< 0.1 x the first episode's)"] = (sum(f), len(f))
    name = "c5_2" + suffix.replace("-", "_")
    what = "alpha / visits" if suffix else "constant alpha"
    figs = [_plot_learning(got, "dq_mean", figdir / f"{name}_dq.png", f"C5.2 ({what}): mean |Delta Q| per update, per episode"),
            _plot_learning(got, "reward_final", figdir / f"{name}_reward.png", f"C5.2 ({what}): global reward R at the end")]
    if suffix:
        ratio = {m: [s["dq_mean"][-1] / s["dq_mean"][0] for s in per_seed.values() if s["dq_mean"][0]]
                 for m, per_seed in got.items()}
        span = "; ".join(f"{m} {min(v):.2g}-{max(v):.2g} (below 0.1 in {sum(x < 0.1 for x in v)} of {len(v)})"
                         for m, v in ratio.items() if v)
        both = all(falls["independent"]) and all(falls["cooperative_sum"])
        note = ("Corrected variant: learning.alpha_schedule = 'visits', the rate alpha / n_i(s, a) of each table entry's "
                "n-th update (Robbins-Monro), so that |Delta Q| -> 0 is possible at all; the contrast with independent "
                "learning is then what the claim asserts. Same scenario, seeds and episodes as the method as written. "
                f"Mean |Delta Q| last / first episode: {span}."
                + (" Both fall: with a decaying rate |Delta Q| -> 0 is the rate's doing, for independent learners as "
                   "for cooperative ones, so the contrast the claim asserts does not appear." if both else ""))
    else:
        note = ("With a constant alpha the mean |Delta Q| plateaus instead of going to zero, for every method; "
                "the literal write-back of (5.4) grows without bound (Theorem 4's proof drops the write-back "
                "and uses an all-to-all sum). The dissertation's R = 62 is what a complete 15-agent hexagonal "
                "lattice gives (interior agents 6 neighbours, border agents fewer).")
        det = _detector(runs)
        if det is not None:
            flagged, passed, line = det
            parts.append(line)
            verdict_parts["ours: the detector flags the literal write-back in every seed where |Q| passes the bound"] = \
                (flagged, passed)
    return Verdict("; ".join(parts), bool(holds), figs, note, parts=verdict_parts, numbers=numbers)


CLAIMS.append(Claim("C5.1", "Cooperative Q-learning (5.4) + majority action following agrees on one safe place by episode "
               "~3 and keeps connectivity and topology afterwards; independent Q-learning (5.3) does not agree even "
               "after 100 episodes.", _c5_runs() + _c5_runs("ch5_predator_soft", _C5_SOFT_METHODS), _c51,
               theirs="cooperative agrees on one safe place by episode ~3; independent does not after 100 episodes",
               per_seed=False))
CLAIMS.append(Claim("C5.2", "Mean Delta-Q goes to zero for cooperative learning, not for independent; the global reward reaches "
               "a stable maximum for cooperative only.", _c5_runs(), _c52,
               theirs="mean Delta Q -> 0 and a stable maximum of R (cooperative only)", per_seed=False))
CLAIMS.append(Claim("C5.2-visits", "C5.2 with the decaying learning rate alpha / n_i(s, a): mean Delta-Q goes to zero for "
               "cooperative learning, not for independent.",
               _c5_runs(methods=_C52_VISITS_METHODS, extra=(_VISITS,), suffix="-visits"), _c52_visits,
               theirs="mean Delta Q -> 0 and a stable maximum of R (cooperative only)", per_seed=False,
               variant_of="C5.2", variant=_VISITS, baseline="independent Q-learning (5.3), same rate schedule",
               why="With a constant alpha |Delta Q| plateaus for every method (last / first far above 0.1: the as-written "
                   "row): no contrast "
                   "can show; a rate meeting the Robbins-Monro conditions lets |Delta Q| -> 0."))
