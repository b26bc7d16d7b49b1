"""World physics: double-integrator agents (2.18), targets, obstacles. Pure numpy."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.core.rng import agent_rng  # re-exported: it lives with the agent (nodes draw from it too)
from world.scenario import Scenario, Target
from world.sim.field import resolve_boustrophedon

__all__ = ["TargetPath", "integrate", "initial_state", "obstacle_arrays", "agent_rng", "target_paths"]


@dataclass(frozen=True)
class TargetPath:
    """A target trajectory q(t); velocity by the dissertation's backward difference."""

    spec: Target
    dim: int
    dt_s: float

    def position(self, t: float) -> np.ndarray:
        s = self.spec
        if s.kind == "sine":
            return np.asarray(s.offset_m) + np.asarray(s.velocity_mps) * t + np.asarray(s.amplitude_m) * math.sin(
                s.omega_rps * t + s.phase_rad
            )
        if s.kind == "circle":
            ang = s.omega_rps * t + s.phase_rad
            c = list(s.center_m)
            out = [c[0] - s.radius_m * math.cos(ang), c[1] + s.radius_m * math.sin(ang)]
            if self.dim == 3:
                out.append(c[2] if len(c) == 3 else 0.0)
            return np.asarray(out)
        if s.kind == "line":
            return np.asarray(s.start_m) + np.asarray(s.velocity_mps) * t
        if s.kind == "static":
            return np.asarray(s.pos_m, dtype=float)
        wps = np.asarray(s.waypoints_m, dtype=float)
        return np.array([np.interp(t, s.times_s, wps[:, k]) for k in range(self.dim)])

    def velocity(self, t: float) -> np.ndarray:
        """p_mt = (q_mt(t) - q_mt(t - dt)) / dt (Section 2.2.4)."""
        return (self.position(t) - self.position(t - self.dt_s)) / self.dt_s

    def active(self, t: float) -> bool:
        return self.spec.appear_s <= t < self.spec.disappear_s


def integrate(q: np.ndarray, p: np.ndarray, u: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold step of q' = p, p' = u: q += p dt + u dt^2 / 2, p += u dt."""
    return q + p * dt_s + u * (0.5 * dt_s * dt_s), p + u * dt_s


def initial_state(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Initial positions and velocities from the scenario seed (world stream)."""
    rng = np.random.default_rng([sc.seed, 0x5EED])
    n, dim = sc.swarm.n, sc.sim.dim
    lo, hi = np.asarray(sc.swarm.box_min_m, float), np.asarray(sc.swarm.box_max_m, float)
    if sc.swarm.init == "positions":
        q = np.array(sc.swarm.positions_m, dtype=float).reshape(n, dim)
    elif sc.swarm.init == "uniform_box":
        q = lo + rng.random((n, dim)) * (hi - lo)
    else:
        side = math.ceil(n ** (1.0 / dim))
        axes = [np.linspace(lo[k], hi[k], side) for k in range(dim)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dim)
        q = grid[:n].copy()
    s = sc.swarm.init_speed_mps
    p = rng.uniform(-s, s, (n, dim)) if s > 0 else np.zeros((n, dim))
    return q, p


def obstacle_arrays(sc: Scenario) -> tuple[np.ndarray, np.ndarray]:
    dim = sc.sim.dim
    if not sc.obstacles:
        return np.zeros((0, dim)), np.zeros(0)
    return np.array([o.center_m for o in sc.obstacles], float), np.array([o.radius_m for o in sc.obstacles], float)


def target_paths(sc: Scenario) -> list[TargetPath]:
    """The scenario's targets as paths (a boustrophedon target resolved over its field first)."""
    return [TargetPath(resolve_boustrophedon(sc, t) if t.kind == "boustrophedon" else t, sc.sim.dim, sc.sim.dt_s)
            for t in sc.targets]
