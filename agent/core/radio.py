"""The radio's loss and partitions, as pure functions of time and positions.

On top of the link set (agents within the communication range, built by whoever knows the
positions: the world in lockstep, the receiving node in realtime), ``RadioModel`` applies

* **loss**: each directed message is lost independently with probability
  ``p(d) = loss * (d / range) ** loss_exponent`` (exponent 0: constant ``loss``), ``d`` the
  distance; receiver ``i`` losing ``j``'s state does not mean ``j`` loses ``i``'s;
* **partitions**: while ``start_s <= t < end_s`` no message crosses between a set of agents
  and the rest: the set is ``ids``, or the agents on the positive side of a line
  (``point_m``, ``normal_m``: ``normal . (q - point) > 0``).

Lockstep: the world removes lost and cut edges from the tick's link set (``deliver``, draws
seeded with ``(seed, LOSS_TAG, tick)``). Realtime: the node filters inbound neighbour
messages with ``MessageLoss``, against the positions it knows. Both live here, in the agent
package, so a node needs nothing from world/ (world/sim/radio.py re-exports them).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import msgspec
import numpy as np

from agent.core.graph import Edges
from agent.core.delay import MAX_DELAY_TICKS

__all__ = ["RadioModel", "Split", "MessageLoss", "LOSS_TAG", "RadioPartition", "LinkLoss", "build_radio_model",
           "partition_problem"]

LOSS_TAG = 0x4C055
"""World stream tag of the lockstep loss draws (seeded with (seed, LOSS_TAG, tick))."""


class RadioPartition(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A time window in which no message crosses between a set of agents and the rest
    (one ``[[radio.partitions]]`` entry of a scenario or an agent config)."""

    start_s: Annotated[float, msgspec.Meta(ge=0)]
    end_s: float
    ids: list[int] | None = None
    """The agents split off; or give a line (point_m, normal_m) instead."""
    point_m: list[float] | None = None
    normal_m: list[float] | None = None
    """Agents with normal . (q - point) > 0 are split off (the world: true positions, each tick)."""


class LinkLoss(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Loss and partitions on top of the range (the scenario's ``[radio]`` extends this)."""

    loss: Annotated[float, msgspec.Meta(ge=0, le=1)] = 0.0
    """Per-message loss probability p(d) = loss * (d / range_m) ** loss_exponent."""
    loss_exponent: Annotated[float, msgspec.Meta(ge=0)] = 0.0
    """0: constant loss; k > 0: loss grows with distance, reaching ``loss`` at the range."""
    partitions: list[RadioPartition] = msgspec.field(default_factory=list)
    delay_ticks: Annotated[int, msgspec.Meta(ge=0)] = 0
    """Lockstep: a neighbour's state arrives this many ticks late (agent/core/delay.py)."""
    delay_jitter_ticks: Annotated[int, msgspec.Meta(ge=0)] = 0
    """Lockstep: plus a delay uniform in 0..this, per (receiver, sender, tick)."""


@dataclass(frozen=True)
class Split:
    """One partition window."""

    start_s: float
    end_s: float
    ids: frozenset[int] | None
    point_m: np.ndarray | None
    normal_m: np.ndarray | None

    def side(self, ids: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(len(ids),) bool: on the split-off side."""
        if self.ids is not None:
            return np.isin(ids, list(self.ids))
        return (q - self.point_m) @ self.normal_m > 0.0

    def active(self, t_s: float) -> bool:
        return self.start_s <= t_s < self.end_s


@dataclass(frozen=True)
class RadioModel:
    """Loss and partitions of one run (pure; no clocks: time comes as t_s)."""

    range_m: float
    loss: float = 0.0
    loss_exponent: float = 0.0
    splits: tuple[Split, ...] = ()
    seed: int = 0

    @property
    def ideal(self) -> bool:
        return self.loss == 0.0 and not self.splits

    def loss_probability(self, dist_m: np.ndarray) -> np.ndarray:
        """p(d) = loss * (d / range) ** exponent, clipped to [0, 1]."""
        if self.loss_exponent == 0.0:
            return np.full(np.shape(dist_m), self.loss)
        return np.clip(self.loss * (np.asarray(dist_m) / self.range_m) ** self.loss_exponent, 0.0, 1.0)

    def cut(self, t_s: float, id_i: np.ndarray, id_j: np.ndarray, q_i: np.ndarray, q_j: np.ndarray) -> np.ndarray:
        """(E,) bool: the message j -> i crosses an active partition."""
        out = np.zeros(len(id_i), dtype=bool)
        for sp in self.splits:
            if sp.active(t_s):
                out |= sp.side(id_i, q_i) != sp.side(id_j, q_j)
        return out

    def deliver(self, edges: Edges, q: np.ndarray, tick: int, t_s: float) -> Edges:
        """Lockstep: the links of ``edges`` whose message of tick ``tick`` arrives."""
        if self.ideal or edges.i.size == 0:
            return edges
        keep = ~self.cut(t_s, edges.i, edges.j, q[edges.i], q[edges.j])
        if self.loss > 0.0:
            z = q[edges.j] - q[edges.i]
            p = self.loss_probability(np.sqrt(np.einsum("ek,ek->e", z, z)))
            u = np.random.default_rng([self.seed, LOSS_TAG, tick]).random(edges.i.size)
            keep &= u >= p
        return Edges(edges.i[keep], edges.j[keep])


def partition_problem(partitions: list[RadioPartition], n_agents: int, dim: int) -> str | None:
    """The first thing wrong with ``[[radio.partitions]]`` as a one-line message naming the key,
    or None (one rule set for the scenario and the agent config)."""
    for idx, sp in enumerate(partitions):
        key = f"radio.partitions[{idx}]"
        if sp.end_s <= sp.start_s:
            return f"{key}.end_s: must be after start_s"
        if (sp.ids is None) == (sp.point_m is None):
            return f"{key}: give either ids or point_m + normal_m"
        if sp.ids is not None and any(not 0 <= i < n_agents for i in sp.ids):
            return f"{key}.ids: ids must be in 0..{n_agents - 1}"
        if sp.point_m is not None:
            if sp.normal_m is None:
                return f"{key}.normal_m: required with point_m"
            for f in ("point_m", "normal_m"):
                if len(getattr(sp, f)) != dim:
                    return f"{key}.{f}: expected {dim} components"
    return None


def delay_problem(link: LinkLoss, clock: str) -> str | None:
    """What is wrong with the radio delay keys, as a one-line message, or None."""

    total = link.delay_ticks + link.delay_jitter_ticks
    if total and clock != "lockstep":
        return ("radio.delay_ticks: the modelled delay is lockstep only (a realtime network brings its own; "
                "set sim.clock = 'lockstep' or the delay to 0)")
    if total > MAX_DELAY_TICKS:
        return f"radio.delay_ticks: delay_ticks + delay_jitter_ticks must be <= {MAX_DELAY_TICKS}, got {total}"
    return None


def build_radio_model(range_m: float, link: LinkLoss, seed: int) -> RadioModel:
    """The RadioModel of a range and a ``LinkLoss`` table (a scenario's ``[radio]`` is one)."""
    splits = []
    for sp in link.partitions:
        splits.append(Split(sp.start_s, sp.end_s, frozenset(sp.ids) if sp.ids is not None else None,
                            np.asarray(sp.point_m, float) if sp.point_m is not None else None,
                            np.asarray(sp.normal_m, float) if sp.normal_m is not None else None))
    return RadioModel(range_m=range_m, loss=link.loss, loss_exponent=link.loss_exponent,
                      splits=tuple(splits), seed=seed)


@dataclass
class MessageLoss:
    """Realtime: the receiving node's filter for inbound neighbour messages.

    ``drop(sender, sender_pos, tick)`` applies ``RadioModel``'s loss and partitions with the
    node's own seeded stream; distances use the positions the node knows (its own measured
    position and the sender's broadcast one), as a real receiver would.
    """

    model: RadioModel
    own_id: int
    dt_s: float
    rng: np.random.Generator
    own_pos: np.ndarray | None = None

    def drop(self, sender: int, sender_pos: list[float], tick: int) -> bool:
        if self.model.ideal:
            return False
        q_j = np.asarray(sender_pos, dtype=float)[None, :]
        q_i = q_j if self.own_pos is None else self.own_pos[None, :]
        ids_i, ids_j = np.array([self.own_id]), np.array([sender])
        if self.model.cut(tick * self.dt_s, ids_i, ids_j, q_i, q_j)[0]:
            return True
        if self.model.loss > 0.0:
            p = float(self.model.loss_probability(np.linalg.norm(q_j - q_i, axis=1))[0])
            return bool(self.rng.random() < p)
        return False
