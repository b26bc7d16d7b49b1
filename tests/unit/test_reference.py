"""bench/reference.py computes the batch engine's law: one step agrees to ~1e-9.

The benchmark's ratio (batch engine / reference, `swarm bench`) means something only if both
compute the same step; they sum in different orders, so they agree to rounding, not to the bit.
"""

from __future__ import annotations

import numpy as np
import pytest

from bench.reference import Reference
from world.engines.batch import run_batch
from world.sim.physics import initial_state
from world.scenario import load_scenario


def _near_the_obstacles(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """120 agents: 100 around ch2_sine's two obstacles (inside r' of them, outside their radius), 20 elsewhere."""
    rng = np.random.default_rng(seed)
    q = np.concatenate([rng.uniform([190.0, 270.0], [250.0, 390.0], (100, 2)), rng.uniform(0.0, 90.0, (20, 2))])
    for c in ([220.0, 300.0], [220.0, 360.0]):
        d = q - c
        dist = np.linalg.norm(d, axis=1)
        inside = dist < 17.0
        q[inside] = c + d[inside] / dist[inside, None] * 17.5
    return q, rng.normal(0.0, 3.0, (120, 2))


@pytest.mark.parametrize("law", ["no_com", "multi_com"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_step_of_the_reference_is_one_step_of_the_batch_engine(law, seed):
    sc = load_scenario("ch2_sine", ["sim.steps=1", f"control.law={law!r}", "sim.record_every=1000000"])
    q0, p0 = _near_the_obstacles(seed)
    ref = Reference(sc)
    u_ref = ref.control(q0, p0, 0.0)
    beta = ref.beta(q0, p0)
    assert (np.abs(beta).sum(axis=1) > 0).sum() >= 10  # the obstacle term is exercised
    res = run_batch(sc, record_steps=False, q0=q0, p0=p0)
    u_engine = (res.final_p - p0) / sc.sim.dt_s
    scale = np.abs(u_ref).max()
    assert scale > 1e3
    np.testing.assert_allclose(u_engine, u_ref, rtol=0.0, atol=1e-9 * scale)
    q1, p1 = ref.step(q0, p0, 0.0)
    np.testing.assert_allclose(res.final_q, q1, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(res.final_p, p1, rtol=1e-12, atol=1e-9)


def test_the_reference_follows_the_batch_engine_over_a_run():
    sc = load_scenario("ch2_sine", ["sim.steps=100", "sim.record_every=1000000"])
    res = run_batch(sc, record_steps=False)
    q, p = Reference(sc).run(*initial_state(sc), 100)
    assert np.abs(res.final_q - q).max() < 1e-9


def test_the_reference_refuses_a_law_it_does_not_implement():
    with pytest.raises(ValueError, match="not 'single_com'"):
        Reference(load_scenario("ch2_sine", ["control.law='single_com'"]))
