"""The ``[learning]`` table: every parameter of Chapter 5's learning, one default each.

One declaration for the future scenario ``[learning]`` table and an agent config's
``[learning]`` (like ``FlockingParams`` for ``[control]``). Strict: unknown keys, wrong types
and out-of-range values are errors when decoding (TOML, msgpack, ``msgspec.convert``);
constructing the struct directly does not check ranges (msgspec's rule, as for
``FlockingParams``).

The methods (what each row does per learning step; MAF = Algorithm 4, agent.learning.maf):

* ``independent``: Q_i by (5.3); the action from Q_i(s_i, .); no MAF.
* ``independent_maf``: Q_i by (5.3); the action from Q_i(s_i, .), then MAF.
* ``cooperative_literal``: Q_i by (5.3), then (5.4) written back into Q_i (Algorithm 5 as
  printed; grows geometrically, CLAIMS C5.2); the action from Q_i(s_i, .), then MAF.
* ``cooperative_sum``: Q_i by (5.3); the action from the table Q_i(s_i, .) + sum_j Q_j(s_j, .)
  (not written back), then MAF.
* ``cooperative_average``: Q_i by (5.3), then Q_i(s_i, a_i) <- the mean of Q_j(s_j, a_j) over
  {i} u N_i (a convex write-back); the action from Q_i(s_i, .), then MAF.

``independent_maf`` is the ablation "MAF without any Q sharing" of CLAIMS C5.2's check.

The learning rate (``alpha_schedule``): ``constant`` uses alpha at every update (Algorithm 5 as
written); ``visits`` (our corrected variant, docs/claims.md C5.2) uses alpha / n_i(s, a) at the
n-th update of Q_i(s, a) by row i, which meets the Robbins-Monro conditions (sum of the rates
infinite, sum of their squares finite) in every state-action pair visited infinitely often, so
that |Delta Q| -> 0 can be asked of a method at all (with a constant alpha it plateaus).

Divergence: the (5.3) table started at zero with rewards in [0, reward_cap] never leaves
[0, reward_cap / (1 - gamma)] (the bound is an invariant of the update), and the convex
write-back of ``cooperative_average`` keeps that; so any |Q| above ``divergence_k`` times that
bound (or a non-finite Q) is divergence (``divergence_bound``).
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec

__all__ = ["LearningParams", "Method", "Exploration", "AlphaSchedule"]

AlphaSchedule = Literal["constant", "visits"]
Method = Literal["independent", "independent_maf", "cooperative_literal", "cooperative_sum",
                 "cooperative_average"]
Exploration = Literal["greedy", "epsilon", "boltzmann"]

Pos = Annotated[float, msgspec.Meta(gt=0)]


class LearningParams(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Q-learning, action selection and MAF parameters (Chapter 5, Sections 5.3-5.5)."""

    method: Method = "cooperative_sum"
    """Which update / selection table (module docstring). Default: the sane cooperative variant
    of CLAIMS C5.2 (Q_i by (5.3), the neighbour sum as a separate selection table)."""
    alpha: Annotated[float, msgspec.Meta(gt=0, le=1)] = 0.5
    """Learning rate alpha of (5.3), 0 < alpha <= 1 [-]; with ``alpha_schedule = "visits"`` the
    rate of the first update of each (s, a)."""
    alpha_schedule: AlphaSchedule = "constant"
    """``constant``: alpha at every update (as written); ``visits``: alpha / n_i(s, a), n the
    number of (5.3) updates row i has made of Q_i(s, a) including this one (module docstring)."""
    gamma: Annotated[float, msgspec.Meta(ge=0, lt=1)] = 0.05
    """Discount factor gamma of (5.3), 0 <= gamma < 1 [-]. (Theorem 4 asks gamma < 1/n; that
    bound comes from its all-to-all sum, CLAIMS C5.2, so only gamma < 1 is enforced.)"""
    exploration: Exploration = "epsilon"
    """Action selection on the table: greedy (max Q), epsilon-greedy, or Boltzmann [122]."""
    epsilon: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.1
    """epsilon-greedy: probability of a uniformly random action [-]."""
    temperature: Pos = 1.0
    """Boltzmann: P(a) proportional to exp(Q(a) / temperature) [units of Q]."""
    reward_cap: Annotated[int, msgspec.Meta(ge=0)] = 6
    """r_i = min(|N_i^alpha|, reward_cap) (5.5.1): six neighbours inside a hexagonal lattice."""
    max_predators: Annotated[int, msgspec.Meta(ge=1)] = 1
    """Largest n_p the state (5.2) distinguishes; more predators in R_2 are clipped to it."""
    max_neighbours: Annotated[int, msgspec.Meta(ge=1)] | None = None
    """Largest |N_i^alpha| the state distinguishes (more are clipped to it); None: n - 1, the
    state list (5.2) of an n-agent swarm (``max_neighbours_for``)."""
    maf_max_rounds: Annotated[int, msgspec.Meta(ge=1, le=1000)] = 20
    """Bound on the synchronous MAF rounds per decision (Algorithm 4 loops "back to Step 3"
    with no bound; a synchronous majority can oscillate with period 2, e.g. on a 4-cycle)."""
    divergence_k: Annotated[float, msgspec.Meta(ge=1)] = 2.0
    """k of the divergence bound k reward_cap / (1 - gamma): |Q| above it (or a non-finite Q)
    flags the run as diverged (``qlearning.divergence``). Any k >= 1 never flags a (5.3) table
    started at zero (module docstring); 2 leaves room for a table loaded with ``--load-q``
    under another gamma. The literal (5.4) grows geometrically past it, CLAIMS C5.2 [-]."""
    reset_each_episode: bool = False
    """Zero Q_i at the start of every episode. Algorithm 5 literally initialises Q_i inside the
    episode loop, but that throws away all experience between episodes, while 5.5.1 reports
    agreement improving from episode 1 to 3, which needs Q carried over. So the default keeps Q
    across episodes; true reproduces the printed algorithm."""
    n_actions: Annotated[int, msgspec.Meta(ge=1, le=4)] = 4
    """Number of actions: action a goes to row a of ``safe_places.safe_places`` (4 rows, so at
    most 4; fewer uses the first n_actions rows)."""
    safe_distance_m: Pos = 60.0
    """Distance of the safe places from the network centre [m] (``safe_places``). Our choice:
    the text gives none; ~3 r at the chapter's d = 16 m, r = 19.2 m."""
    learn_every_s: Pos = 0.05
    """A learning step (state, Q update, action choice, MAF) every this many seconds of
    simulated time (rounded to whole ticks); the alert floods every tick."""
    speed_max_mps: Pos | None = None
    """The prey's top speed [m/s]: the command is cut so that the velocity it gives after one step
    stays within this (``speed_cap``); the check in docs/claims.md used 25 m/s against a
    40 m/s predator. None: no cap (the dissertation gives none)."""
    reach_m: Pos = 5.0
    """An agent within this distance of its chosen safe place has reached it: if it still senses
    the predator it generates new safe places (the predator keeps attacking, Section 5.3.1)."""

    @property
    def divergence_bound(self) -> float:
        """|Q| above this is divergence: divergence_k * reward_cap / (1 - gamma) [reward units]."""
        return self.divergence_k * self.reward_cap / (1.0 - self.gamma)

    @property
    def uses_maf(self) -> bool:
        """Whether the final action goes through majority action following (Algorithm 4)."""
        return self.method != "independent"

    def max_neighbours_for(self, n_agents: int) -> int:
        """The |N_i| clip of the state for an ``n_agents`` swarm: ``max_neighbours`` or n - 1."""
        return self.max_neighbours if self.max_neighbours is not None else max(1, int(n_agents) - 1)
