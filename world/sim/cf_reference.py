"""The consensus-filter test of Section 6.6.1 (CLAIMS C6.1), world side.

On the deployment at tick 0: every agent that observes cell 0 (the grid's first cell) has the
measurement the world drew for it at tick 0 (world/sim/field.py ``measure``), with
V = (||q_i - q_c||^2 + c_v) / (r^s)^2; the graph is the radio's link set among those
observers. Each filter (wd1, wd2, metropolis, ratio) runs ``metrics.cf_test_iterations``
iterations on the dense central reference (agent/mapping/filters.py), which the agents'
protocol rounds equal (tests/unit/test_mapping.py). Summary per filter:

* ``limit``: where the estimates converge (pi^T m for wd1/wd2/metropolis, pi the left Perron
  vector of W; ratio: (6.7) with w = 1/V);
* ``weighted_average``: E of (6.7) from that filter's own w_ii (metropolis, ratio: 1/V);
* ``plain_average``: mean of the measurements;
* ``iterations_to_1e-3`` / ``iterations_to_1e-6``: first iteration from which every node
  stays within that distance of its own filter's limit (None: not within the run);
* ``slowest_node``: the node that got within 1e-6 last; ``degrees``: neighbours per node.
"""

from __future__ import annotations

import numpy as np

from agent.mapping.filters import iterations_to, reference
from agent.mapping.params import FILTERS
from world.sim.field import FieldModel, measure
from world.sim.radio import link_edges

__all__ = ["cf_test"]

PLOT_ITERATIONS = 400
"""Iterations kept for the convergence plot."""


def cf_test(sc, q0: np.ndarray) -> tuple[dict[str, object], dict[str, object]]:
    """(summary, arrays for the plots)."""
    model = FieldModel(sc.field)
    mp = sc.sensing
    obs = measure(model, mp, q0, 0, sc.seed)
    sel = obs.cell == 0
    who = obs.row[sel]
    m, var = obs.value[sel], obs.var[sel]
    e = link_edges(q0[who], sc.radio_range_m)
    n = len(who)
    adj = np.zeros((n, n), dtype=bool)
    adj[e.i, e.j] = True
    adj = adj | adj.T
    iters = sc.metrics.cf_test_iterations
    c1, c2 = mp.c1(sc.swarm.n), mp.c2()
    out: dict[str, object] = {"nodes": n, "truth": float(model.truth[0]), "degrees": adj.sum(axis=1).tolist(),
                              "c1_w": c1, "c2_w": c2, "iterations": iters}
    arrays: dict[str, object] = {}
    filters: dict[str, object] = {}
    for name in FILTERS:
        run = reference(name, m, var, adj, iters, c1, c2)
        it3, _ = iterations_to(run.estimates, run.limit, 1e-3)
        it6, slow = iterations_to(run.estimates, run.limit, 1e-6)
        filters[name] = {"iterations_to_1e-3": it3, "iterations_to_1e-6": it6, "limit": run.limit,
                         "weighted_average": run.weighted_average, "plain_average": run.plain_average,
                         "limit_minus_weighted_average": run.limit - run.weighted_average,
                         "slowest_node": None if slow is None else int(who[slow])}
        arrays[name] = {"error": run.estimates[: PLOT_ITERATIONS + 1] - run.limit,
                        "estimates": run.estimates[: PLOT_ITERATIONS + 1]}
    out["filters"] = filters
    arrays["ids"] = who.tolist()
    return out, arrays
