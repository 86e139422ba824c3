"""Calibration and the ABS/relative mapping, CoefDem, orientation scale: pure functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import Pose
from rx90tui.arm.rotations import rotation_angle_between, rpy_to_matrix
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.teleop.mapping import (
    EngagementReference,
    Mapping,
    calibration_pose,
    hand_in_world,
    target_tool_pose,
)
from rx90tui.teleop.settings import Calibration

TOOL = Pose.from_xyz_rpy(0.5, 0.1, 0.3, math.pi, 0.2, 0.0)
CAL = Calibration(
    xyz_m=(1.0, 0.0, -0.2), rpy_rad=(0.0, 0.0, math.pi / 2)
)  # tracker turned 90° about z


def sample(
    x: float = 0.0,
    y: float = 0.0,
    z: float = 0.0,
    phi: float = 0.0,
    theta: float = 0.0,
    psi: float = 0.0,
) -> PoseSample:
    return PoseSample(0.0, x, y, z, phi, theta, psi)


@pytest.mark.parametrize("abs_pos", [True, False], ids=["absolute", "relative"])
def test_a_target_position_that_overflows_is_a_value_error_in_either_mapping(abs_pos) -> None:
    # a finite hand, a finite scale, and a product out of range: never a target at infinity
    ref = EngagementReference(hand_in_world(sample(), calibration_pose(CAL)), TOOL)
    m = Mapping(abs_pos=abs_pos, abs_ori=True, coef_dem=100.0)  # CoefDem's largest
    huge = sample(1e307, 1e307, 0.0)
    with (
        pytest.raises(ValueError, match="3 finite numbers"),
        np.errstate(over="ignore", invalid="ignore"),
    ):
        target_tool_pose(huge, calibration_pose(CAL), m, ref)
    sane = Mapping(abs_pos=abs_pos, abs_ori=True, coef_dem=1.0)
    target = target_tool_pose(sample(100.0, 100.0, 0.0), calibration_pose(CAL), sane, ref)
    assert np.all(np.isfinite(target.position_m))


def test_calibration_places_the_tracker_frame_in_world() -> None:
    hand = hand_in_world(sample(x=0.1), calibration_pose(CAL))
    # the tracker's x is World's y (turned 90° about z), origin at (1, 0, -0.2)
    np.testing.assert_allclose(hand.position_m, [1.0, 0.1, -0.2], atol=1e-12)


def test_relative_position_moves_by_coefdem_times_the_hand_displacement_in_world_axes() -> None:
    ref_sample = sample(0.2, 0.0, 0.0)
    ref = EngagementReference(hand_in_world(ref_sample, calibration_pose(CAL)), TOOL)
    m = Mapping(abs_pos=False, abs_ori=False, coef_dem=0.5)
    assert np.allclose(
        target_tool_pose(ref_sample, calibration_pose(CAL), m, ref).position_m, TOOL.position_m
    )
    moved = target_tool_pose(sample(0.3, 0.0, 0.0), calibration_pose(CAL), m, ref)
    # 10 cm along the tracker's x = World y, halved
    np.testing.assert_allclose(moved.position_m - TOOL.position_m, [0.0, 0.05, 0.0], atol=1e-12)
    np.testing.assert_allclose(moved.rotation, TOOL.rotation, atol=1e-12)


def test_absolute_position_scales_tracker_coordinates_then_calibrates() -> None:
    m = Mapping(abs_pos=True, abs_ori=True, coef_dem=2.0)
    target = target_tool_pose(sample(0.1, 0.0, 0.05, psi=0.3), calibration_pose(CAL), m, None)
    np.testing.assert_allclose(target.position_m, [1.0, 0.2, -0.1], atol=1e-12)
    np.testing.assert_allclose(target.rotation, rpy_to_matrix(0, 0, math.pi / 2 + 0.3), atol=1e-12)


def test_relative_orientation_applies_the_hand_rotation_in_world_axes() -> None:
    ref = EngagementReference(hand_in_world(sample(), calibration_pose(CAL)), TOOL)
    m = Mapping(abs_pos=False, abs_ori=False, coef_dem=1.0)
    target = target_tool_pose(sample(psi=0.4), calibration_pose(CAL), m, ref)
    np.testing.assert_allclose(
        target.rotation, rpy_to_matrix(0, 0, 0.4) @ TOOL.rotation, atol=1e-12
    )
    half = target_tool_pose(
        sample(psi=0.4),
        calibration_pose(CAL),
        Mapping(False, False, 1.0, orientation_scale=0.5),
        ref,
    )
    assert rotation_angle_between(TOOL.rotation, half.rotation) == pytest.approx(0.2)


def test_relative_mapping_without_a_reference_is_an_error() -> None:
    with pytest.raises(ValueError, match="reference"):
        target_tool_pose(sample(), calibration_pose(CAL), Mapping(False, True, 1.0), None)


angles = st.floats(-math.pi, math.pi)
metres = st.floats(-2.0, 2.0)


@settings(max_examples=200, deadline=None)
@given(
    xyz=st.tuples(metres, metres, metres),
    rpy=st.tuples(angles, angles, angles),
    cal_rpy=st.tuples(angles, angles, angles),
)
def test_the_hand_pose_is_the_calibration_times_the_sample(
    xyz: tuple[float, float, float],
    rpy: tuple[float, float, float],
    cal_rpy: tuple[float, float, float],
) -> None:
    # hand_in_world is written out in floats (every sample): the same pose as the matrices.
    tracker = calibration_pose(Calibration(xyz_m=(0.3, -0.1, 0.2), rpy_rad=cal_rpy))
    hand = hand_in_world(sample(*xyz, *rpy), tracker)
    np.testing.assert_allclose(
        hand.position_m, tracker.position_m + tracker.rotation @ np.array(xyz), atol=1e-12
    )
    np.testing.assert_allclose(hand.rotation, tracker.rotation @ rpy_to_matrix(*rpy), atol=1e-12)
    assert not hand.position_m.flags.writeable and not hand.rotation.flags.writeable


@pytest.mark.parametrize(
    "bad",
    [
        sample(x=math.nan),
        sample(psi=math.inf),
        sample(x=1.7e308, y=1.7e308),  # finite, but the position overflows
    ],
    ids=["nan", "infinite-angle", "overflow"],
)
def test_a_sample_that_gives_no_finite_pose_is_a_value_error(bad: PoseSample) -> None:
    tracker = calibration_pose(Calibration(xyz_m=(0.0, 0.0, 0.0), rpy_rad=(0.0, 0.0, 0.7)))
    with pytest.raises(ValueError):
        hand_in_world(bad, tracker)
