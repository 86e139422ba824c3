"""Joint trajectories with the real Ruckig: move orders within every limit, the VMAX protection
done per joint, streaming with the braking-distance clamp."""

from __future__ import annotations

import math

import numpy as np
import pytest
import ruckig
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import (
    RUCKIG_ERRORS,
    RUCKIG_MAX_DURATION_S,
    JointLimits,
    MoveRejected,
    OnlineGenerator,
    PlannerFailure,
    _call_ruckig,
    _with_jerk_nudges,
    braking_distance,
    clamp_target_for_braking,
    describe_ruckig_failure,
    plan_joint_move,
    plan_stop,
    quintic_min_duration,
)

SETTINGS = ArmSettings()
LIMITS = JointLimits.from_settings(SETTINGS)
PERIOD = SETTINGS.control_period_s
TOL = 1e-9
ZERO = np.zeros(6)


def _quintic(d: np.ndarray, duration: float, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Speed and acceleration of Corke's jtraj quintic (rest to rest over D) at times t."""
    tau = (t / duration)[:, None]
    speed = d * (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration
    accel = d * (60 * tau - 180 * tau**2 + 120 * tau**3) / duration**2
    return speed, accel


def _sample(plan, period: float = PERIOD):
    times = np.arange(0.0, plan.duration + period, period)
    return [plan.at(t) for t in times]


def _assert_within_limits(samples, limits: JointLimits = LIMITS) -> None:
    for q, v, a in samples:
        assert np.all(q >= limits.q_min - TOL) and np.all(q <= limits.q_max + TOL)
        assert np.all(np.abs(v) <= limits.vmax * (1 + TOL))
        assert np.all(np.abs(a) <= limits.amax * (1 + TOL))


def test_quintic_min_duration_is_the_per_joint_peak_speed_rule() -> None:
    d = np.array([1.0, -0.5, 0.2, 2.0, 0.0, 3.0])
    t_min = quintic_min_duration(d, LIMITS.vmax)
    assert t_min == pytest.approx(max(1.875 * abs(d) / LIMITS.vmax))
    # At that duration the quintic peaks exactly at VMAX on the limiting joint, and no faster.
    speed, _ = _quintic(d, t_min, np.linspace(0.0, t_min, 2001))
    ratio = np.max(np.abs(speed), axis=0) / LIMITS.vmax
    assert ratio.max() == pytest.approx(1.0, rel=1e-6)
    # The original's mean-speed test (D/T < VMAX) accepts a duration 15/8 shorter: too fast.
    t_mean = max(abs(d) / LIMITS.vmax) * 1.0001
    speed, _ = _quintic(d, t_mean, np.linspace(0.0, t_mean, 2001))
    assert (np.max(np.abs(speed), axis=0) / LIMITS.vmax).max() > 1.8


def test_a_vmax_safe_quintic_can_still_break_amax_where_ruckig_does_not() -> None:
    d = np.array([2.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    t_quintic = quintic_min_duration(d, LIMITS.vmax)
    _, accel = _quintic(d, t_quintic, np.linspace(0.0, t_quintic, 2001))
    assert np.max(np.abs(accel[:, 0])) > LIMITS.amax[0]
    q0 = np.radians([-60.0, -60.0, 135.0, 0.0, 60.0, 0.0])
    plan = plan_joint_move(q0, ZERO, ZERO, q0 + d, t_quintic, LIMITS)
    assert plan.slowed and plan.duration > t_quintic
    _assert_within_limits(_sample(plan))


def test_feasible_duration_is_obeyed_exactly() -> None:
    q0 = SETTINGS.start_pose_rad
    target = q0 + np.radians([10.0, -5.0, -20.0, 30.0, 5.0, -40.0])
    plan = plan_joint_move(q0, ZERO, ZERO, target, 3.0, LIMITS)
    assert plan.duration == pytest.approx(3.0, abs=1e-9)
    assert not plan.slowed
    assert plan.requested_duration == 3.0


def test_too_short_duration_is_slowed_and_says_so() -> None:
    q0 = SETTINGS.start_pose_rad
    target = q0 + np.radians([90.0, 0.0, -60.0, 0.0, 0.0, 0.0])
    plan = plan_joint_move(q0, ZERO, ZERO, target, 0.05, LIMITS)
    assert plan.slowed
    assert plan.duration > 0.05
    assert plan.requested_duration == 0.05
    _assert_within_limits(_sample(plan))


def test_at_is_clamped_to_the_move() -> None:
    q0 = SETTINGS.start_pose_rad
    target = q0 + 0.1
    target[2] = q0[2] - 0.1
    plan = plan_joint_move(q0, ZERO, ZERO, target, 1.0, LIMITS)
    q, v, a = plan.at(-5.0)
    np.testing.assert_allclose(q, q0, atol=1e-12)
    q, v, a = plan.at(plan.duration + 5.0)
    np.testing.assert_array_equal(q, target)
    assert not np.any(v) and not np.any(a)


@pytest.mark.parametrize(
    ("target_deg", "duration", "needle"),
    [
        ((0, -60, 135, 0, 130, 0), 1.0, "J5"),
        ((170, -60, 135, 0, 60, 0), 1.0, "J1"),
        ((0, -60, 135, 0, 60, 0), 0.0, "positive"),
        ((0, -60, 135, 0, 60, 0), -1.0, "positive"),
        ((0, -60, 135, 0, 60, 0), math.nan, "positive"),
        ((0, -60, math.nan, 0, 60, 0), 1.0, "finite"),
        ((0, -60, 135, 0, 60), 1.0, "6 values"),
    ],
)
def test_bad_move_orders_are_rejected_with_a_reason(target_deg, duration, needle) -> None:
    with pytest.raises(MoveRejected) as err:
        plan_joint_move(
            SETTINGS.start_pose_rad, ZERO, ZERO, np.radians(target_deg), duration, LIMITS
        )
    assert needle in err.value.reason


in_range = st.tuples(*[st.floats(0.0, 1.0) for _ in range(6)]).map(
    lambda u: LIMITS.q_min + np.array(u) * (LIMITS.q_max - LIMITS.q_min)
)


@settings(max_examples=60, deadline=None)
@given(q0=in_range, target=in_range, tps=st.floats(0.01, 6.0))
def test_property_moves_from_rest_stay_within_every_limit_and_end_on_target(
    q0, target, tps
) -> None:
    plan = plan_joint_move(q0, ZERO, ZERO, target, tps, LIMITS)
    assert plan.duration >= tps - 1e-9
    assert plan.slowed == (plan.duration > tps * (1 + 1e-9) + 1e-12)
    samples = _sample(plan)
    _assert_within_limits(samples)
    assert np.max(np.abs(samples[-1][0] - target)) <= 1e-6


@settings(max_examples=40, deadline=None)
@given(
    q0=in_range,
    target=in_range,
    v_frac=st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]),
    a_frac=st.tuples(*[st.floats(-1.0, 1.0) for _ in range(6)]),
    tps=st.floats(0.01, 3.0),
)
def test_property_moves_from_a_moving_state_stay_within_limits_or_are_refused(
    q0, target, v_frac, a_frac, tps
) -> None:
    v0 = np.array(v_frac) * LIMITS.vmax
    a0 = np.array(a_frac) * LIMITS.amax
    # Only states the arm can be in: ramping the acceleration to zero at full jerk must not
    # carry the speed past VMAX (every state of a Ruckig trajectory satisfies this).
    assume(np.all(np.abs(v0 + a0 * np.abs(a0) / (2 * LIMITS.jmax)) <= LIMITS.vmax))
    try:
        plan = plan_joint_move(q0, v0, a0, target, tps, LIMITS)
    except MoveRejected as err:
        assert "overshoot" in err.reason
        return
    _assert_within_limits(_sample(plan)[1:])
    assert np.max(np.abs(plan.at(plan.duration)[0] - target)) <= 1e-6


def test_plan_stop_brings_a_moving_arm_to_rest_within_limits() -> None:
    q0 = SETTINGS.start_pose_rad
    v0 = 0.8 * LIMITS.vmax * np.array([1, -1, -1, 1, -1, 1])
    plan = plan_stop(q0, v0, ZERO, LIMITS)
    samples = _sample(plan)
    _assert_within_limits(samples)
    q_end, v_end, _ = plan.at(plan.duration)
    assert not np.any(v_end)
    np.testing.assert_allclose(q_end, plan.target)


# --- streaming: the online generator and the braking clamp ----------------------------------


def test_online_generator_reaches_a_target_and_lands_on_it() -> None:
    gen = OnlineGenerator(LIMITS, PERIOD)
    q0 = SETTINGS.start_pose_rad
    gen.reset(q0, ZERO, ZERO)
    target = q0 + np.radians([20.0, 10.0, -10.0, 30.0, -20.0, 45.0])
    gen.set_target(target)
    for _ in range(2000):
        q, v, a = gen.step()
        assert np.all(np.abs(v) <= LIMITS.vmax * (1 + TOL))
        assert np.all(np.abs(a) <= LIMITS.amax * (1 + TOL))
        if gen.finished:
            break
    assert gen.finished
    np.testing.assert_array_equal(q, target)


def test_online_stop_decelerates_to_rest_within_limits() -> None:
    gen = OnlineGenerator(LIMITS, PERIOD)
    gen.reset(SETTINGS.start_pose_rad, ZERO, ZERO)
    gen.set_target(SETTINGS.start_pose_rad + np.radians([100.0, -40.0, -80.0, 100.0, 40.0, 100.0]))
    for _ in range(100):
        gen.step()
    assert np.max(np.abs(gen.state()[1])) > 0.5
    gen.stop()
    steps = 0
    while not gen.finished:
        q, v, a = gen.step()
        assert np.all(np.abs(a) <= LIMITS.amax * (1 + TOL))
        steps += 1
        assert steps < 1000
    q, v, a = gen.step()
    assert not np.any(v) and not np.any(a)


@settings(max_examples=60, deadline=None)
@given(
    speed_frac=st.floats(0.0, 1.0),
    accel_frac=st.floats(-1.0, 1.0),
    joint=st.integers(0, 5),
)
def test_property_braking_distance_bounds_the_real_generators_stop(
    speed_frac, accel_frac, joint
) -> None:
    v = speed_frac * LIMITS.vmax[joint]
    a = accel_frac * LIMITS.amax[joint]
    inp = ruckig.InputParameter(1)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v], [a]
    inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    inp.max_velocity = [LIMITS.vmax[joint]]
    inp.max_acceleration = [LIMITS.amax[joint]]
    inp.max_jerk = [LIMITS.jmax[joint]]
    traj = ruckig.Trajectory(1)
    assert ruckig.Ruckig(1).calculate(inp, traj) == ruckig.Result.Working
    reach = traj.position_extrema[0].max
    bound = braking_distance(np.array([v]), LIMITS.amax[joint], LIMITS.jmax[joint])[0]
    assert reach <= bound + 1e-12


def test_clamp_keeps_targets_inside_the_margin_band_and_flags_bound_joints() -> None:
    q = SETTINGS.start_pose_rad
    margin = 0.1
    raw = q.copy()
    raw[0] = LIMITS.q_max[0] + 1.0
    raw[4] = LIMITS.q_min[4] - 1.0
    target, bound = clamp_target_for_braking(q, ZERO, raw, LIMITS, margin)
    assert target[0] == pytest.approx(LIMITS.q_max[0] - margin)
    assert target[4] == pytest.approx(LIMITS.q_min[4] + margin)
    assert bound.tolist() == [True, False, False, False, True, False]
    np.testing.assert_array_equal(target[1:4], raw[1:4])


def test_clamp_flags_a_joint_that_cannot_brake_before_the_band() -> None:
    q = SETTINGS.start_pose_rad.copy()
    margin = 0.1
    q[0] = LIMITS.q_max[0] - margin - 0.05
    v = ZERO.copy()
    v[0] = LIMITS.vmax[0]  # 0.05 rad from the band at full speed: far more than 0.05 to stop
    target, bound = clamp_target_for_braking(q, v, q, LIMITS, margin)
    assert bound[0] and not bound[1:].any()
    np.testing.assert_array_equal(target, q)


def test_clamp_lets_a_joint_already_in_the_band_stay_but_not_go_deeper() -> None:
    q = SETTINGS.start_pose_rad.copy()
    q[2] = LIMITS.q_max[2] - 0.02  # a move order may end inside the 0.1 rad band
    raw = q.copy()
    raw[2] = LIMITS.q_max[2]
    target, bound = clamp_target_for_braking(q, ZERO, raw, LIMITS, 0.1)
    assert target[2] == pytest.approx(q[2])
    assert bound[2]


def test_clamp_rejects_a_margin_that_leaves_no_range() -> None:
    with pytest.raises(ValueError):
        clamp_target_for_braking(ZERO, ZERO, ZERO, LIMITS, 3.0)
    with pytest.raises(ValueError):
        clamp_target_for_braking(ZERO, ZERO, np.full(6, math.nan), LIMITS, 0.1)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    margin=st.sampled_from([0.0, 0.02, 0.1]),
)
def test_property_streaming_with_the_clamp_never_leaves_a_range(seed, margin) -> None:
    """Random target streams, many beyond the ranges, switched at random: the arm, driven by
    the real online generator, stays inside the band and within VMAX/AMAX at every period."""
    rng = np.random.default_rng(seed)
    lo, hi = LIMITS.q_min + margin, LIMITS.q_max - margin
    gen = OnlineGenerator(LIMITS, PERIOD)
    gen.reset(rng.uniform(lo, hi), ZERO, ZERO)
    raw = gen.state()[0]
    for k in range(500):
        if k % int(rng.integers(1, 60)) == 0:
            raw = rng.uniform(LIMITS.q_min - 1.0, LIMITS.q_max + 1.0)
            if rng.random() < 0.5:  # push joints hard against a bound
                raw = np.where(rng.random(6) < 0.5, LIMITS.q_max + 1.0, LIMITS.q_min - 1.0)
        q, v, _ = gen.state()
        target, bound = clamp_target_for_braking(q, v, raw, LIMITS, margin)
        gen.set_target(target, independent=bound)
        q, v, a = gen.step()
        assert np.all(q >= lo - TOL) and np.all(q <= hi + TOL)
        assert np.all(np.abs(v) <= LIMITS.vmax * (1 + TOL))
        assert np.all(np.abs(a) <= LIMITS.amax * (1 + TOL))


def test_a_move_on_a_profile_shape_boundary_is_planned() -> None:
    # ruckig 0.19.4 alone fails ("error in step 1") on this J6 move with the default limits.
    q0 = SETTINGS.start_pose_rad
    target = q0.copy()
    target[5] += math.radians(90.0)
    plan = plan_joint_move(q0, ZERO, ZERO, target, 0.1, LIMITS)
    assert plan.duration == pytest.approx(0.8, abs=1e-6)
    _assert_within_limits(_sample(plan))


def test_a_reversal_from_speed_that_would_overshoot_a_range_is_refused() -> None:
    # J6 at 2.95 rad running at 7.4 rad/s towards its +4.71 rad bound, sent back to -4.71:
    # braking carries it to 5.03 rad, past the bound (ruckig's own position_extrema misses it).
    q0 = SETTINGS.start_pose_rad.copy()
    q0[5] = 2.945
    v0 = ZERO.copy()
    v0[5] = 0.75 * LIMITS.vmax[5]
    target = q0.copy()
    target[5] = LIMITS.q_min[5]
    with pytest.raises(MoveRejected) as err:
        plan_joint_move(q0, v0, ZERO, target, 1.0, LIMITS)
    assert "J6" in err.value.reason and "overshoot" in err.value.reason


# --- planner failures: every one a clear reason --------------------------------------------


@pytest.mark.parametrize("code", sorted(RUCKIG_ERRORS))
def test_every_ruckig_error_code_is_described_with_its_number_and_meaning(code: int) -> None:
    text = describe_ruckig_failure(code)
    assert text == f"Ruckig error {code}: {RUCKIG_ERRORS[code]}"


def test_every_error_of_the_binding_enum_has_a_description() -> None:
    codes = {int(r.value) for r in ruckig.Result} - {0, 1}
    assert codes <= set(RUCKIG_ERRORS)


def _raises(error: Exception):
    def attempt() -> ruckig.Result:
        raise error

    return attempt


@pytest.mark.parametrize(
    ("attempt", "code", "fragment"),
    [
        # the binding's enum lacks -101 and -104: converting them raises ValueError
        (_raises(ValueError("-101 is not a valid Result.")), -101, "numerical limit of 7600 s"),
        (_raises(ValueError("-104 is not a valid Result.")), -104, "zero limits"),
        (_raises(ValueError("-7 is not a valid Result.")), -7, "does not know"),
        (lambda: ruckig.Result.ErrorExecutionTimeCalculation, -110, "execution time"),
        (lambda: ruckig.Result.ErrorInvalidInput, -100, "invalid input"),
        (_raises(ruckig.RuckigError("error in step 1")), None, "error in step 1"),
        (_raises(RuntimeError("std::bad_alloc")), None, "bad_alloc"),
        (_raises(ValueError("something else")), None, "something else"),
    ],
)
def test_every_way_ruckig_fails_becomes_a_planner_failure(attempt, code, fragment) -> None:
    with pytest.raises(PlannerFailure) as caught:
        _call_ruckig(attempt)
    assert caught.value.code == code
    assert fragment in str(caught.value)
    if code is not None:
        assert f"Ruckig error {code}" in str(caught.value)


def test_jerk_nudges_give_up_at_once_on_a_too_long_trajectory() -> None:
    calls = []

    def attempt() -> ruckig.Result:
        calls.append(1)
        raise ValueError("-101 is not a valid Result.")

    inp = ruckig.InputParameter(6)
    inp.max_jerk = LIMITS.jmax.tolist()
    with pytest.raises(PlannerFailure) as caught:
        _with_jerk_nudges(inp, attempt)
    assert caught.value.code == -101 and len(calls) == 1
    assert list(inp.max_jerk) == LIMITS.jmax.tolist()  # restored


def test_a_move_beyond_ruckigs_duration_limit_is_refused_with_its_code() -> None:
    # The order, `10000 0 0.5 -1.0 2.3 0 1 0 10000`, straight to the planner.
    q0 = SETTINGS.start_pose_rad
    target = np.array([0.5, -1.0, 2.3, 0.0, 1.0, 0.0])
    with pytest.raises(MoveRejected) as caught:
        plan_joint_move(q0, ZERO, ZERO, target, 10_000.0, LIMITS)
    assert caught.value.reason == (
        "the planner could not time this joint move (Ruckig error -101: trajectory duration "
        f"beyond the planner's numerical limit of {RUCKIG_MAX_DURATION_S:g} s)"
    )
    # just below the limit it plans
    assert plan_joint_move(q0, ZERO, ZERO, target, 7_000.0, LIMITS).duration == 7_000.0


def _run_out(gen: OnlineGenerator) -> np.ndarray:
    """Step ``gen`` until it finishes; the positions it produced, one row a period."""
    rows = []
    while not gen.finished:
        rows.append(gen.step()[0])
        assert len(rows) < 5000
    return np.array(rows)


# A moving state (rad, rad/s, rad/s²) of a teleoperated arm: J3 speeding and still accelerating.
MOVING = (
    SETTINGS.start_pose_rad + np.radians([0.0, 0.4, -0.8, 0.0, 1.0, 0.0]),
    np.array([0.0, 0.075, -0.276, 0.0, 0.229, 0.0]),
    np.array([0.0, -0.25, -2.97, 0.0, -0.01, 0.0]),
)


@pytest.mark.parametrize("independent", [None, np.array([0, 0, 1, 0, 0, 0], dtype=bool)])
def test_the_preview_of_a_target_is_what_the_generator_then_commands(independent) -> None:
    gen = OnlineGenerator(LIMITS, PERIOD)
    gen.reset(*MOVING)
    target = SETTINGS.start_pose_rad + np.radians([0.0, -3.0, 3.0, 0.0, -0.1, 0.0])
    path = gen.preview(target, independent)
    np.testing.assert_array_equal(gen.state()[0], MOVING[0])  # the preview changed nothing
    gen.set_target(target, independent=independent)
    commanded = _run_out(gen)
    setpoints = path.setpoints()
    assert setpoints.shape == commanded.shape
    np.testing.assert_allclose(setpoints, commanded, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(setpoints[-1], target)
    # The exact extrema bound every setpoint: J3 overshoots its start, then comes back.
    extent = path.extent_rad()
    assert np.all(np.abs(commanded - MOVING[0]).max(axis=0) <= extent + 1e-12)
    assert extent[2] > abs(target[2] - MOVING[0][2])


def test_the_preview_of_a_stop_and_of_a_stream_from_a_reset_are_what_follows() -> None:
    gen = OnlineGenerator(LIMITS, PERIOD)
    gen.reset(*MOVING)
    stop = gen.preview()
    gen.stop()
    np.testing.assert_allclose(stop.setpoints(), _run_out(gen), rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(stop.end_rad, gen.state()[0], rtol=0.0, atol=1e-12)
    # From elsewhere (a stream started from a move order resets the generator first).
    target = MOVING[0] + 0.01
    from_reset = gen.preview(target, start=MOVING)
    gen.reset(*MOVING)
    gen.set_target(target)
    np.testing.assert_allclose(from_reset.setpoints(), _run_out(gen), rtol=0.0, atol=1e-12)
