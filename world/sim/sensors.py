"""What each agent's sensors give it at tick k (the content of ``agent/<id>/obs``).

Shared by the world process and the batch engine so both feed the laws the same floats.
Sensor noise (world/sim/noise.py) is drawn here, by the world, from per-agent streams; radio loss
and partitions (world/sim/radio.py) shape the link set here. Both are pure functions of
(seed, tick), so both engines see the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.control.decide import Sensed
from agent.core.graph import Edges
from agent.mapping.params import CellObs
from world.sim.field import CentralFusion, FieldModel, measure
from world.sim.physics import TargetPath
from world.sim.predators import PredatorField
from world.sim.noise import SensorNoise, noise_spec
from world.sim.radio import RadioModel, link_edges, radio_model
from world.scenario import Scenario

__all__ = ["Observation", "Sensors", "target_truth"]


@dataclass(frozen=True)
class Observation:
    q: np.ndarray
    """(n, dim) own position as measured [m]."""
    p: np.ndarray
    """(n, dim) own velocity as measured [m/s]."""
    edges: Edges
    """The radio's link set this tick (true positions; lost and partitioned messages removed)."""
    sensed: Sensed
    """Per agent and target: sensed or not, and what was measured."""
    predators: Sensed | None = None
    """Per agent and predator: within R2 (``sensing.predator_range_m``) or not, and where it is
    (None: the scenario has no predators)."""
    cells: CellObs | None = None
    """Chapter 6: every agent's cell measurements this tick (None: no [field], or not a
    measurement tick of ``sensing.measure_every``)."""


def target_truth(paths: list[TargetPath], t_s: float) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """(q, p) of every target at t, None for targets not present."""
    return [(tp.position(t_s), tp.velocity(t_s)) if tp.active(t_s) else None for tp in paths]


@dataclass
class Sensors:
    """The world's sensing model: ranges, and which agents are informed of which target.

    The informed set of a target with ``sensed_by = "informed"`` is fixed when the target
    first appears (the ``informed.count`` agents closest to it then, or ``informed.ids``).
    """

    sc: Scenario
    paths: list[TargetPath]
    informed: dict[int, np.ndarray] = field(default_factory=dict)
    noise: SensorNoise | None = None
    radio: RadioModel | None = None
    predator_field: PredatorField | None = None
    episode: int = 0
    field_model: FieldModel | None = None
    """Chapter 6: the scalar field (from [field])."""
    central: CentralFusion | None = None
    """Chapter 6: the centralized fusion of every measurement so far (a reference for metrics)."""

    def __post_init__(self) -> None:
        if self.sc.field is not None and self.field_model is None:
            self.field_model = FieldModel(self.sc.field)
            self.central = CentralFusion(self.field_model.grid.n_cells)
        if self.predator_field is None and self.sc.predators:
            self.predator_field = PredatorField(self.sc.predators, self.sc.sim.dim, self.sc.sim.dt_s, self.sc.seed,
                                                self.episode)
        spec = noise_spec(self.sc.sensing)
        if spec.active and self.noise is None:
            self.noise = SensorNoise(spec, self.sc.seed, self.sc.swarm.n, self.sc.sim.dim, len(self.paths),
                                     len(self.sc.predators))
        if self.radio is None:
            self.radio = radio_model(self.sc)

    def _informed_mask(self, k: int, q: np.ndarray, target_q: np.ndarray) -> np.ndarray:
        mask = self.informed.get(k)
        if mask is None:
            inf = self.sc.informed
            mask = np.zeros(len(q), dtype=bool)
            if inf.select == "ids":
                mask[inf.ids] = True
            else:
                dist = np.linalg.norm(q - target_q, axis=1)
                mask[np.argsort(dist, kind="stable")[: inf.count]] = True
            self.informed[k] = mask
        return mask

    def observe(self, q: np.ndarray, p: np.ndarray, t_s: float) -> Observation:
        n, dim = q.shape
        m = len(self.paths)
        tick = int(round(t_s / self.sc.sim.dt_s))
        edges = self.radio.deliver(link_edges(q, self.sc.radio_range_m), q, tick, t_s)
        mask = np.zeros((n, m), dtype=bool)
        tq = np.zeros((n, m, dim))
        tp = np.zeros((n, m, dim))
        for k, tr in enumerate(target_truth(self.paths, t_s)):
            if tr is None:
                continue
            hit = np.linalg.norm(q - tr[0], axis=1) <= self.sc.sensing.target_range_m
            if self.sc.targets[k].sensed_by == "informed":
                hit &= self._informed_mask(k, q, tr[0])
            mask[:, k] = hit
            tq[:, k] = np.where(hit[:, None], tr[0], 0.0)  # (not tq[hit, k] = ...: boolean indexing is slow)
            tp[:, k] = np.where(hit[:, None], tr[1], 0.0)
        q_hat, p_hat = q.copy(), p.copy()
        if self.noise is not None:
            eq, ep = self.noise.own(tick)
            et_q, et_p = self.noise.target(tick)
            q_hat = q_hat + eq if eq is not None else q_hat
            p_hat = p_hat + ep if ep is not None else p_hat
            tq = np.where(mask[:, :, None], tq + et_q, tq) if et_q is not None else tq
            tp = np.where(mask[:, :, None], tp + et_p, tp) if et_p is not None else tp
        cells = None
        if self.field_model is not None and tick >= 0 and tick % self.sc.sensing.measure_every == 0:
            cells = measure(self.field_model, self.sc.sensing, q, tick, self.sc.seed)
            self.central.add(cells)
        return Observation(q=q_hat, p=p_hat, edges=edges, sensed=Sensed(mask, tq, tp),
                           predators=self._sense_predators(q, t_s, tick), cells=cells)

    def _sense_predators(self, q: np.ndarray, t_s: float, tick: int) -> Sensed | None:
        """Advance the predators to t (they chase the true centroid) and sense them within R2 (true
        distance), each agent with its own sensor error (the target noise scales)."""
        field_ = self.predator_field
        if field_ is None:
            return None
        field_.step(q, t_s)
        n, dim = q.shape
        n_p = len(field_.specs)
        dist = np.linalg.norm(q[:, None, :] - field_.pos_m[None, :, :], axis=2)
        mask = field_.present[None, :] & (dist <= self.sc.sensing.predator_range_m)
        pos = np.broadcast_to(field_.pos_m[None, :, :], (n, n_p, dim))
        vel = np.broadcast_to(field_.vel_mps[None, :, :], (n, n_p, dim))
        if self.noise is not None:
            e_q, e_p = self.noise.predator(tick)
            pos = pos + e_q if e_q is not None else pos
            vel = vel + e_p if e_p is not None else vel
        pos = np.where(mask[:, :, None], pos, 0.0)
        vel = np.where(mask[:, :, None], vel, 0.0)
        return Sensed(mask.reshape(n, n_p), pos.reshape(n, n_p, dim), vel.reshape(n, n_p, dim))

    def predator_truth(self) -> list[tuple[np.ndarray, np.ndarray] | None]:
        """(q, p) of every predator now, None while absent (for recording and the dashboard)."""
        f = self.predator_field
        if f is None:
            return []
        return [(f.pos_m[k].copy(), f.vel_mps[k].copy()) if f.present[k] else None for k in range(len(f.specs))]

    def informed_agents(self) -> np.ndarray:
        """(n,) bool: agents informed of any 'informed' target so far."""
        out = np.zeros(self.sc.swarm.n, dtype=bool)
        for mask in self.informed.values():
            out |= mask
        return out
