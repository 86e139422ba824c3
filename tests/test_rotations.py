"""Rotations: RPY (trackers, SPEC §3 P1) and V+ Z-Y-Z y/p/r, round trips incl. gimbal poses."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.rotations import (
    is_rotation,
    matrix_to_rpy,
    matrix_to_zyz,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle_between,
    rpy_to_matrix,
    scale_rotation,
    zyz_to_matrix,
)

angle = st.floats(-math.pi, math.pi, allow_nan=False)
gimbal_pitch = st.sampled_from([math.pi / 2, -math.pi / 2])


def test_rpy_is_roll_then_pitch_then_yaw_in_the_fixed_frame() -> None:
    phi, theta, psi = 0.3, -0.4, 1.2
    expected = rot_z(psi) @ rot_y(theta) @ rot_x(phi)
    np.testing.assert_allclose(rpy_to_matrix(phi, theta, psi), expected, atol=1e-15)


def test_zyz_is_intrinsic_z_y_z() -> None:
    y, p, r = 0.7, 1.1, -2.0
    np.testing.assert_allclose(zyz_to_matrix(y, p, r), rot_z(y) @ rot_y(p) @ rot_z(r), atol=1e-15)


def test_pure_yaw_of_a_tracker_turns_x_towards_y() -> None:
    R = rpy_to_matrix(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)


@settings(max_examples=500, deadline=None)
@given(angle, st.floats(-math.pi / 2, math.pi / 2), angle)
def test_rpy_round_trip(phi: float, theta: float, psi: float) -> None:
    R = rpy_to_matrix(phi, theta, psi)
    back = rpy_to_matrix(*matrix_to_rpy(R))
    assert rotation_angle_between(R, back) < 1e-12


@settings(max_examples=200, deadline=None)
@given(angle, gimbal_pitch, angle)
def test_rpy_round_trip_at_the_gimbal(phi: float, theta: float, psi: float) -> None:
    R = rpy_to_matrix(phi, theta, psi)
    phi2, theta2, psi2 = matrix_to_rpy(R)
    assert phi2 == 0.0  # the documented choice: the whole rotation in psi
    assert theta2 == pytest.approx(theta, abs=1e-12)
    assert rotation_angle_between(R, rpy_to_matrix(phi2, theta2, psi2)) < 1e-12


@settings(max_examples=200, deadline=None)
@given(angle, gimbal_pitch, angle, st.floats(-1e-7, 1e-7))
def test_rpy_round_trip_next_to_the_gimbal(
    phi: float, theta: float, psi: float, nudge: float
) -> None:
    R = rpy_to_matrix(phi, theta + nudge, psi)
    assert rotation_angle_between(R, rpy_to_matrix(*matrix_to_rpy(R))) < 1e-12


@settings(max_examples=500, deadline=None)
@given(angle, st.floats(0.0, math.pi), angle)
def test_zyz_round_trip(y: float, p: float, r: float) -> None:
    R = zyz_to_matrix(y, p, r)
    y2, p2, r2 = matrix_to_zyz(R)
    assert 0.0 <= p2 <= math.pi
    assert rotation_angle_between(R, zyz_to_matrix(y2, p2, r2)) < 1e-12


@settings(max_examples=200, deadline=None)
@given(angle, st.sampled_from([0.0, math.pi]), angle, st.floats(0.0, 1e-7))
def test_zyz_round_trip_at_and_next_to_the_gimbal(
    y: float, p: float, r: float, nudge: float
) -> None:
    pitch = p + nudge if p == 0.0 else p - nudge
    R = zyz_to_matrix(y, pitch, r)
    assert rotation_angle_between(R, zyz_to_matrix(*matrix_to_zyz(R))) < 1e-12


def test_zyz_gimbal_puts_everything_in_r() -> None:
    y, p, r = matrix_to_zyz(rot_z(0.5))
    assert (y, p) == (0.0, 0.0)
    assert r == pytest.approx(0.5, abs=1e-15)


def test_rotation_angle_between_is_accurate_for_tiny_and_large_angles() -> None:
    assert rotation_angle_between(np.eye(3), rot_x(1e-10)) == pytest.approx(1e-10, rel=1e-6)
    assert rotation_angle_between(rot_y(0.2), rot_y(0.2 + 2.5)) == pytest.approx(2.5, abs=1e-12)
    assert rotation_angle_between(np.eye(3), rot_z(math.pi)) == pytest.approx(math.pi, abs=1e-12)


def test_is_rotation_rejects_non_rotations() -> None:
    assert is_rotation(rot_x(0.3) @ rot_z(1.0))
    assert not is_rotation(np.diag([1.0, 1.0, -1.0]))  # a reflection
    assert not is_rotation(2.0 * np.eye(3))
    assert not is_rotation(np.full((3, 3), np.nan))
    assert not is_rotation(np.eye(4))


@settings(max_examples=200, deadline=None)
@given(angle, st.floats(0.0, 1e-11), angle)
def test_zyz_round_trip_in_the_snapping_band(y: float, p: float, r: float) -> None:
    """Pitches of the order of the gimbal threshold: snapping y to 0 stays within 1e-12 rad."""
    R = zyz_to_matrix(y, p, r)
    assert rotation_angle_between(R, zyz_to_matrix(*matrix_to_zyz(R))) < 1e-12


@settings(max_examples=200, deadline=None)
@given(angle, st.floats(0.0, 1e-11), angle, st.sampled_from([1.0, -1.0]))
def test_rpy_round_trip_in_the_snapping_band(
    phi: float, gap: float, psi: float, side: float
) -> None:
    """Pitches within the gimbal threshold of ±90°: snapping phi to 0 stays within 1e-12 rad."""
    R = rpy_to_matrix(phi, side * (math.pi / 2 - gap), psi)
    assert rotation_angle_between(R, rpy_to_matrix(*matrix_to_rpy(R))) < 1e-12


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3), st.floats(0.0, 2.0))
def test_scale_rotation_scales_the_angle_about_the_same_axis(
    vector: list[float], scale: float
) -> None:
    r = pin.exp3(np.array(vector))
    angle = rotation_angle_between(np.eye(3), r)
    scaled = scale_rotation(r, scale)
    assert is_rotation(scaled)
    assert rotation_angle_between(np.eye(3), scaled) == pytest.approx(
        2 * math.pi - scale * angle if scale * angle > math.pi else scale * angle,
        abs=1e-7,
    )
    # the same axis: scaled and r commute
    np.testing.assert_allclose(scaled @ r, r @ scaled, atol=1e-9)


def test_scaling_a_half_turn_keeps_its_axis() -> None:
    half = pin.exp3(np.array([0.0, math.pi, 0.0]))
    quarter = scale_rotation(half, 0.5)
    np.testing.assert_allclose(np.abs(pin.log3(quarter)), [0.0, math.pi / 2, 0.0], atol=1e-6)
    np.testing.assert_array_equal(scale_rotation(half, 1.0), half)
