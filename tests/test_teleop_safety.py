"""The safety rules as pure functions: watchdog, jumps, workspace, singularity scaling."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import JointLimits, OnlineGenerator
from rx90tui.errors import ConfigError
from rx90tui.teleop.safety import (
    FlangeChain,
    Workspace,
    braking_displacement,
    clamp_position,
    clamp_tool_target,
    flange_of_tool_target,
    joint_jump_reason,
    jump_reason,
    path_faces,
    path_inside_near_end,
    singularity_scale,
    stopping_bound_m,
    stopping_displacement,
    watchdog_expired,
)
from rx90tui.teleop.settings import TeleopSettings

BOX = Workspace((-0.5, -0.5, -0.3), (0.5, 0.5, 0.9), floor_z_m=-0.1)


def test_watchdog_fires_only_after_the_timeout() -> None:
    assert not watchdog_expired(None, 10.0, 0.1)
    assert not watchdog_expired(10.0, 10.1, 0.1)
    assert watchdog_expired(10.0, 10.1001, 0.1)


def test_jump_by_distance_and_by_angle() -> None:
    a = Pose.from_xyz_rpy(0.5, 0, 0.3, 0, 0, 0)
    assert jump_reason(a, Pose.from_xyz_rpy(0.54, 0, 0.3, 0, 0, 0), 0.05, math.radians(30)) is None
    assert "mm" in jump_reason(a, Pose.from_xyz_rpy(0.56, 0, 0.3, 0, 0, 0), 0.05, math.radians(30))
    assert "°" in jump_reason(a, Pose.from_xyz_rpy(0.5, 0, 0.3, 0.6, 0, 0), 0.05, math.radians(30))
    q = np.zeros(6)
    assert joint_jump_reason(q, q + 0.1, math.radians(30)) is None
    assert "J4" in joint_jump_reason(q, np.array([0, 0, 0, 3.0, 0, 0]), math.radians(30))


def test_workspace_clamp_names_the_faces_and_respects_floor_and_guard() -> None:
    p, faces = clamp_position(np.array([0.7, 0.0, -0.25]), BOX, 0.01)
    np.testing.assert_allclose(p, [0.49, 0.0, -0.09])
    assert faces == ["x max", "z floor"]
    inside, none = clamp_position(np.array([0.1, 0.2, 0.3]), BOX, 0.01)
    assert none == [] and np.allclose(inside, [0.1, 0.2, 0.3])
    assert BOX.contains(p) and not BOX.contains(np.array([0.0, 0.0, -0.2]))


def test_tool_target_is_clamped_at_its_flange() -> None:
    offset = np.array([0.0, 0.0, 0.1])  # a 10 cm tool along the flange's z
    target = Pose.from_xyz_rpy(0.8, 0.0, 0.4, 0.0, 0.0, 0.0)  # tool axis = World z
    clamped, faces, _ = clamp_tool_target(target, offset, np.eye(3), BOX, 0.0)
    assert faces == ["x max"]
    np.testing.assert_allclose(clamped.position_m, [0.5, 0.0, 0.4])
    top = Pose.from_xyz_rpy(0.0, 0.0, 0.95, 0.0, 0.0, 0.0)  # flange at 0.85 < 0.9: inside
    assert clamp_tool_target(top, offset, np.eye(3), BOX, 0.0)[1] == []


def test_singularity_scale_follows_moveit_servo() -> None:
    assert singularity_scale(10, 12, 17, 30).status == "ok"
    mid = singularity_scale(20, 23.5, 17, 30)
    assert mid.status == "slowed" and mid.scale == pytest.approx(0.5)
    assert singularity_scale(29, 31, 17, 30).status == "halted"
    assert singularity_scale(29, math.inf, 17, 30).scale == 0.0
    # leaving: thresholds doubled, so 28 → 25 is not slowed
    assert singularity_scale(28, 25, 17, 30).status == "ok"


def test_settings_reject_bad_values() -> None:
    with pytest.raises(ConfigError, match="watchdog_s"):
        TeleopSettings.from_mapping({"watchdog_s": 0})
    with pytest.raises(ConfigError, match="workspace_min_m"):
        TeleopSettings.from_mapping({"workspace_min_m": [1, 0, 0], "workspace_max_m": [0.5, 1, 1]})
    with pytest.raises(ConfigError, match="unknown"):
        TeleopSettings.from_mapping({"watchdog": 0.1})
    s = TeleopSettings.from_mapping({"joint_jump_max_deg": 20, "workspace_guard_m": 0.02})
    assert s.joint_jump_max_deg == 20 and s.workspace_guard_m == 0.02


ARM = ArmSettings(start_pose_deg=(0.0, 0.0, 0.0, 0.0, 90.0, 0.0))
MODEL = ArmModel(ARM)
CHAIN = FlangeChain(MODEL)
#: Around the start pose's flange (0.535, 0, 0.45) m, as in the property test.
SMALL_BOX = Workspace((0.48, -0.06, 0.38), (0.59, 0.06, 0.51), floor_z_m=0.40)


def test_the_flange_chain_is_the_models_forward_kinematics_for_many_joints_at_once() -> None:
    rng = np.random.default_rng(7)
    q = rng.uniform(ARM.q_min_rad, ARM.q_max_rad, size=(300, 6))
    expected = np.array([MODEL.flange_pose(row).position_m for row in q])
    np.testing.assert_allclose(CHAIN.positions(q), expected, rtol=0.0, atol=1e-12)
    # The RX90's links after each joint, end to end: 0.45 + 0.45 + 0.085 m, ..., 0.
    np.testing.assert_allclose(CHAIN.reach_m, [0.985, 0.985, 0.535, 0.085, 0.085, 0.0])
    # The excursion bound holds for any joint motion, from anywhere.
    for _ in range(500):
        q0 = rng.uniform(ARM.q_min_rad, ARM.q_max_rad)
        dq = rng.uniform(-0.5, 0.5, size=6)
        moved = np.linalg.norm(CHAIN.positions(q0 + dq)[0] - CHAIN.positions(q0)[0])
        assert moved <= CHAIN.excursion_bound_m(dq) + 1e-12


def _rushing_at_x_min() -> OnlineGenerator:
    """The generator of an arm whose flange (x 0.5315 m) rushes at the x-min face (0.48 m)
    of SMALL_BOX: J3 at -0.28 rad/s and still accelerating that way (the property test's
    counterexample, 200 ms in)."""
    gen = OnlineGenerator(JointLimits.from_settings(ARM), ARM.control_period_s)
    q = ARM.start_pose_rad + np.array([0.0, 0.0062, -0.0139, 0.0, 0.0169, 0.0])
    gen.reset(q, np.array([0, 0.0746, -0.2759, 0, 0.2285, 0]), np.array([0, -0.25, -2.97, 0, 0, 0]))
    return gen


def test_a_path_that_bulges_past_a_face_is_caught_though_both_ends_are_inside() -> None:
    gen = _rushing_at_x_min()
    q0 = gen.state()[0]
    start = CHAIN.positions(q0)[0]
    # The target behind the arm, 23 mm above the start pose: inside, and so is the arm now.
    target = ARM.start_pose_rad + np.array([0.0, -0.0521, 0.0535, 0.0, -0.0014, 0.0])
    assert SMALL_BOX.contains(start) and SMALL_BOX.contains(CHAIN.positions(target)[0])
    path = gen.preview(target)
    assert path_faces(CHAIN, path, SMALL_BOX, start) == ["x min"]
    assert CHAIN.positions(path.setpoints())[:, 0].min() < 0.4785  # 1.5 mm past the face
    # The quickest stop from there, though, stays inside (it ends 6 mm from the face, where
    # the linear stopping estimate said 7 mm past it): a hold can stop the arm at once.
    stop = gen.preview()
    assert path_faces(CHAIN, stop, SMALL_BOX, start) == []
    assert 0.485 < CHAIN.positions(stop.setpoints())[:, 0].min() < 0.487


def test_a_path_far_from_every_face_is_passed_without_sampling() -> None:
    gen = _rushing_at_x_min()
    q0 = gen.state()[0]
    path = gen.preview(q0)
    # The excursion bound leaves room on every face of a big box: the setpoints are never
    # computed (a path whose setpoints would fail proves it).
    big = Workspace((-0.95, -0.95, -0.3), (0.95, 0.95, 0.95), floor_z_m=-0.35)

    class Unsampled:
        def extent_rad(self) -> np.ndarray:
            return path.extent_rad()

        def setpoints(self) -> np.ndarray:
            raise AssertionError("sampled")

    assert path_faces(CHAIN, Unsampled(), big, CHAIN.positions(q0)[0]) == []  # type: ignore[arg-type]


def test_an_arm_outside_the_box_may_come_in_but_not_go_farther_out() -> None:
    gen = OnlineGenerator(JointLimits.from_settings(ARM), ARM.control_period_s)
    # At rest 2 cm below the floor (after a move order): a way up is allowed, a way down not.
    q_low = ARM.start_pose_rad
    start = MODEL.flange_pose(q_low).position_m
    box = Workspace((0.48, -0.06, 0.38), (0.59, 0.06, 0.51), floor_z_m=start[2] + 0.02)
    gen.reset(q_low, np.zeros(6), np.zeros(6))
    up = q_low + np.array([0.0, -0.02, 0.04, 0.0, -0.02, 0.0])
    down = q_low + np.array([0.0, 0.02, -0.04, 0.0, 0.02, 0.0])
    assert CHAIN.positions(up)[0][2] > start[2] > CHAIN.positions(down)[0][2]
    assert path_faces(CHAIN, gen.preview(up), box, start) == []
    assert path_faces(CHAIN, gen.preview(down), box, start) == ["z floor"]


# --- the stopping displacement's bound: the Jacobian only near a face ------------------------
ARM_MODEL = ArmModel(ARM)
LIMITS = JointLimits.from_settings(ARM)


@settings(max_examples=300, deadline=None)
@given(
    st.tuples(*[st.floats(-2.5, 2.5)] * 6),
    st.tuples(*[st.floats(-1.0, 1.0)] * 6),
    st.tuples(*[st.floats(-1.0, 1.0)] * 6),
    st.tuples(st.floats(-0.7, 0.7), st.floats(-0.7, 0.7), st.floats(-0.5, 1.1)),
)
def test_the_stopping_bound_never_changes_the_workspace_clamp(
    q: tuple[float, ...],
    v_fraction: tuple[float, ...],
    a_fraction: tuple[float, ...],
    position: tuple[float, float, float],
) -> None:
    v = np.array(v_fraction) * LIMITS.vmax
    a = np.array(a_fraction) * LIMITS.amax
    braking = braking_displacement(v, a, LIMITS.amax, LIMITS.jmax)
    jacobian, _ = ARM_MODEL.flange_jacobian_and_position(np.array(q))
    exact = stopping_displacement(jacobian, v, a, LIMITS.amax, LIMITS.jmax)
    bound = stopping_bound_m(braking, CHAIN)
    assert np.all(np.abs(exact) <= bound + 1e-12)
    target = Pose(np.array(position), np.eye(3))
    settings_ = TeleopSettings()
    box = Workspace(settings_.workspace_min_m, settings_.workspace_max_m, settings_.floor_z_m)
    offset, rotation = ARM_MODEL.tool_in_flange.translation, ARM_MODEL.tool_in_flange.rotation
    guard = settings_.workspace_guard_m
    calls = []

    def lazily() -> np.ndarray:
        calls.append(1)
        return exact

    expected = clamp_tool_target(target, offset, rotation, box, guard, exact)
    got = clamp_tool_target(target, offset, rotation, box, guard, lazily, bound)
    assert got[1] == expected[1]
    np.testing.assert_array_equal(got[0].position_m, expected[0].position_m)
    if not calls:  # cleared by the bound: nowhere near a face, by more than the guard
        assert not got[1]


_TELEOP = TeleopSettings()
TELEOP_BOX = Workspace(_TELEOP.workspace_min_m, _TELEOP.workspace_max_m, _TELEOP.floor_z_m)
MEDIUM_BOX = Workspace((0.40, -0.12, 0.30), (0.66, 0.12, 0.60), floor_z_m=0.32)


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(*[st.floats(-0.4, 0.4)] * 6),
    st.tuples(*[st.floats(-1.0, 1.0)] * 6),
    st.tuples(*[st.floats(-0.05, 0.05)] * 6),
    st.sampled_from([SMALL_BOX, MEDIUM_BOX, TELEOP_BOX]),
)
def test_a_path_cleared_from_its_end_crosses_no_face_from_its_start(
    offset: tuple[float, ...],
    v_fraction: tuple[float, ...],
    step: tuple[float, ...],
    box: Workspace,
) -> None:
    # A moving arm near the start pose heads for a target a little way off: when the bound
    # from the target's flange clears the path, the exact check from the start agrees.
    limits = JointLimits.from_settings(ARM)
    gen = OnlineGenerator(limits, ARM.control_period_s)
    q0 = ARM.start_pose_rad + np.array(offset) * 0.1
    gen.reset(q0, 0.3 * np.array(v_fraction) * limits.vmax, np.zeros(6))
    target = q0 + np.array(step)
    path = gen.preview(target)
    end_m = MODEL.flange_pose(target).position_m.tolist()
    if path_inside_near_end(CHAIN, path, box, end_m):
        assert path_faces(CHAIN, path, box, CHAIN.positions(q0)[0]) == []
        assert box.contains(CHAIN.positions(path.setpoints()))  # every setpoint, sampled


def test_the_flange_of_a_tool_target_is_the_forward_kinematics_flange() -> None:
    tooled = ArmModel(ArmSettings(tool_xyz_m=(0.1, 0.05, 0.15), tool_rpy_rad=(0.3, -0.2, 0.5)))
    q = ARM.start_pose_rad + 0.2
    flange, _ = flange_of_tool_target(
        tooled.fk(q), tooled.tool_in_flange.translation, tooled.tool_in_flange.rotation
    )
    np.testing.assert_allclose(flange, tooled.flange_pose(q).position_m, atol=1e-12)


def test_the_stopping_bound_covers_the_jacobians_rounding() -> None:
    # A pose where a computed Jacobian entry exceeds its joint's reach by an ulp (the review's
    # counterexample: J5's lever is the 0.085 m wrist, computed 0.08500000000000002), J5
    # alone braking, the target exactly the bound inside a face: the bound must not clear a
    # target the exact displacement clamps.
    q = np.array([-math.pi / 2, -math.pi, 0.0, -3 * math.pi / 2, 0.0, 0.0])
    jacobian, _ = ARM_MODEL.flange_jacobian_and_position(q)
    box = TELEOP_BOX
    lower, upper, _ = box._corners
    guard = _TELEOP.workspace_guard_m
    offset, rotation = ARM_MODEL.tool_in_flange.translation, ARM_MODEL.tool_in_flange.rotation
    for speed in np.linspace(0.01, 1.0, 100) * LIMITS.vmax[4]:
        for sign in (1.0, -1.0):
            v = np.zeros(6)
            v[4] = sign * speed
            braking = braking_displacement(v, np.zeros(6), LIMITS.amax, LIMITS.jmax)
            exact = stopping_displacement(jacobian, v, np.zeros(6), LIMITS.amax, LIMITS.jmax)
            bound = stopping_bound_m(braking, CHAIN)
            assert np.all(np.abs(exact) <= bound)
            x = lower[0] + guard + bound if exact[0] < 0 else upper[0] - guard - bound
            target = Pose(np.array([x, 0.1, 0.3]), np.eye(3))
            expected = clamp_tool_target(target, offset, rotation, box, guard, exact)
            got = clamp_tool_target(target, offset, rotation, box, guard, lambda e=exact: e, bound)
            assert got[1] == expected[1]
            assert got[0].position_m.tolist() == expected[0].position_m.tolist()
