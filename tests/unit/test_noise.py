"""Sensor noise and the radio model (world/sim/noise.py, world/sim/radio.py) as configured."""

import numpy as np
import pytest

from agent.control.flocking import FlockingParams, LawInputs, LAWS
from agent.control.noisy import NOISY_LAWS, shrunk_params
from world.sim.noise import NoiseSpec, SensorNoise
from world.sim.sensors import Sensors
from world.sim.physics import target_paths
from world.sim.radio import RadioModel, link_edges
from world.scenario import ScenarioError, load_scenario

N, DIM, TICKS = 40, 2, 600


def _samples(spec: NoiseSpec, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    noise = SensorNoise(spec, seed, N, DIM, n_targets=1)
    q = np.stack([noise.own(k)[0] for k in range(TICKS)])
    tq = np.stack([noise.target(k)[0] for k in range(TICKS)])
    return q.reshape(-1, DIM), tq.reshape(-1, DIM)


def test_gaussian_noise_has_the_configured_mean_and_variance():
    sigma = 1.7
    eps, teps = _samples(NoiseSpec("gaussian", sigma, 0.0, 0.5, 0.0))
    m = eps.size
    # mean within 5 standard errors; sample variance within 5 of its standard errors (2 s^4 / m)
    assert np.all(np.abs(eps.mean(axis=0)) < 5 * sigma / np.sqrt(m / DIM))
    assert abs(eps.var() - sigma**2) < 5 * sigma**2 * np.sqrt(2 / m)
    assert abs(teps.var() - 0.25) < 5 * 0.25 * np.sqrt(2 / m)
    assert abs(np.corrcoef(eps[:, 0], eps[:, 1])[0, 1]) < 5 / np.sqrt(m / DIM)


def test_bounded_noise_never_leaves_the_ball_and_fills_it_uniformly():
    r_w = 3.4
    eps, _ = _samples(NoiseSpec("bounded", r_w, 0.0, r_w, 0.0))
    norm = np.linalg.norm(eps, axis=1)
    assert norm.max() <= r_w
    # uniform in the disc: P(|eps| <= r_w / 2) = 1/4, E[eps] = 0
    frac = np.mean(norm <= r_w / 2)
    assert abs(frac - 0.25) < 5 * np.sqrt(0.25 * 0.75 / len(norm))
    assert np.all(np.abs(eps.mean(axis=0)) < 5 * r_w / 2 / np.sqrt(len(norm)))


def test_noise_is_a_pure_function_of_seed_agent_and_tick():
    spec = NoiseSpec("gaussian", 1.0, 1.0, 1.0, 1.0)
    a, b = SensorNoise(spec, 7, 5, 2, 1), SensorNoise(spec, 7, 5, 2, 1)
    late = a.own(1300)[0]
    for k in range(0, 1300, 97):
        b.own(k)
    assert np.array_equal(b.own(1300)[0], late)  # call history does not matter
    wider = SensorNoise(spec, 7, 8, 2, 1)
    assert np.array_equal(wider.own(1300)[0][:5], late)  # agent i's stream ignores n
    assert not np.array_equal(SensorNoise(spec, 8, 5, 2, 1).own(1300)[0], late)


def test_sensors_add_noise_to_estimates_and_only_to_sensed_targets():
    sc = load_scenario("ch4_sine", ["swarm.n=10", "sensing.target_range_m=60.0", "targets.0.offset_m=[60.0, 60.0]"])
    sensors = Sensors(sc, target_paths(sc))
    rng = np.random.default_rng(0)
    q, p = rng.uniform(0, 120, (10, 2)), np.zeros((10, 2))
    obs = sensors.observe(q, p, 0.0)
    assert not np.allclose(obs.q, q) and not np.allclose(obs.p, p)
    assert np.all(obs.sensed.pos_m[~obs.sensed.mask[:, 0], 0] == 0.0)
    truth = np.array([60.0, 60.0])
    assert not np.allclose(obs.sensed.pos_m[obs.sensed.mask[:, 0], 0], truth)
    assert obs.edges.i.size == link_edges(q, sc.radio_range_m).i.size  # no loss configured


def test_loss_drops_about_a_fraction_p_of_links():
    rng = np.random.default_rng(1)
    q = rng.uniform(0, 60, (80, 2))
    edges = link_edges(q, 15.0)
    for p_loss in (0.1, 0.3):
        model = RadioModel(range_m=15.0, loss=p_loss, seed=4)
        kept = sum(model.deliver(edges, q, k, k * 0.002).i.size for k in range(50))
        total = 50 * edges.i.size
        lost = 1 - kept / total
        assert abs(lost - p_loss) < 5 * np.sqrt(p_loss * (1 - p_loss) / total)  # binomial bound
    # distance-dependent: p(d) = loss (d / range)^k never exceeds loss; on average smaller
    model = RadioModel(range_m=15.0, loss=0.3, loss_exponent=2.0, seed=4)
    kept = sum(model.deliver(edges, q, k, 0.0).i.size for k in range(50))
    z = q[edges.j] - q[edges.i]
    expected = 0.3 * np.mean((np.linalg.norm(z, axis=1) / 15.0) ** 2)
    assert abs((1 - kept / total) - expected) < 5 * np.sqrt(expected / total)


def test_partition_cuts_exactly_the_crossing_links_in_its_window():
    sc = load_scenario("ch4_sine", ["swarm.n=20", "radio.partitions=[{start_s = 0.1, end_s = 0.2, ids = [0, 1, 2]}]"])
    sensors = Sensors(sc, target_paths(sc))
    q = np.random.default_rng(2).uniform(0, 20, (20, 2))
    full = link_edges(q, sc.radio_range_m)
    assert sensors.observe(q, q * 0, 0.0).edges.i.size == full.i.size
    cut = sensors.observe(q, q * 0, 0.15).edges
    inside = np.isin(cut.i, [0, 1, 2])
    assert np.all(inside == np.isin(cut.j, [0, 1, 2]))
    crossing = np.isin(full.i, [0, 1, 2]) != np.isin(full.j, [0, 1, 2])
    assert cut.i.size == full.i.size - crossing.sum()


def test_bad_delay_and_shrink_bounds_are_rejected():
    with pytest.raises(ScenarioError, match="radio.delay_ticks: the modelled delay is lockstep only"):
        load_scenario("ch4_sine", ["radio.delay_ticks=2", "sim.clock='realtime'"])
    with pytest.raises(ScenarioError, match="must be <= 30"):
        load_scenario("ch4_sine", ["radio.delay_ticks=20", "radio.delay_jitter_ticks=11"])
    with pytest.raises(ScenarioError, match="control.r_w_m"):
        load_scenario("ch4_sine", ["control.law='multi_com_shrink'", "control.r_w_m=5.0"])
    with pytest.raises(ScenarioError, match="partitions"):
        load_scenario("ch4_sine", ["radio.partitions=[{start_s = 1.0, end_s = 2.0}]"])


def _inputs(n=12, seed=5):
    rng = np.random.default_rng(seed)
    q, p = rng.uniform(0, 40, (n, 2)), rng.normal(0, 1, (n, 2))
    e = link_edges(q, 19.0)
    return LawInputs(q=q, p=p, edges=e, n_out=n, target_q=np.tile([60.0, 10.0], (n, 1)),
                     target_p=np.tile([5.0, 0.0], (n, 1)), target_known=np.ones(n, bool),
                     obstacle_centers=np.zeros((0, 2)), obstacle_radii=np.zeros(0))


def test_shrink_keeps_the_range_and_uses_d_equal_r_minus_2_r_w():
    prm = FlockingParams(d_m=16.0, k=19.0 / 16.0, r_w_m=3.4)
    s = shrunk_params(prm)
    assert s.r_m == pytest.approx(19.0) and s.d_m == pytest.approx(12.2)
    x = _inputs()
    assert np.allclose(NOISY_LAWS["multi_com_shrink"](x, prm), LAWS["multi_com"](x, s))


def test_cohesion_with_c_pos_equal_c1_l_is_no_com_with_summed_gains():
    """(4.24): the local-CoM terms cancel when c_pos = c1_l and c_ve = c2_l."""
    c1 = 3.0
    prm = FlockingParams(d_m=16.0, k=19.0 / 16.0, c1_mt=c1, c1_mc=c1, c_pos=c1)  # c_ve = 2 sqrt(3) = c2_mc
    x = _inputs()
    summed = FlockingParams(d_m=16.0, k=19.0 / 16.0, c1_mt=2 * c1, c2_mt=4 * np.sqrt(c1))
    assert np.allclose(NOISY_LAWS["multi_com_cohesion"](x, prm), LAWS["no_com"](x, summed), atol=1e-9)
    other = FlockingParams(d_m=16.0, k=19.0 / 16.0, c_pos=30.0)
    assert not np.allclose(NOISY_LAWS["multi_com_cohesion"](x, other), LAWS["no_com"](x, summed), atol=1e-3)


def test_realtime_message_loss_applies_the_same_settings_at_the_receiver():
    from world.sim.radio import MessageLoss, Split

    model = RadioModel(range_m=19.0, loss=0.25, seed=0)
    rx = MessageLoss(model, own_id=0, dt_s=0.002, rng=np.random.default_rng(9), own_pos=np.zeros(2))
    drops = sum(rx.drop(1, [5.0, 0.0], k) for k in range(4000))
    assert abs(drops / 4000 - 0.25) < 5 * np.sqrt(0.25 * 0.75 / 4000)
    split = Split(1.0, 2.0, frozenset({1}), None, None)
    rx = MessageLoss(RadioModel(range_m=19.0, splits=(split,)), 0, 0.002, np.random.default_rng(0), np.zeros(2))
    assert rx.drop(1, [5.0, 0.0], 600) and not rx.drop(1, [5.0, 0.0], 100) and not rx.drop(2, [5.0, 0.0], 600)


def test_noise_aliases_are_sweep_only():
    """noise.sigma / noise.bound expand to real keys in a sweep; a scenario rejects them by name."""
    from world.scenario import ScenarioError, load_scenario
    from world.runs.sweep import SweepSpec, expand, parse_grid

    with pytest.raises(ScenarioError, match=r"^noise\.sigma: unknown key \(noise.sigma and noise.bound are aliases"):
        load_scenario("ch4_sine", ["noise.sigma=1"])
    runs = expand(SweepSpec("ch4_sine", parse_grid(["noise.sigma=2", "noise.bound=0.5"]), ("no_com",)))
    sc = load_scenario("ch4_sine", runs[0]["overrides"])
    assert sc.sensing.noise_model == "bounded" and sc.sensing.noise_bound_m == 0.5  # the later alias wins
    assert sc.sensing.noise_pos_sigma_m == 2.0 and sc.sensing.noise_target_vel_sigma_mps == 2.0


def test_predators_are_sensed_with_the_target_noise_and_without_shifting_other_draws():
    """Chapter 5: a predator's sensed position carries each agent's own error (the target scales,
    streams of its own), only where the agent senses it; the targets' and own draws are the same
    with and without predators."""
    over = ["swarm.n=6", "sensing.noise_target_sigma_m=2.0", "sensing.noise_pos_sigma_m=0.5",
            "sensing.predator_range_m=200.0", "predators.0.appear_s=0.0", "predators.0.spawn_distance_m=100.0"]
    sc = load_scenario("ch5_predator", over)
    sensors = Sensors(sc, target_paths(sc))
    rng = np.random.default_rng(1)
    q, p = rng.uniform(-25, 25, (6, 2)), np.zeros((6, 2))
    obs = sensors.observe(q, p, 0.0)
    truth = sensors.predator_truth()[0][0]
    seen = obs.predators.pos_m[:, 0]
    assert obs.predators.mask[:, 0].all()
    err = np.linalg.norm(seen - truth, axis=1)
    assert (err > 0).all() and err.max() < 2.0 * 8 and len(set(np.round(err, 9))) == 6  # an error per agent
    quiet = Sensors(load_scenario("ch5_predator", [*over[:3], "sensing.predator_range_m=200.0"]), target_paths(sc))
    assert np.array_equal(quiet.observe(q, p, 0.0).q, obs.q)  # own noise unchanged by the predator streams
    far = Sensors(load_scenario("ch5_predator", [*over[:3], "sensing.predator_range_m=20.0",
                                                 "predators.0.appear_s=0.0"]), target_paths(sc)).observe(q, p, 0.0)
    assert not far.predators.mask.any() and (far.predators.pos_m == 0.0).all()


def test_delays_are_pure_uniform_and_clamped_to_the_first_tick():
    from agent.core.delay import delays, source_ticks

    i, j = np.zeros(20000, int), np.arange(20000)
    d = delays(7, i, j, 40, 3, 2)
    assert set(np.unique(d)) == {3, 4, 5}
    assert np.abs(np.bincount(d)[3:] / len(d) - 1 / 3).max() < 0.02
    assert (delays(7, i[:5], j[:5], 40, 3, 2) == d[:5]).all()           # a node's few edges draw the same
    assert (delays(7, i, j, 41, 3, 2) != d).any() and (delays(8, i, j, 40, 3, 2) != d).any()
    assert (delays(7, i, j, 40, 3, 0) == 3).all()
    assert source_ticks(4, np.array([3, 5, 9]), first=2).tolist() == [2, 2, 2]
    assert source_ticks(40, np.array([3, 5])).tolist() == [37, 35]


def test_extrapolation_advances_only_old_rows():
    from agent.core.graph import Edges
    from agent.control.target_info import TargetBeliefs
    from agent.exchange import Neighbourhood, extrapolated

    nb = Neighbourhood(np.arange(3), np.zeros((3, 2)), np.array([[1.0, 0.0], [2.0, 1.0], [0.0, -4.0]]),
                       TargetBeliefs.empty(3, 2), Edges.star(2), None, np.array([0, 3, 0]))
    out = extrapolated(nb, 0.1)
    assert out.q.tolist() == [[0.0, 0.0], [0.6000000000000001, 0.30000000000000004], [0.0, 0.0]]
    assert extrapolated(Neighbourhood(nb.ids, nb.q, nb.p, nb.sent, nb.edges), 0.1).q is nb.q
