"""Chapter 6 core (agent/mapping): weight designs, filters, fusion, path, active forces."""

import numpy as np
import pytest

from agent.core.graph import Edges
from agent.control.flocking import LawInputs
from agent.exchange import answer_batch
from agent.tick import run_sync
from agent.mapping import active, filters, fusion, path, weights
from agent.mapping.params import CellObs, Grid, MappingParams

# A 4-node path graph 0-1-2-3 plus the chord 1-3 (degrees 1, 3, 2, 2).
ADJ = np.zeros((4, 4), dtype=bool)
for a, b in [(0, 1), (1, 2), (2, 3), (1, 3)]:
    ADJ[a, b] = ADJ[b, a] = True
VAR = np.array([0.2, 0.5, 0.1, 0.8])
M = np.array([49.0, 51.5, 50.2, 48.0])


def test_wd1_matches_hand_computed_matrix_and_bound():
    c1 = 0.01
    w = weights.wd1_matrix(VAR, ADJ, c1)
    assert w[0, 1] == pytest.approx(c1 / (0.2 + 0.5))
    assert w[1, 3] == pytest.approx(c1 / (0.5 + 0.8))
    assert w[0, 2] == 0.0
    assert w[0, 0] == pytest.approx(1.0 - c1 / 0.7)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w, w.T)  # symmetric: the limit is the plain average
    # (6.18): c1 < 2 c_v / (r_s^2 |N_i|) keeps every w_ii > 0 when V >= c_v / r_s^2
    r_s, c_v = 1.6, 0.01
    b = weights.wd1_bound(r_s, c_v, 3)
    assert b == pytest.approx(2 * c_v / (r_s ** 2 * 3))
    vmin = np.full(4, c_v / r_s ** 2)
    assert np.diag(weights.wd1_matrix(vmin, ADJ, 0.999 * weights.wd1_bound(r_s, c_v, 3))).min() > 0


def test_wd2_matches_hand_computed_matrix_and_bound():
    c2 = 0.05
    w = weights.wd2_matrix(VAR, ADJ, c2)
    assert w[1, 1] == pytest.approx(c2 / 0.5)
    assert w[1, 0] == pytest.approx((1 - c2 / 0.5) / 3)
    assert w[0, 1] == pytest.approx(1 - c2 / 0.2)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    assert weights.wd2_bound(1.6, 0.01) == pytest.approx(0.01 / 2.56)
    assert not np.allclose(w, w.T)


def test_metropolis_is_doubly_stochastic():
    w = weights.metropolis_matrix(ADJ)
    assert w[0, 1] == pytest.approx(1 / (1 + 3))
    assert w[2, 3] == pytest.approx(1 / (1 + 2))
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    np.testing.assert_allclose(w.sum(axis=0), 1.0)


def test_limits_wd1_plain_wd2_perron_metropolis_plain_ratio_weighted():
    c1, c2 = 0.01, 0.05
    runs = {d: filters.reference(d, M, VAR, ADJ, 4000, c1, c2) for d in ("wd1", "wd2", "metropolis", "ratio")}
    assert runs["wd1"].estimates[-1] == pytest.approx(np.full(4, M.mean()), abs=1e-9)
    assert runs["metropolis"].estimates[-1] == pytest.approx(np.full(4, M.mean()), abs=1e-9)
    # WD2 converges to pi^T m (left Perron vector), which is not (6.7) with its own weights
    w2 = weights.wd2_matrix(VAR, ADJ, c2)
    assert runs["wd2"].estimates[-1] == pytest.approx(np.full(4, filters.perron_limit(w2, M)), abs=1e-9)
    assert abs(runs["wd2"].limit - runs["wd2"].weighted_average) > 1e-3
    # the ratio filter reaches (6.7) with w = 1/V exactly
    e67 = np.sum(M / VAR) / np.sum(1 / VAR)
    assert runs["ratio"].limit == pytest.approx(e67)
    assert runs["ratio"].estimates[-1] == pytest.approx(np.full(4, e67), abs=1e-9)
    it, slow = filters.iterations_to(runs["ratio"].estimates, runs["ratio"].limit, 1e-6)
    assert it is not None and 0 <= slow < 4


def _law_step(design: str, obs: CellObs, q: np.ndarray, edges: Edges, rounds: int, fusion_name: str = "weighted"):
    """Run the law's consensus rounds for every row (batch answer) and return the memory."""
    from agent.control.decide import DecideConfig
    from agent.control.flocking import FlockingParams
    from agent.mapping.law import MapMemory, mapping_step

    n = len(q)
    mp = MappingParams(filter=design, cf_rounds=rounds, fusion=fusion_name, c1_w=0.01, c2_w=0.05)
    cfg = DecideConfig(law="mapping_multi_com", params=FlockingParams(), dt_s=0.01, n_agents=n, mapping=mp,
                       grid=Grid(cells=(3, 1)))
    x = LawInputs(q=q, p=np.zeros_like(q), edges=edges, n_out=n, target_q=np.zeros_like(q),
                  target_p=np.zeros_like(q), target_known=np.zeros(n, bool), obstacle_centers=np.zeros((0, 2)),
                  obstacle_radii=np.zeros(0), ids=np.arange(n), cells=obs)
    return run_sync(mapping_step(x, cfg, MapMemory.fresh(n, 3)), lambda ex: answer_batch(ex, edges))


def _edges(adj):
    i, j = np.nonzero(adj)
    return Edges(i, j)


@pytest.mark.parametrize("design", ["wd1", "wd2", "metropolis", "ratio"])
def test_protocol_rounds_equal_the_dense_reference_on_the_observers(design):
    """Cell 0 observed by all four agents, cell 1 only by agents 1, 2, 3 (agent 0 is a
    neighbour of 1 but does not observe cell 1): the law's per-cell rounds equal the dense
    filter on the observers' subgraph, so the non-observer never pulls the estimate to 0."""
    rows = np.array([0, 1, 1, 2, 2, 3, 3])
    cells = np.array([0, 0, 1, 0, 1, 0, 1])
    m = np.array([49.0, 51.5, 20.0, 50.2, 21.0, 48.0, 19.0])
    v = np.array([0.2, 0.5, 0.3, 0.1, 0.4, 0.8, 0.6])
    obs = CellObs(rows, cells, m, v)
    rounds = 7
    mem = _law_step(design, obs, np.zeros((4, 2)), _edges(ADJ), rounds)
    ref0 = filters.reference(design, m[cells == 0], v[cells == 0], ADJ, rounds, 0.01, 0.05)
    sub = ADJ[1:, 1:]
    ref1 = filters.reference(design, m[cells == 1], v[cells == 1], sub, rounds, 0.01, 0.05)
    np.testing.assert_allclose(mem.est[:, 0], ref0.estimates[-1], rtol=1e-12)
    np.testing.assert_allclose(mem.est[1:, 1], ref1.estimates[-1], rtol=1e-12)
    np.testing.assert_allclose(mem.conf[:, 0], ref0.confidence[-1], rtol=1e-12)
    assert mem.est[0, 1] == 0.0 and mem.count[0, 1] == 0       # agent 0 has no estimate of cell 1
    assert mem.est[1:, 1].min() > 18.0                         # nobody was pulled towards 0


def test_node_view_gives_the_same_floats_as_the_batch():
    """Each agent run alone on its star view [self, neighbours by id] (as a node runs it),
    the rounds exchanged between them in lockstep: the maps equal the batch rows bit for bit."""
    from agent.control.decide import DecideConfig
    from agent.control.flocking import FlockingParams
    from agent.mapping.law import MapMemory, mapping_step

    rows = np.array([0, 1, 1, 2, 2, 3, 3])
    cells = np.array([0, 0, 1, 0, 1, 0, 1])
    m = np.array([49.0, 51.5, 20.0, 50.2, 21.0, 48.0, 19.0])
    v = np.array([0.2, 0.5, 0.3, 0.1, 0.4, 0.8, 0.6])
    for design in ("wd1", "wd2", "metropolis", "ratio"):
        batch = _law_step(design, CellObs(rows, cells, m, v), np.zeros((4, 2)), _edges(ADJ), 6)
        mp = MappingParams(filter=design, cf_rounds=6, c1_w=0.01, c2_w=0.05)
        cfg = DecideConfig(law="mapping_multi_com", params=FlockingParams(), dt_s=0.01, n_agents=4, mapping=mp,
                           grid=Grid(cells=(3, 1)))
        gens, replies, mems = [], [None] * 4, [None] * 4
        for i in range(4):
            nb = np.flatnonzero(ADJ[i])
            sel = rows == i
            x = LawInputs(q=np.zeros((1 + len(nb), 2)), p=np.zeros((1 + len(nb), 2)), edges=Edges.star(len(nb)),
                          n_out=1, target_q=np.zeros((1, 2)), target_p=np.zeros((1, 2)),
                          target_known=np.zeros(1, bool), obstacle_centers=np.zeros((0, 2)),
                          obstacle_radii=np.zeros(0), ids=np.array([i, *nb]),
                          cells=CellObs(np.zeros(sel.sum(), np.int64), cells[sel], m[sel], v[sel]))
            gens.append(mapping_step(x, cfg, MapMemory.fresh(1, 3)))
        while any(g is not None for g in gens):
            asks = [None] * 4
            for i, g in enumerate(gens):
                if g is None:
                    continue
                try:
                    asks[i] = g.send(replies[i])
                except StopIteration as stop:
                    mems[i], gens[i] = stop.value, None
            for i, ex in enumerate(asks):
                if ex is not None:
                    replies[i] = [{j: asks[j].out[0] for j in ex.expect[0]}]
        for i in range(4):
            assert np.array_equal(mems[i].est[0], batch.est[i]), design
            assert np.array_equal(mems[i].conf[0], batch.conf[i]), design


def test_fusion_recursion_equals_the_batch_weighted_mean():
    rng = np.random.default_rng(3)
    e, w = 50 + rng.standard_normal(12), rng.uniform(0.1, 3.0, 12)
    st = fusion.FusionState(1, 1)
    for k in range(12):
        fusion.fuse(st, "weighted", np.array([0]), np.array([0]), e[k:k + 1], w[k:k + 1])
    assert st.est[0, 0] == pytest.approx(fusion.batch_weighted_mean(e, w), rel=1e-12)
    assert st.conf[0, 0] == pytest.approx(w.sum())
    assert st.avg[0, 0] == pytest.approx(e.mean())


def test_literal_fusion_drops_the_first_observation():
    """(6.37) as printed: the sum stops at t - 1, so at the second step the first gets weight 0."""
    st = fusion.FusionState(1, 1)
    r, c = np.array([0]), np.array([0])
    fusion.fuse(st, "weighted_literal", r, c, np.array([10.0]), np.array([1.0]))
    assert st.est[0, 0] == 10.0
    fusion.fuse(st, "weighted_literal", r, c, np.array([20.0]), np.array([1.0]))
    assert st.est[0, 0] == 20.0                      # the first observation is gone
    fusion.fuse(st, "weighted_literal", r, c, np.array([30.0]), np.array([1.0]))
    assert st.est[0, 0] == pytest.approx((1 * 20 + 1 * 30) / 2)   # Wbar(t-1) = W(0) = 1
    assert st.conf[0, 0] == 2.0                      # Wbar(t) = W(0) + W(1)


def test_boustrophedon_covers_the_field():
    g = Grid(min_m=(-6.0, -6.0), max_m=(6.0, 6.0), cells=(25, 25))
    n, d, r_s = 7, 1.2, 1.6
    wps, times = path.boustrophedon(g.min_m, g.max_m, n, d, r_s, 1.0)
    assert np.all(np.diff(times) > 0)
    assert wps[:, 0].min() >= -6 and wps[:, 0].max() <= 6 and wps[:, 1].min() >= -6 and wps[:, 1].max() <= 6
    reach = path.flock_radius(n, d) + r_s
    cov = path.covered_by_path(wps, g.centers(), reach)
    assert cov.mean() > 0.97   # only the far corners may stay outside the sweep
    lanes = np.unique(np.round(wps[:, 1], 9))
    assert np.diff(lanes).max() <= path.lane_spacing(n, d, r_s) + 1e-9


def test_distance_controller_shrinks_only_with_low_confidence():
    cov = np.array([[True, True, False], [True, True, True]])
    conf = np.array([[10.0, 30.0, 0.0], [100.0, 100.0, 100.0]])
    f = active.distance_factor(conf, cov, 50.0, 50.0)
    # row 0: Delta = 40, 20 -> mean 30 -> d_new / d = 50 / 80
    assert f[0] == pytest.approx(50.0 / 80.0)
    assert f[1] == 1.0


def test_attraction_pulls_towards_a_low_confidence_cell_and_repulsion_pushes_away():
    centers = np.array([[1.0, 0.0], [0.0, 1.0]])
    q = np.zeros((1, 2))
    cov = np.ones((1, 2), dtype=bool)
    low = np.array([[0.0, 1e6]])      # cell 0 below W_L, cell 1 far above W_H
    f_att = active.attraction(q, centers, low, cov, 5e4, 2.0, 1.6, 0.1, 0.2)
    assert f_att[0, 0] > 0 and f_att[0, 1] == 0.0
    f_rep = active.repulsion(q, centers, low, cov, 1.9e5, 2.0, 1.6, 0.1, 0.2)
    assert f_rep[0, 1] < 0 and f_rep[0, 0] == 0.0
    # amplitude: C = c_a Delta / sqrt(1 + Delta^2) ~ c_a; phi_att(s) = rho_h(s / r_a) s / sqrt(1 + s^2)
    s = (np.sqrt(1 + 0.1) - 1) / 0.1
    r_a = (np.sqrt(1 + 0.1 * 1.6 ** 2) - 1) / 0.1
    from agent.control.primitives import bump

    expect = 2.0 * 5e4 / np.sqrt(1 + 5e4 ** 2) * bump(np.array([s / r_a]), 0.2)[0] * s / np.sqrt(1 + s * s) \
        / np.sqrt(1 + 0.1)
    assert f_att[0, 0] == pytest.approx(expect)
    # no cell outside the sensing range contributes
    assert np.all(active.attraction(q, centers + 5.0, low, cov & False, 5e4, 2.0, 1.6, 0.1, 0.2) == 0)
