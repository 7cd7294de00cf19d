"""Projection of a recorded drive into the policy set."""

from __future__ import annotations

import numpy as np
import pytest

import dse


def _zeta_from_policy(planner, index, t0, dt):
    s = planner.policy_states([index])[0]
    t = t0 + dt * np.arange(len(s))
    return np.column_stack([t, s[:, 0], s[:, 1], s[:, 2], s[:, 3]]).astype(np.float64)


def test_own_policy_projects_onto_itself(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    ps = planner.plan(straight.ego, theta, 2.0)
    target = int(np.flatnonzero(ps.valid)[17])
    zeta = _zeta_from_policy(planner, target, 2.0, small_params.tree.dt_s)
    res = dse.Demonstration().project(planner, zeta)
    # The policy itself, or one that drives the very same path (a policy that has braked to a
    # stop is not moved by its later commands): ties are not an error of the projection.
    assert res.distance[target] == pytest.approx(0.0, abs=1e-4)
    assert res.min_distance == pytest.approx(0.0, abs=1e-4)
    paths = planner.policy_states([res.index, target])[:, :, :2]
    np.testing.assert_allclose(paths[0], paths[1], atol=1e-4)
    assert res.covered_steps == planner.num_steps
    assert res.distance.shape == (planner.num_policies,)
    assert (res.distance >= 0).all()


def test_distance_grows_with_lateral_offset(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    ps = planner.plan(straight.ego, theta, 0.0)
    zeta = _zeta_from_policy(planner, ps.optimal_index, 0.0, 0.1)
    demo = dse.Demonstration()
    d0 = demo.project(planner, zeta).distance[ps.optimal_index]
    shifted = zeta.copy()
    shifted[:, 2] += 1.0  # one metre to the left, everywhere
    d1 = demo.project(planner, shifted).distance[ps.optimal_index]
    # The optimal policy moves along x; a 1 m shift in y is purely lateral: d grows by 1 m.
    assert d1 - d0 == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize(
    ("zeta", "match"),
    [
        (np.zeros((10, 4)), r"zeta must have shape \(N, 5\), got \(10, 4\)"),
        (np.zeros((1, 5)), "at least 2 rows"),
        (np.array([[0, 0, 0, 0, 1], [0, 1, 0, 0, 1.0]]), r"zeta\[1, 0\] \(t\) must increase"),
        (np.array([[0, 0, 0, 0, 1], [1, np.nan, 0, 0, 1.0]]), r"zeta\[1, 1\] \(x\) must be finite"),
        (np.array([[50, 0, 0, 0, 1], [51, 1, 0, 0, 1.0]]), "covers no step of the horizon"),
    ],
)
def test_bad_zeta(straight, small_params, theta, zeta, match):
    planner = dse.Planner(straight, small_params)
    planner.plan(straight.ego, theta, 0.0)
    with pytest.raises(ValueError, match=match):
        dse.Demonstration().project(planner, zeta)
