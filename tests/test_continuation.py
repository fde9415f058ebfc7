"""The generic pseudo-arclength continuation: curves with folds, closed curves, failures."""

from __future__ import annotations

import numpy as np
import pytest

from nlgshimmy.analysis.bifurcation.continuation import (
    ContinuationError,
    ContinuationSettings,
    continue_branch,
    locate_event,
    newton,
)


def circle(u):
    return np.array([u[0] ** 2 + u[1] ** 2 - 1.0])


def circle_jac(u):
    return np.array([[2 * u[0], 2 * u[1]]])


def test_circle_is_followed_through_both_folds_and_closes():
    br = continue_branch(circle, circle_jac, [1.0, 0.05], settings=ContinuationSettings(
        h0=0.1, h_max=0.2, max_steps=500))
    assert br.status == "closed"
    assert np.allclose(np.hypot(*br.points.T), 1.0, atol=1e-9)
    # passes both folds x = +-1 of the parameter u[1]... and both of u[0]
    assert br.points[:, 0].min() < -0.99 and br.points[:, 1].min() < -0.99
    assert br.arclength[-1] == pytest.approx(2 * np.pi, rel=0.02)


def test_fold_of_a_parabola_and_event_location():
    # r = x^2 - mu: a fold at mu = 0; continue in mu from mu = 1 downwards past the fold
    def r(u):
        return np.array([u[0] ** 2 - u[1]])

    def j(u):
        return np.array([[2 * u[0], -1.0]])

    br = continue_branch(r, j, [1.0, 1.0], direction=[-1.0, -1.0],
                         settings=ContinuationSettings(h0=0.1, max_steps=60),
                         upper=[np.inf, 1.5], monitors={"x": lambda u: u[0]})
    assert br.status == "bounds"
    assert br.points[-1, 0] < -1.0  # went round the fold onto the other half
    (ev,) = br.events
    loc = locate_event(r, j, br, ev, lambda u: u[0])
    assert loc.converged and abs(loc.u[0]) < 1e-10 and abs(loc.u[1]) < 1e-10


def test_non_converging_step_reports_last_good_point():
    # a curve that stops existing at mu = 0.5 (the residual is NaN beyond): the branch ends
    def r(u):
        return np.array([u[0] - u[1] + (np.nan if u[1] > 0.5 else 0.0)])

    def j(u):
        return np.array([[1.0, -1.0]])

    br = continue_branch(r, j, [0.0, 0.0], settings=ContinuationSettings(h0=0.05, max_steps=100))
    assert br.status == "step_too_small" and br.failed
    assert "residual not finite" in br.message
    assert 0.5 - 1e-5 < br.last_good[1] <= 0.5
    assert np.allclose(br.points[:, 0], br.points[:, 1])


def test_start_failure_is_a_status_not_an_exception():
    br = continue_branch(lambda u: np.array([u[0] ** 2 + 1.0]), lambda u: np.array([[2 * u[0], 0.0]]),
                         [0.3, 0.0])
    assert br.status == "start_failed" and len(br) == 1


def test_bad_settings_raise():
    with pytest.raises(ContinuationError, match="h_min"):
        continue_branch(circle, circle_jac, [1.0, 0.0], settings=ContinuationSettings(h0=1.0, h_max=0.5))


def test_newton_bordered_square():
    res = newton(circle, circle_jac, np.array([0.9, 0.5]), border=(np.array([1.0, -1.0]), 0.0))
    assert res.converged and np.allclose(res.u, [2 ** -0.5, 2 ** -0.5])


def test_sparse_jacobian_gives_the_dense_branch():
    from scipy.sparse import csr_matrix

    settings = ContinuationSettings(h0=0.1, h_max=0.2, max_steps=40)
    dense = continue_branch(circle, circle_jac, [1.0, 0.05], settings=settings)
    sparse = continue_branch(circle, lambda u: csr_matrix(circle_jac(u)), [1.0, 0.05],
                             settings=settings)
    assert sparse.status == dense.status and len(sparse) == len(dense)
    np.testing.assert_allclose(sparse.points, dense.points, rtol=1e-12, atol=1e-12)
