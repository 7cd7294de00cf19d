"""The planner through the bindings: arrays in and out, statuses, errors, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import dse


def test_plan_returns_arrays_of_documented_shapes(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    ps = planner.plan(straight.ego, theta, 0.0)
    P = planner.num_policies
    assert P == 1024
    assert ps.features.shape == (P, 15) and ps.features.dtype == np.float32
    assert ps.actions.shape == (P, 8) and ps.actions.dtype == np.float32
    assert ps.valid.shape == (P,) and ps.valid.dtype == np.bool_
    assert ps.value.shape == (P,)
    assert ps.status == dse.PlanStatus.OK
    assert ps.valid[ps.optimal_index]
    # value = -theta . f, and the optimal index is the argmax over valid policies.
    np.testing.assert_allclose(
        ps.value, -(ps.features.astype(np.float64) @ theta), rtol=1e-4, atol=1e-3
    )
    best = np.flatnonzero(ps.valid)[np.argmax(ps.value[ps.valid])]
    assert ps.value[best] == ps.value[ps.optimal_index]
    assert (ps.features >= 0).all(), "every feature is a non-negative cost"
    assert ps.num_valid == int(ps.valid.sum())


def test_arrays_outlive_the_policy_set_object(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    feats = planner.plan(straight.ego, theta, 0.0).features  # the PolicySet is dropped here
    first = feats.copy()
    planner.plan(dse.VehicleState(x=20.0, v=5.0), theta, 1.0)
    np.testing.assert_array_equal(feats, first)  # a view of its own copy, not of the planner


def test_deterministic_for_seed_and_thread_count(straight, theta):
    sets = []
    for threads in (1, 2):
        params = dse.PlannerParams()
        params.tree.branching = dse.PolicyTreeParams.branching_for(1024)
        params.tree.seed = 7
        params.num_threads = threads
        sets.append(dse.Planner(straight, params).plan(straight.ego, theta, 0.0))
    np.testing.assert_array_equal(sets[0].features, sets[1].features)
    np.testing.assert_array_equal(sets[0].actions, sets[1].actions)
    other = dse.PlannerParams()
    other.tree.branching = dse.PolicyTreeParams.branching_for(1024)
    other.tree.seed = 8
    third = dse.Planner(straight, other).plan(straight.ego, theta, 0.0)
    assert not np.array_equal(third.actions, sets[0].actions)


def test_set_does_not_depend_on_theta(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    a = planner.plan(straight.ego, theta, 0.0)
    b = planner.plan(straight.ego, np.ones(15), 0.0)
    np.testing.assert_array_equal(a.features, b.features)
    assert not np.array_equal(a.value, b.value)
    c = planner.revalue(theta)
    np.testing.assert_array_equal(c.value, a.value)


def test_policy_states_start_at_root_and_respect_limits(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    ps = planner.plan(straight.ego, theta, 0.0)
    states = planner.policy_states()
    assert states.shape == (1024, planner.num_steps + 1, 6)
    np.testing.assert_allclose(states[:, 0, :4], [[5.0, 0.0, 0.0, 10.0]] * 1024)
    vp = small_params.vehicle
    assert (states[:, :, 3] >= 0).all()
    assert np.abs(states[:, :, 5]).max() <= vp.max_steer_rad + 1e-6
    rate = np.abs(np.diff(states[:, :, 5], axis=1)) / small_params.tree.dt_s
    assert rate.max() <= vp.max_steer_rate_radps + 1e-4
    # The actions are the steering / acceleration commands at the 4 control points.
    np.testing.assert_allclose(
        states[ps.optimal_index, -1, 5], ps.actions[ps.optimal_index, 6], atol=1e-6
    )
    with pytest.raises(IndexError, match="outside"):
        planner.policy_states([5000])


@pytest.mark.parametrize(
    ("state", "match"),
    [
        ([0.0, 0.0, np.nan, 1.0], r"Planner.plan\(\): state.yaw must be finite, got nan"),
        ([0.0, 0.0, 0.0, np.inf], r"state.v must be finite, got inf"),
        ([0.0, 0.0, 0.0, -1.0], r"state.v must be >= 0, got -1"),
        ([500.0, 0.0, 0.0, 1.0], r"m from the route"),
        ([1.0, 2.0, 3.0], r"state must be a VehicleState or an array of 4"),
    ],
)
def test_bad_state_raises_value_error(straight, small_params, theta, state, match):
    planner = dse.Planner(straight, small_params)
    with pytest.raises(ValueError, match=match):
        planner.plan(state, theta, 0.0)


@pytest.mark.parametrize(
    ("theta", "match"),
    [
        (np.ones((15, 1)), r"theta must have shape \(15,\), got \(15, 1\)"),
        (np.ones(14), r"theta must have shape \(15,\), got \(14,\)"),
        (np.ones(15, dtype=complex), "theta must be a real numeric array, got dtype complex128"),
        (np.full(15, np.nan), r"theta\[0\] \(lon_acceleration\) must be finite and >= 0, got nan"),
        (-np.ones(15), r"must be finite and >= 0, got -1"),
        (np.full(15, 1e308), r"theta\[0\] \(lon_acceleration\) must be <= 1e\+20 .*got 1e\+308"),
        ("abc", "theta must be"),
    ],
)
def test_bad_theta_raises_value_error(straight, small_params, theta, match):
    planner = dse.Planner(straight, small_params)
    with pytest.raises(ValueError, match=match):
        planner.plan(straight.ego, theta, 0.0)


def test_bad_time_raises(straight, small_params, theta):
    with pytest.raises(ValueError, match="time_s must be finite"):
        dse.Planner(straight, small_params).plan(straight.ego, theta, float("nan"))


@settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    theta=hnp.arrays(
        np.float64, 15, elements=st.floats(0, 100, allow_nan=False, allow_infinity=False)
    ),
    lateral=st.floats(-1.0, 1.0),
    speed=st.floats(0.0, 15.0),
)
def test_any_valid_input_plans_without_error(data_dir, theta, lateral, speed):
    straight = dse.Scenario.load(str(data_dir / "straight.json"))
    params = dse.PlannerParams()
    params.tree.branching = [4, 4, 2, 2]
    planner = dse.Planner(straight, params)
    ps = planner.plan([10.0, lateral, 0.0, speed], theta, 0.0)
    assert ps.status in (dse.PlanStatus.OK, dse.PlanStatus.NO_VALID_POLICY)
    assert np.isfinite(ps.features).all()
    assert 0 <= ps.optimal_index < 64


def test_deadline_returns_best_so_far(straight, theta):
    params = dse.PlannerParams()
    params.tree.branching = dse.PolicyTreeParams.branching_for(65536)
    params.deadline_ms = 1e-3  # expires before the first parallel unit
    planner = dse.Planner(straight, params)
    ps = planner.plan(straight.ego, theta, 0.0)
    assert ps.status == dse.PlanStatus.DEADLINE
    assert ps.num_evaluated < 65536
    reasons = ps.invalid_reason
    assert (reasons[~ps.valid] & int(dse.InvalidReason.NOT_EVALUATED)).any()


def test_params_validation_names_the_field(straight):
    params = dse.PlannerParams()
    params.tree.branching = [4, 0, 2, 2]
    with pytest.raises(ValueError, match=r"branching\[1\] must be >= 1, got 0"):
        dse.Planner(straight, params)
    params = dse.PlannerParams()
    params.vehicle.wheelbase_m = -1.0
    with pytest.raises(ValueError, match="wheelbase_m must be positive, got -1"):
        dse.Planner(straight, params)
    with pytest.raises(ValueError, match="power of two"):
        dse.PolicyTreeParams.branching_for(1000)


def test_branching_for_spreads_levels():
    assert dse.PolicyTreeParams.branching_for(16384) == [16, 16, 8, 8]
    assert dse.PolicyTreeParams.branching_for(4096) == [8, 8, 8, 8]
    assert dse.PolicyTreeParams.branching_for(65536) == [16, 16, 16, 16]


def test_closed_loop_drives_forward_in_lane(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    loop = dse.ClosedLoopParams()
    loop.cycles = 60
    log = dse.drive_closed_loop(planner, straight.ego, theta, loop)
    assert len(log["time_s"]) == 60
    assert (np.diff(log["route_s_m"]) > 0).all()
    assert np.abs(log["lateral_m"]).max() < 1.0
    assert not log["fallback_brake"].any()
    assert (log["status"] == int(dse.PlanStatus.OK)).all()


def test_closed_loop_rejects_nan_start(straight, small_params, theta):
    planner = dse.Planner(straight, small_params)
    with pytest.raises(ValueError, match=r"state\.x must be finite"):
        dse.drive_closed_loop(planner, [np.nan, 0, 0, 1], theta)


def test_the_prefetched_window_gives_the_same_sets(straight, theta):
    """A planner that takes its windows from the prefetch thread plans exactly the sets of one
    that rasterises them itself, along a drive that crosses several windows."""
    planners = {}
    for prefetch in (True, False):
        params = dse.PlannerParams()
        params.tree.branching = dse.PolicyTreeParams.branching_for(256)
        params.prefetch_maps = prefetch
        planners[prefetch] = dse.Planner(straight, params)
    assert dse.PlannerParams().prefetch_maps, "on by default"
    prefetched = rebuilt = 0
    for k in range(60):
        state = dse.VehicleState(x=5.0 + 0.8 * k, v=8.0)
        sets = {p: planner.plan(state, theta, 0.1 * k) for p, planner in planners.items()}
        np.testing.assert_array_equal(sets[True].features, sets[False].features)
        np.testing.assert_array_equal(sets[True].valid, sets[False].valid)
        assert sets[True].map_rebuilt == sets[False].map_rebuilt
        assert not sets[False].map_prefetched
        prefetched += sets[True].map_prefetched
        rebuilt += sets[True].map_rebuilt
        planners[True].wait_for_prefetch()
    assert rebuilt >= 4 and prefetched == rebuilt - 1, (rebuilt, prefetched)
    assert planners[True].prefetched_windows >= prefetched
    assert planners[False].prefetched_windows == 0


def test_every_rollout_kernel_plans_the_scalar_set(straight, theta):
    """The vectorised rollout kernels this CPU runs give the scalar reference's set exactly
    through the bindings; AUTO resolves to the widest one, and a kernel is named in errors."""
    kernels = [k for k in (dse.RolloutKernel.SSE2, dse.RolloutKernel.AVX2) if dse.cpu_supports(k)]
    assert dse.RolloutKernel.SSE2 in kernels, "SSE2 runs on every x86-64 CPU"
    sets = {}
    for kernel in [dse.RolloutKernel.SCALAR, *kernels]:
        params = dse.PlannerParams()
        params.tree.branching = dse.PolicyTreeParams.branching_for(512)
        params.rollout = kernel
        planner = dse.Planner(straight, params)
        assert planner.rollout_kernel == kernel
        sets[kernel] = planner.plan(dse.VehicleState(x=5.0, y=0.6, yaw=0.05, v=9.0), theta, 0.3)
    ref = sets[dse.RolloutKernel.SCALAR]
    for kernel in kernels:
        np.testing.assert_array_equal(sets[kernel].features, ref.features, err_msg=kernel.name)
        np.testing.assert_array_equal(sets[kernel].invalid_reason, ref.invalid_reason)
        assert sets[kernel].optimal_index == ref.optimal_index
    assert dse.PlannerParams().rollout == dse.RolloutKernel.AUTO
    assert dse.Planner(straight, dse.PlannerParams()).rollout_kernel == kernels[-1]
    if not dse.cpu_supports(dse.RolloutKernel.AVX2):
        params = dse.PlannerParams()
        params.rollout = dse.RolloutKernel.AVX2
        with pytest.raises(ValueError, match="avx2 needs AVX2"):
            dse.Planner(straight, params)
