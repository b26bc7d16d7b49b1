"""A multi-round law: rendezvous at a centroid agreed by l rounds of average consensus per tick.

Each tick every agent starts from its own measured position, x_i^0 = q_i, and runs
``consensus_rounds`` (l) rounds of Metropolis-weighted average consensus (the weights of
(6.26)) with the agents it heard this tick:

    x_i^{r+1} = x_i^r + sum_j w_ij (x_j^r - x_i^r),   w_ij = 1 / (1 + max(|N_i|, |N_j|))

Round r travels on channel ``consensus`` as ``ConsensusValues(tick, id, r, [x_i^r, |N_i|])``.
On a connected, symmetric link set every x_i^l tends to the network's average position as l
grows. The control is the alpha-lattice term (2.22) plus a pull to the agreed point,
u_i = f_i^alpha - c1_mc (q_i - x_i^l) - c2_mc p_i: with l large it is a rendezvous at the
common centroid, with l = 1 at the local one.

This is the runtime's proof that protocol rounds are first-class (several rounds per tick,
gap recovery per round, equal on both engines); Chapter 6's consensus filters have this shape.
"""

from __future__ import annotations

import msgspec
import numpy as np

from agent.control.flocking import FlockingParams, LawInputs, alpha_term
from agent.core.graph import row_sum
from agent.control.law import LawBase, Needs
from agent.exchange import DenseRound
from agent.protocol import MAX_ABS_PHYS, Values, register_round

__all__ = ["ConsensusValues", "ConsensusMemory", "metropolis_round", "CONSENSUS_LAWS", "ROUND", "MAX_ROUNDS"]

ROUND = "consensus"
MAX_ROUNDS = 200
"""Upper bound on ``control.consensus_rounds``."""


class ConsensusValues(Values):
    """Round r of the consensus: the sender's [x^r (dim values), |N_i|]."""


register_round(ROUND, ConsensusValues)


class ConsensusMemory(msgspec.Struct):
    estimate: np.ndarray
    """(n, dim) x_i^l of the last tick [m]."""


def metropolis_round(vals: np.ndarray, edges, n_out: int) -> np.ndarray:
    """One consensus step from the exchanged rows [x_j, |N_j|] of every view row: (n_out, dim)."""
    dim = vals.shape[1] - 1
    x_i = vals[:n_out, :dim]
    deg_i = vals[:n_out, dim]
    w = 1.0 / (1.0 + np.maximum(deg_i[edges.i], vals[edges.j, dim]))
    pull = w[:, None] * (vals[edges.j, :dim] - x_i[edges.i])
    # A neighbour's x that is no position (beyond the wire bound: a bad payload) pulls nothing.
    pull[~(np.abs(vals[edges.j, :dim]) <= MAX_ABS_PHYS).all(axis=1)] = 0.0
    return x_i + row_sum(edges.i, pull, n_out)


class _ConsensusRendezvous(LawBase):
    name = "consensus_rendezvous"
    equation = "average consensus, Metropolis weights (6.26); test law of the runtime"
    needs = Needs(target=False)
    channels = (ROUND,)
    example = ("ch2_sine", ("swarm.n=10", "swarm.box_max_m=[12.0, 12.0]", "sim.steps=20", "sim.record_every=10",
                            "control.law='consensus_rendezvous'", "control.consensus_rounds=5"))

    def exchange(self, x: LawInputs, cfg, memory: ConsensusMemory | None, rng):
        prm = cfg.params
        n = x.n_out
        deg = np.bincount(x.edges.i, minlength=n)[:n].astype(float)
        est = x.q[:n].copy()
        for r in range(prm.consensus_rounds):
            vals = yield DenseRound(ROUND, r, np.concatenate([est, deg[:, None]], axis=1), ConsensusValues)
            est = metropolis_round(vals, x.edges, n)
        return ConsensusMemory(est)

    def __call__(self, x: LawInputs, prm: FlockingParams) -> np.ndarray:
        prm = prm.resolved
        n = x.n_out
        u = alpha_term(x.q, x.p, x.edges, n, prm)
        return u - prm.c1_mc * (x.q[:n] - x.memory.estimate) - prm.c2_mc * x.p[:n]

    def columns(self, memory: ConsensusMemory | None) -> dict[str, float]:
        if memory is None:
            return {}
        spread = np.linalg.norm(memory.estimate - memory.estimate.mean(axis=0), axis=1)
        return {"consensus_spread": float(spread.max())}

    def belief(self, memory: ConsensusMemory | None, row: int = 0) -> dict[str, float]:
        if memory is None:
            return {}
        return {f"consensus_x{k}": float(v) for k, v in enumerate(memory.estimate[row])}


CONSENSUS_LAWS = {"consensus_rendezvous": _ConsensusRendezvous()}
