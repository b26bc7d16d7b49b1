"""The claims of the dissertation's experiments, quoted in `swarm report` (report.md, report.html).

Copied from the project brief's list of claims (docs/claims.md holds the same text), so that the
report quotes the statement each verdict refers to without reading any file outside the repository.
tests/unit/test_report_parts.py checks that docs/claims.md still says the same.
"""

__all__ = ["CLAIM_TEXT", "CHECKED_HERE", "CHECKED_AGAIN", "notes_for"]

CLAIM_TEXT: dict[str, str] = {
    "C2.1": (
        'Single sensor, potential field (2.6)-(2.11): target on q = [210-70cos t, 80+70sin t], lambda1 = '
        '9, sensor from the origin: tracking error becomes small after ~33 iterations and stays small.'
    ),
    "C2.2": (
        '120 agents, random in [0,90]^2, d = 7.5 (r = 9), sine target q = [50+35t, 295-35 sin t] (0 <= t '
        '<= 8.5) and circle target q = [310-160 cos t, 255+160 sin t] (0 <= t <= 5), two obstacles with a'
        ' narrow gap on the path: the CoM-to-target error of Single-CoM (2.42) and Multi-CoM (2.43) is '
        "clearly smaller than No-CoM's (2.38) in the obstacle space, and more agents pass through the gap"
        ' at the same time. All three form an alpha-lattice, no collisions.'
    ),
    "C2.3": (
        'In free space the CoM of Single-CoM converges exponentially to the target (Theorem 2).'
    ),
    "C3.1": (
        'Minority of informed agents: 50 agents random in 120x120, d = 16, target at [450,450] with p_t ='
        ' [5,5]; 2 informed (closest to the target) after a rendezvous (Algorithm 3, option 2). Algorithm'
        ' 3 keeps C(t) = 1 throughout; algorithm (3.1) breaks the network (C(t) < 1), only informed '
        'agents reach the target. Without the damping term the informed agents overshoot and the network '
        'oscillates; with it the overshoot is (almost) gone. Also 7 agents, 2 informed.'
    ),
    "C3.2": (
        'Adaptive flocking (3.3)-(3.12): 50 agents in 100x100, d = 7, r = 8.5, line target q = [100+130t,'
        ' t], two obstacles with a gap narrower than the lattice: the network shrinks, passes, and '
        'recovers its size; connectivity, velocity matching and CoM tracking are kept. Regular flocking '
        '(2.38) gets stuck/fragments in the gap. Also 7 agents (d = 1.1 m).'
    ),
    "C3.3": (
        'SGGP split: 120 agents (90x90), d = 7.5, obstacles y_k = [220 300; 220 360; 250 120; 250 60], '
        'R_k = 16; target 1 sine from t = 0, target 2 = [85+35t, 55-35 sin t] appears at t = 1.26 '
        '(iteration 840): SGGP splits off exactly n/2 = 60 agents, chosen by seed growing from the border'
        ' agent closest to target 2, by message passing only; both groups keep their lattice (formation '
        'time t_F = 0), versus random selection (RS, averaged over 50 runs) that needs time to re-form. '
        'Table 3.1: SGGP max(t_T,t_F) sum 10.2 s vs RS 20.1 s (49% less); total travel distance SGGP '
        '14311.6 vs RS 15378.7 (7% shorter). Our numbers may differ in absolute value; the ordering and '
        'the rough size of the gaps must hold.'
    ),
    "C3.4": (
        'SGGP merge: target 2 disappears at t = 8.4 (iteration 4200): its group rejoins group 1 and the '
        'whole network tracks target 1 with small error. Also with Multi-CoM (3.19), 60 agents (50x50), d'
        ' = 6.5, r = 7.8: SGGP + Multi-CoM tracks better than SGGP + No-CoM in the obstacle space.'
    ),
    "C4.1": (
        '50 agents in 120x120, r = 19, d = 16 (Shrink: r_w = 3.4, d = r - 2 r_w = 12.2), Gaussian noise '
        'N(0, 1) on positions and velocities of self, neighbours and target; sine target q = [50+50t, '
        '295-50 sin t] (0..6) and circle q = [310-160 cos t, 255+160 sin t] (0..4): No-CoM loses '
        'connectivity (C(t) < 1) and tracks with big error; Multi-CoM-Cohesion (4.18) is connected after '
        '~5 iterations and stays connected, small error; Multi-CoM-Shrink (4.16) connected after ~6 '
        'iterations, smaller network, more neighbours per agent.'
    ),
    "C5.1": (
        "15 prey, 4 actions (4 safe places generated from the predator's heading), state [n_p, |N_i|], "
        "reward min(|N_i|, 6), d = 16, r = 19.2, predator faster than prey and heading for the network's "
        'centre, random deployments/obstacles/predator paths per episode: cooperative Q-learning (5.4) + '
        'majority action following agrees on one safe place by episode ~3 and keeps connectivity and '
        "topology (T = 0 while evading) afterwards, also when the predator's path and the obstacles "
        'change; independent Q-learning (5.3) does not agree even after 100 episodes.'
    ),
    "C5.2": (
        'Mean Delta-Q goes to zero (after ~2000 iterations) for cooperative learning, not for '
        'independent; global reward reaches a stable maximum (62 in the dissertation) for cooperative '
        'only. Theorem 4: stable for 0 < alpha < 1, 0 < gamma < 1/n.'
    ),
    "C6.1": (
        'Consensus filter 1 on a 10-node connected graph, one cell, truth 50, noise variance (||q_i - '
        'q_bar||^2 + c_v)/r_s^2 with c_v = 0.01, r_s = 1.6: every node converges to the weighted average '
        '(6.7); Weight Design 2 (6.21) converges in ~5 iterations, Design 1 (6.15) in ~300; the node with'
        ' fewest neighbours converges slowest. Consensus filter 2 (Metropolis, 6.26) converges to the '
        'plain average in ~40 iterations.'
    ),
    "C6.2": (
        'Mapping: field (6.1) with Theta = [30 10 8 20] and the four Gaussians of 6.6.2, 12x12 field, '
        '25x25 = 625 cells, flock led on a boustrophedon path (6.40): the map built with Algorithm 6 '
        '(weighted temporal average) has error close to a centralized fusion and smaller than with a '
        'normal (unweighted) average update; cells near the border have lower confidence and larger '
        'error.'
    ),
    "C6.3": (
        'Mapping with a minority of informed agents (Algorithm 3 + Algorithm 6), Theta = [20 50 35 40], '
        '11.1x10 field, 483 cells: the whole network follows two informed agents, stays connected and '
        'builds the map.'
    ),
    "C6.4": (
        'Active sensing, 10x9 field, 110 cells, confidence bounds 0.5e5 / 1.9e5: compared with normal '
        'cooperative sensing, the Distance Controller (Algorithm 7) and the Potential Controller with '
        'attraction (6.46) raise the lowest confidences; attraction + repulsion (6.48) also gives the '
        'most uniform confidence and fewer wasted measurements on high-confidence cells; higher '
        'confidence goes with lower map error.'
    ),
}
"""Claim id -> the claim as the brief states it."""

CHECKED_HERE: dict[str, str] = {
    "2": (
        'Checked here with an independent vectorised simulation (5 seeds each): the claim C2.2 holds — '
        'obstacle-window CoM error sine No/Single/Multi ~45 / 25 / 32, circle ~73 / 33 / 41, and more '
        'agents past the gap — with gains c1_alpha = 1500, c1_beta = 10000, c1_mt = c1_sc = c1_mc = 3 (c2'
        ' = 2 sqrt(c1)), obstacles for the sine at (220, 300) and (220, 360) with R = 16 (the layout the '
        'dissertation gives for the same sine path in 3.3.3). The stated ordering c1_alpha < c1_mt < '
        'c1_beta collapses the lattice (the linear tracking term overpowers the bounded alpha repulsion '
        'once c1_mt > ~0.45 c1_alpha). A fair comparison also runs No-CoM with its tracking gain matched '
        "to the CoM terms' total: then Multi-CoM's advantage mostly disappears (circle 41.4 vs 41.5), "
        "while Single-CoM's remains (sine 24.6 vs 34.3). Report both; that is a finding, not a failure."
    ),
    "3": (
        'Checked here (independent simulation, gains our own: c1_alpha = 1500, Algorithm 3 with K1 = '
        '0.95, K2 = K3 = 1000, K4 = 0.8): C3.1 holds only in a band of tracking gain — (3.1) breaks the '
        'network from c1_t ~ 5 (the 2 informed agents leave, the 48 others never reconnect); Algorithm 3 '
        'also breaks from c1_t >= 7 right after its K1 switch, but reconnects (71-90% of the time '
        'connected vs 0.5%). The overshoot is structural (2 of 50 agents feel the target: damping ratio '
        '~0.2, overshoot ~0.53 x distance); the damping term -K_dam p barely helps at K_dam = 10, and it '
        'damps absolute velocity, leaving a lag behind a moving target. SGGP (central reference, 50 '
        'lattices): the selected 60 are always connected, the remaining 60 only in ~66% (78% if sons are '
        'taken by distance, not id); total distance 0.92x random selection. Implement as written, report '
        'these regimes honestly, and offer corrected variants under their own names (e.g. damping '
        "relative to the target's velocity)."
    ),
    "4": (
        'Checked here (independent simulation, 5 seeds, gains c1_alpha = 1500, c1_t = c1_l = 3, c_pos = '
        '30, c_ve = 2 sqrt(30)): No-CoM loses connectivity under noise (connected ~57% / 46% of the time,'
        " sine / circle), Shrink and Cohesion never drop out after the initial gathering; Shrink's "
        'network is smaller (RMS radius 34.5 vs 45). Not literal: "connected after 5-6 iterations" — from'
        ' random placement the agents need ~200-250 steps at dt = 0.002 to gather (it holds only if an '
        'iteration means ~0.1 s, or counting starts after gathering); "more neighbours" holds on the '
        'estimated-position graph the agents use, not on the true one. Note: with c_pos = c1_l and c_ve ='
        ' c2_l, (4.18) is exactly No-CoM with summed gains (see 4.24), so Cohesion needs c_pos != c1_l to'
        ' mean anything; and the tracking advantage over No-CoM is the extra gain (a gain-matched No-CoM '
        'tracks the same). Report these.'
    ),
    "5": (
        'Checked here (independent episode simulator, partial: 30 episodes, few seeds; all gains our '
        'own): independent Q-learning never reaches agreement (~0.4) while every variant with majority '
        'action following (MAF) mostly does (0.92-0.99), but an ablation "independent + MAF" without any '
        'Q sharing does as well: MAF does the work. The literal update (5.4) written back into Q_i grows '
        'geometrically (~2.85x per round on a 15-agent lattice at alpha = 0.5, gamma = 0.05; 3e16 by '
        "episode 30), and Theorem 4's proof uses an all-to-all sum and drops the write-back (done "
        'correctly, the aggregated system is stable for any gamma < 1, so gamma < 1/n is an artefact). '
        'Algorithm 5 as printed resets Q every episode, which rules out learning across episodes. Mean '
        '|Delta Q| plateaus (~0.3) with a constant alpha. A faithful, sane implementation keeps Q_i '
        'updated by (5.3) and uses the neighbour sum (or average) as a separate table for choosing '
        'actions; implement the literal one too, under its own name, and show what it does.'
    ),
}
"""Chapter -> the brief's "Checked here" note (an independent simulation's expectations)."""

CHECKED_AGAIN: tuple[str, ...] = (
    (
        'C3.1 depends on the deployment: with ch3_mia as bundled, Algorithm 3 stayed connected after the '
        'rendezvous in 11 of 11 seeds; law (3.1) broke in 5 of 11 and stayed connected in 6. One seed '
        'proves nothing either way: report "holds in k of n deployments".'
    ),
    (
        'C2.2 / C3.4 with a gain-matched No-CoM (c1_mt = 6, c2 = 4 sqrt(3)): Single-CoM still wins (sine '
        '23.5 vs 32.8 m, circle 39.4 vs 45.7 m); Multi-CoM does not (sine 36.5 vs 32.8 m, circle 46.9 vs '
        "45.7 m; C3.4 groups 19.8 / 38.4 m vs 12.8 / 32.1 m). Multi-CoM's edge over plain No-CoM is its "
        'extra gain.'
    ),
    (
        'C4.1: gating neighbours on true distance (the radio) as well as on estimated distance makes '
        "No-CoM lose connectivity faster than the dissertation's Figure 4.1 model (estimated distance "
        'only): connected fraction 0.25 -> 0.60 (sine), 0.18 -> 0.45 (circle) when only the estimate '
        'gates.'
    ),
    (
        "Table 3.1's D_tt (1185.6 for G1) cannot be a summed path length of 60 agents over 1.2 s at ~36 "
        'm/s (> 2,600 m): the definition is ambiguous; name the reading used.'
    ),
    (
        'C3.2 over seeds 4 and 21-27 of ch3_adaptive as bundled: adaptive connected and regular not in 2 '
        'of 8; at seed 21 the adaptive law fragmented (C = 0.65, CoM error 135 m) and the regular one did'
        " not; the adaptive law's lower final CoM error (6 of 8) comes with c1_mt' = 2 c1_mt."
    ),
    (
        'C2.2 over 6 more seeds on each path: the stated ordering held 12 of 12; Single-CoM beat the '
        'gain-matched No-CoM 12 of 12, Multi-CoM 5 of 12 (mean 32.7 vs 33.6 m sine, 46.3 vs 45.5 m '
        'circle).'
    ),
)
"""The brief's "Checked again against the project's own runs" notes (each names its claims)."""


def notes_for(claim_id: str) -> list[str]:
    """The brief's notes that name ``claim_id``: its chapter's "Checked here", the "Checked again" lines."""
    chapter = claim_id[1:].split(".")[0]
    out = [CHECKED_HERE[chapter]] if claim_id in CHECKED_HERE.get(chapter, "") else []
    return out + [n for n in CHECKED_AGAIN if claim_id in n.split(":")[0]]
