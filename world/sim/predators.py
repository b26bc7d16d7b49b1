"""Predators (Section 5.3.1): world entities that head for the prey network's centre.

A predator spawns at ``appear_s``, ``spawn_distance_m`` from the prey's true centroid in the
direction ``bearing_deg`` (or a bearing drawn from the world stream (seed, predator, episode)),
then moves at constant speed straight towards the current true centroid: the predator is
the world, so it may know it. It is kinematic (no inertia); its velocity is the step it
takes divided by dt. Pure: the state advances only through ``step``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["PredatorField", "PREDATOR_TAG"]

PREDATOR_TAG = 0x9BED
"""World stream tag of the random spawn bearings."""


@dataclass
class PredatorField:
    """Every predator of a run (or of one episode)."""

    specs: list
    """The scenario's ``[[predators]]`` entries."""
    dim: int
    dt_s: float
    seed: int = 0
    episode: int = 0
    pos_m: np.ndarray = field(init=False)
    """(P, dim) positions [m] (meaningful while present)."""
    vel_mps: np.ndarray = field(init=False)
    """(P, dim) velocities [m/s]."""
    present: np.ndarray = field(init=False)
    """(P,) bool: spawned and not yet gone."""
    spawned: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        n = len(self.specs)
        self.pos_m = np.zeros((n, self.dim))
        self.vel_mps = np.zeros((n, self.dim))
        self.present = np.zeros(n, dtype=bool)
        self.spawned = np.zeros(n, dtype=bool)

    def bearing(self, k: int) -> float:
        spec = self.specs[k]
        if spec.bearing_deg is not None:
            return math.radians(spec.bearing_deg)
        rng = np.random.default_rng([self.seed, PREDATOR_TAG, k, self.episode])
        return float(rng.uniform(0.0, 2.0 * math.pi))

    def step(self, q_true: np.ndarray, t_s: float) -> None:
        """Spawn, move (towards the prey's true centroid) and retire predators at time t."""
        if not self.specs:
            return
        centroid = q_true.mean(axis=0)
        for k, spec in enumerate(self.specs):
            if t_s >= spec.disappear_s:
                self.present[k] = False
                self.vel_mps[k] = 0.0
                continue
            if t_s < spec.appear_s - 1e-12:
                continue
            if not self.spawned[k]:
                b = self.bearing(k)
                offset = np.zeros(self.dim)
                offset[0], offset[1] = math.cos(b), math.sin(b)
                self.pos_m[k] = centroid + spec.spawn_distance_m * offset
                self.spawned[k] = self.present[k] = True
                self.vel_mps[k] = -spec.speed_mps * offset  # already heading for the centroid
                continue
            to = centroid - self.pos_m[k]
            dist = float(np.linalg.norm(to))
            move = min(spec.speed_mps * self.dt_s, dist)
            stepv = to * (move / dist) if dist > 0 else np.zeros(self.dim)
            self.pos_m[k] = self.pos_m[k] + stepv
            self.vel_mps[k] = stepv / self.dt_s
