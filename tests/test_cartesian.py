"""Straight-line moves (ArtCart = 1) with the real Pinocchio model, the closed-form IK and the
real Ruckig: the tool stays on the line, no joint exceeds its limits, bad lines are refused
before anything moves."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm import ik
from rx90tui.arm.cartesian import CubicJointPath, plan_cartesian_move
from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.rotations import rotation_angle_between
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import JointLimits, MoveRejected

SETTINGS = ArmSettings()
MODEL = ArmModel(SETTINGS)
LIMITS = JointLimits.from_settings(SETTINGS)
PERIOD = SETTINGS.control_period_s
Q0 = SETTINGS.start_pose_rad
START = MODEL.fk(Q0)
TOL = 1e-9


def _plan(target: Pose, tps: float = 0.5, q0: np.ndarray = Q0):
    return plan_cartesian_move(MODEL, q0, target, tps, LIMITS, ik.solve_nearest)


def _shifted(d_m, rotation: np.ndarray | None = None) -> Pose:
    return Pose(
        START.position_m + np.asarray(d_m, dtype=float),
        START.rotation if rotation is None else rotation,
    )


def _check_executed_line(plan, start: Pose, target: Pose) -> None:
    """At every control period: on the straight line, on the slerp, within VMAX and AMAX."""
    direction = target.position_m - start.position_m
    length = float(np.linalg.norm(direction))
    total_angle = rotation_angle_between(start.rotation, target.rotation)
    for t in np.arange(0.0, plan.duration + PERIOD, PERIOD):
        q, v, a = plan.at(t)
        assert np.all(q >= LIMITS.q_min - TOL) and np.all(q <= LIMITS.q_max + TOL)
        assert np.all(np.abs(v) <= LIMITS.vmax * (1 + TOL))
        assert np.all(np.abs(a) <= LIMITS.amax * (1 + TOL))
        pose = MODEL.fk(q)
        offset = pose.position_m - start.position_m
        angle = rotation_angle_between(start.rotation, pose.rotation)
        # The path variable s read back from whichever of position and angle moves more
        # (in 1 mm : 1° terms), so that a tiny translation does not make it noisy.
        if length > 0.0 and length / 1e-3 >= total_angle / math.radians(1.0):
            along = float(offset @ direction) / length
            assert -1e-6 <= along <= length + 1e-6
            s = along / length
        elif total_angle > 0.0:
            s = angle / total_angle
        else:  # a null line: the tool stays put
            s = 0.0
        assert np.linalg.norm(offset - s * direction) < 1e-5  # 10 µm off the line
        expected = start.rotation @ _slerp_step(start, target, s)
        assert rotation_angle_between(pose.rotation, expected) < 1e-4


def _slerp_step(start: Pose, target: Pose, s: float) -> np.ndarray:
    return pin.exp3(s * pin.log3(start.rotation.T @ target.rotation))


def test_a_line_is_straight_within_limits_and_ends_on_target() -> None:
    target = _shifted([-0.05, 0.10, 0.04])
    plan = _plan(target)
    _check_executed_line(plan, START, target)
    q_end, v_end, a_end = plan.at(plan.duration)
    np.testing.assert_array_equal(q_end, plan.target)
    assert not np.any(v_end) and not np.any(a_end)
    np.testing.assert_allclose(MODEL.fk(q_end).position_m, target.position_m, atol=1e-9)
    np.testing.assert_array_equal(plan.at(0.0)[0], Q0)  # starts exactly where the arm is


def test_a_line_with_a_turn_of_the_tool() -> None:
    turn = START.rotation @ Pose.from_xyz_rpy(0, 0, 0, 0.3, -0.2, 0.4).rotation
    target = _shifted([0.0, -0.08, 0.0], turn)
    plan = _plan(target)
    _check_executed_line(plan, START, target)
    assert rotation_angle_between(MODEL.fk(plan.target).rotation, turn) < 1e-9


def test_a_pure_rotation_keeps_the_tool_point_still() -> None:
    turn = START.rotation @ Pose.from_xyz_rpy(0, 0, 0, 0.0, 0.0, 0.5).rotation
    target = _shifted([0.0, 0.0, 0.0], turn)
    plan = _plan(target)
    assert plan.path_length_m < 1e-12
    _check_executed_line(plan, START, target)


def test_duration_is_a_minimum_and_slowing_is_reported() -> None:
    target = _shifted([0.0, 0.05, 0.0])
    slow = _plan(target, tps=10.0)
    assert slow.duration == pytest.approx(10.0, abs=1e-9) and not slow.slowed
    fast = _plan(target, tps=0.01)
    assert fast.slowed and fast.duration > 0.01 and fast.requested_duration == 0.01


def test_a_null_line_holds_for_the_requested_time() -> None:
    plan = _plan(START, tps=0.7)
    assert plan.duration == 0.7 and not plan.slowed
    np.testing.assert_array_equal(plan.at(0.3)[0], Q0)


def test_a_line_beyond_ruckigs_duration_limit_is_refused_with_its_code() -> None:
    with pytest.raises(MoveRejected) as err:
        _plan(_shifted([0.0, 0.05, 0.0]), tps=10_000.0)
    assert err.value.reason.startswith(
        "the planner could not time this straight line (Ruckig error -101: trajectory duration"
    )


@pytest.mark.parametrize(
    ("offset_m", "needle"),
    [
        ([0.15, 0.0, 0.0], "unreachable"),  # beyond reach
        ([2.0, 0.0, 0.0], "unreachable"),
    ],
)
def test_bad_lines_are_refused_with_the_reason(offset_m, needle) -> None:
    with pytest.raises(MoveRejected) as err:
        _plan(_shifted(offset_m))
    assert needle in err.value.reason


def test_a_line_that_turns_j1_past_its_range_is_refused() -> None:
    q0 = np.radians([150.0, -60.0, 135.0, 0.0, 60.0, 0.0])
    start = MODEL.fk(q0)
    target = Pose(start.position_m + [0.0, -0.2, 0.0], start.rotation)  # J1 would pass 160°
    with pytest.raises(MoveRejected) as err:
        _plan(target, q0=q0)
    assert "joint range of J1" in err.value.reason


def test_a_line_through_the_wrist_singularity_is_refused() -> None:
    # Both ends are well-conditioned (J5 = +60° and -30°); half-way the wrist passes J5 = 0.
    target = MODEL.fk(np.radians([0.0, -60.0, 135.0, 0.0, -30.0, 0.0]))
    with pytest.raises(MoveRejected) as err:
        _plan(target)
    assert "singularity" in err.value.reason


def test_a_line_from_a_singular_pose_is_refused() -> None:
    ready = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    start = MODEL.fk(ready)
    with pytest.raises(MoveRejected) as err:
        plan_cartesian_move(
            MODEL,
            ready,
            Pose(start.position_m - [0, 0, 0.05], start.rotation),
            1.0,
            LIMITS,
            ik.solve_nearest,
        )
    assert "singular" in err.value.reason


@pytest.mark.parametrize("tps", [0.0, -1.0, math.inf, math.nan])
def test_non_positive_durations_are_refused(tps) -> None:
    with pytest.raises(MoveRejected):
        _plan(_shifted([0.0, 0.05, 0.0]), tps=tps)


@settings(max_examples=12, deadline=None)
@given(
    d=st.tuples(*[st.floats(-0.06, 0.06) for _ in range(3)]),
    rpy=st.tuples(*[st.floats(-0.3, 0.3) for _ in range(3)]),
    tps=st.floats(0.05, 2.0),
)
def test_property_short_lines_near_the_start_pose(d, rpy, tps) -> None:
    target = _shifted(d, START.rotation @ Pose.from_xyz_rpy(0, 0, 0, *rpy).rotation)
    try:
        plan = _plan(target, tps)
    except MoveRejected as err:  # a refusal must say why
        assert err.reason
        return
    _check_executed_line(plan, START, target)
    assert plan.duration >= tps - 1e-9


def test_spline_bounds_are_exact_against_dense_sampling() -> None:
    rng = np.random.default_rng(3)
    s = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0, 1, 12)]))
    q = np.column_stack(
        [np.sin(3 * s), s**3 - s, np.cos(5 * s) * s, rng.normal(size=s.size) * 0.01, s, 0 * s]
    )
    path = CubicJointPath.through(s, q)
    dense = np.linspace(0.0, 1.0, 20001)
    values = np.array([path.evaluate(x) for x in dense])  # (n, 3, 6)
    for k, knot in enumerate(s):
        np.testing.assert_allclose(path.evaluate(knot)[0], q[k], atol=1e-12)
    dq_max, ddq_max, _ = path.derivative_bounds()
    assert np.all(np.max(np.abs(values[:, 1]), axis=0) <= dq_max + 1e-12)
    assert np.all(np.max(np.abs(values[:, 1]), axis=0) >= dq_max * 0.999)
    assert np.all(np.max(np.abs(values[:, 2]), axis=0) <= ddq_max + 1e-12)
    lo, hi = path.position_extrema()
    assert np.all(values[:, 0].min(axis=0) >= lo - 1e-12)
    assert np.all(values[:, 0].max(axis=0) <= hi + 1e-12)
    np.testing.assert_allclose(values[:, 0].min(axis=0), lo, atol=1e-6)
    np.testing.assert_allclose(values[:, 0].max(axis=0), hi, atol=1e-6)
