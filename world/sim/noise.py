"""Sensor noise (Section 4.2.1): what each agent's own sensors get wrong.

The WORLD draws the noise (``world/sim/sensors.py`` ``Sensors.observe``, called by both engines),
so the batch engine, the processes engine and realtime all see the same numbers. Agent ``i``
measures

* its own position  ``q_hat_i = q_i + eps_q^i`` and velocity ``p_hat_i = p_i + eps_p^i``;
* each target it senses: ``q_hat_t = q_t + eps_tq^i``, ``p_hat_t = p_t + eps_tp^i`` (its own
  sensor, so a different error per agent);
* each predator it senses (Chapter 5), with the target scales, from streams of its own (a
  scenario without predators draws exactly what it drew before).

A neighbour's state reaches the others as that neighbour's own broadcast estimate, so
``q_hat_i - q_hat_j = q_i - q_j + eps_i - eps_j`` holds by construction.

Models (``sensing.noise_model``):

* ``"gaussian"``: every component N(0, sigma^2), independently per agent, tick and axis;
* ``"bounded"``: uniform in the Euclidean ball ``||eps|| <= bound`` (not per axis: Shrink's
  derivation (4.4)-(4.10) needs the norm bound ``||eps_q|| <= r_w``).

Draws are a pure function of (seed, agent id, stream, tick): agent ``i``'s stream ``s`` is
``agent.core.rng.agent_rng(seed, i, s)``, jumped once per block of ``BLOCK`` ticks, so asking
for a tick twice (a handshake, a post-run metric) gives the same numbers and never shifts a
later draw. Ground truth (metrics, ``world/truth``) stays noise-free.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.core.rng import agent_rng

__all__ = ["NoiseSpec", "SensorNoise", "BLOCK", "noise_spec"]

BLOCK = 512
"""Ticks drawn per (agent, stream) generator: one generator per block keeps draws cheap."""

STREAMS = ("n_pos", "n_vel", "n_tpos", "n_tvel", "n_ppos", "n_pvel")
"""Stream names (<= 8 bytes: agent_rng keys on the first 8)."""


@dataclass(frozen=True)
class NoiseSpec:
    """Noise scales of one run; a zero scale draws nothing."""

    model: str
    """'gaussian' (scales are standard deviations) or 'bounded' (scales are ball radii)."""
    pos_m: float
    vel_mps: float
    target_pos_m: float
    target_vel_mps: float

    @property
    def active(self) -> bool:
        return any(s > 0 for s in (self.pos_m, self.vel_mps, self.target_pos_m, self.target_vel_mps))


def noise_spec(sensing) -> NoiseSpec:
    """The scales a scenario's ``[sensing]`` table asks for."""
    s = sensing
    if s.noise_model == "bounded":
        return NoiseSpec("bounded", s.noise_bound_m, s.noise_vel_bound_mps, s.noise_bound_m, s.noise_vel_bound_mps)
    return NoiseSpec("gaussian", s.noise_pos_sigma_m, s.noise_vel_sigma_mps, s.noise_target_sigma_m,
                     s.noise_target_vel_sigma_mps)


def _unit_draws(rng: np.random.Generator, model: str, shape: tuple[int, ...]) -> np.ndarray:
    """(BLOCK, *shape) draws of unit scale: N(0, 1) per axis, or uniform in the unit ball."""
    z = rng.standard_normal((BLOCK, *shape))
    if model == "gaussian":
        return z
    dim = shape[-1]
    norm = np.linalg.norm(z, axis=-1, keepdims=True)
    norm[norm == 0.0] = 1.0
    radius = rng.random((BLOCK, *shape[:-1], 1)) ** (1.0 / dim)
    return z / norm * radius


@dataclass
class SensorNoise:
    """Per-agent noise streams of one run (stateless in the tick: see the module docstring)."""

    spec: NoiseSpec
    seed: int
    n: int
    dim: int
    n_targets: int = 0
    n_predators: int = 0
    _cache: dict[str, tuple[int, np.ndarray]] = field(default_factory=dict)

    def _block(self, stream: str, block: int, shape: tuple[int, ...]) -> np.ndarray:
        hit = self._cache.get(stream)
        if hit is not None and hit[0] == block:
            return hit[1]
        rows = []
        for i in range(self.n):
            bitgen = agent_rng(self.seed, i, stream).bit_generator.jumped(block)
            rows.append(_unit_draws(np.random.Generator(bitgen), self.spec.model, shape))
        arr = np.stack(rows)  # (n, BLOCK, *shape)
        self._cache[stream] = (block, arr)
        return arr

    def _draw(self, stream: str, tick: int, scale: float, shape: tuple[int, ...]) -> np.ndarray | None:
        if scale <= 0.0:
            return None
        if tick < 0:
            return np.zeros((self.n, *shape))  # the processes engine's start-up handshake
        block, row = divmod(tick, BLOCK)
        return scale * self._block(stream, block, shape)[:, row]

    def own(self, tick: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(eps_q, eps_p), each (n, dim) or None when that scale is zero."""
        return (self._draw("n_pos", tick, self.spec.pos_m, (self.dim,)),
                self._draw("n_vel", tick, self.spec.vel_mps, (self.dim,)))

    def target(self, tick: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(eps_tq, eps_tp), each (n, n_targets, dim) or None: each agent's error on each target."""
        if self.n_targets == 0:
            return None, None
        shape = (self.n_targets, self.dim)
        return (self._draw("n_tpos", tick, self.spec.target_pos_m, shape),
                self._draw("n_tvel", tick, self.spec.target_vel_mps, shape))

    def predator(self, tick: int) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(eps_pq, eps_pp), each (n, n_predators, dim) or None: each agent's error on each predator."""
        if self.n_predators == 0:
            return None, None
        shape = (self.n_predators, self.dim)
        return (self._draw("n_ppos", tick, self.spec.target_pos_m, shape),
                self._draw("n_pvel", tick, self.spec.target_vel_mps, shape))
