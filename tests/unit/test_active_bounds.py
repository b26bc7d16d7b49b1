"""Active sensing's confidence bounds in the run's own scale (``sensing.confidence_scale``,
agent/mapping/active.py, docs/claims.md C6.4): numbers by hand, and the repulsion of (6.48)
acting where with the absolute bounds it cannot."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from agent.mapping.active import attraction, confidence_bounds, distance_factor, repulsion
from agent.mapping.params import MappingParams


def test_absolute_bounds_are_the_configured_numbers():
    conf = np.array([[0.0, 10.0, 30.0], [5.0, 0.0, 0.0]])
    lo, hi = confidence_bounds(conf, 500.0, 1900.0, "absolute")
    assert lo.shape == hi.shape == (2, 1) and lo.ravel().tolist() == [500.0] * 2 and hi.ravel().tolist() == [1900.0] * 2


def test_mean_bounds_by_hand():
    """The printed pair over its midpoint (1200): 500 / 1200 and 1900 / 1200 of the row's mean
    confidence over the cells it has any confidence in; a row that has seen nothing: 0."""
    conf = np.array([[0.0, 10.0, 30.0], [5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    lo, hi = confidence_bounds(conf, 500.0, 1900.0, "mean")
    assert lo.ravel() == pytest.approx([20.0 * 500 / 1200, 5.0 * 500 / 1200, 0.0])
    assert hi.ravel() == pytest.approx([20.0 * 1900 / 1200, 5.0 * 1900 / 1200, 0.0])
    same, _ = confidence_bounds(conf, 0.5e5, 1.9e5, "mean")   # the printed numbers: the same ratio
    assert same.ravel() == pytest.approx(lo.ravel())
    lo100, hi100 = confidence_bounds(conf * 100.0, 500.0, 1900.0, "mean")   # unit-free
    assert lo100.ravel() == pytest.approx(100 * lo.ravel()) and hi100.ravel() == pytest.approx(100 * hi.ravel())
    with pytest.raises(ValueError):
        confidence_bounds(conf, 1.0, 2.0, "relative")


def test_scale_is_a_strict_option():
    assert MappingParams().confidence_scale == "absolute"
    assert msgspec.convert({"confidence_scale": "mean"}, MappingParams).confidence_scale == "mean"
    with pytest.raises(msgspec.ValidationError):
        msgspec.convert({"confidence_scale": "relative"}, MappingParams)


def test_repulsion_acts_with_the_run_scale_and_not_with_the_absolute_bounds():
    """One agent at the origin, 4 covered cells with confidences 10, 20, 30 and 100 (our unit's
    order of magnitude): above the absolute W_d^H = 1900 is none, so f_rep = 0; in the run's scale
    W_d^H = 1.583 x 40 = 63.3 and the cell at 100 pushes the agent away from it."""
    q = np.zeros((1, 2))
    centers = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.5, 0.5]])
    conf = np.array([[10.0, 20.0, 30.0, 100.0]])
    cov = np.ones((1, 4), dtype=bool)
    args = (1.6, 0.1, 0.2)
    _, hi_abs = confidence_bounds(conf, 500.0, 1900.0, "absolute")
    lo, hi = confidence_bounds(conf, 500.0, 1900.0, "mean")
    assert np.array_equal(repulsion(q, centers, conf, cov, hi_abs, 1.0, *args), np.zeros((1, 2)))
    f = repulsion(q, centers, conf, cov, hi, 1.0, *args)
    assert f[0] @ centers[3] < 0 and abs(f[0, 0] - f[0, 1]) < 1e-12     # straight away from (0.5, 0.5)
    # attraction: absolute W_d^L = 500 pulls towards all four; in the run's scale (16.7) only to the cell at 10
    a = attraction(q, centers, conf, cov, lo, 1.0, *args)
    only = attraction(q, centers[:1], conf[:, :1], cov[:, :1], lo, 1.0, *args)
    assert np.array_equal(a, only) and a[0, 0] > 0 and a[0, 1] == 0.0
    # a per-row bound equals the same number given as a scalar, bit for bit
    assert np.array_equal(repulsion(q, centers, conf, cov, float(hi[0, 0]), 1.0, *args), f)
    assert np.array_equal(distance_factor(conf, cov, lo, lo[:, 0]), distance_factor(conf, cov, float(lo[0, 0]),
                                                                                      float(lo[0, 0])))
