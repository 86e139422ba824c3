"""Registering a tracker to the robot: simulated pairs under a known transform plus noise are
recovered within the noise, by both methods; degenerate sets are refused with the reason."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.rotations import rotation_angle_between, rpy_to_matrix
from rx90tui.arm.settings import ArmSettings
from rx90tui.teleop.calibration import DegenerateSet, register_hand_eye, register_points

NOISE_M = 0.0005  # tracker position noise (0.5 mm)
NOISE_RAD = math.radians(0.1)  # tracker orientation noise
MODEL = ArmModel(ArmSettings())
SPREAD_DEG = [
    [0, -60, 135, 0, 60, 0],
    [30, -50, 120, 20, 50, -30],
    [-35, -70, 140, -25, 70, 40],
    [15, -30, 100, 40, 30, 10],
    [-20, -80, 150, -40, 80, -50],
    [40, -65, 110, 10, 45, 60],
    [-10, -45, 125, 60, 65, -20],
    [25, -75, 145, -60, 55, 30],
]


def pairs(
    rng: np.random.Generator, tracker_in_world: Pose, sensor_in_flange: Pose, joints_deg
) -> tuple[list[Pose], list[Pose]]:
    """(flange_in_world, sensor_in_tracker) at each pose, the tracker's reading noisy."""
    flanges, sensors = [], []
    x_inv_r = tracker_in_world.rotation.T
    for q in joints_deg:
        a = MODEL.flange_pose(np.radians(q))
        sensor_world_r = a.rotation @ sensor_in_flange.rotation
        sensor_world_p = a.position_m + a.rotation @ sensor_in_flange.position_m
        b_r = x_inv_r @ sensor_world_r
        b_p = x_inv_r @ (sensor_world_p - tracker_in_world.position_m)
        turn = rng.normal(0, NOISE_RAD, 3)
        b_r = b_r @ rpy_to_matrix(*turn)
        flanges.append(a)
        sensors.append(Pose(b_p + rng.normal(0, NOISE_M, 3), b_r))
    return flanges, sensors


def random_pose(rng: np.random.Generator, reach_m: float) -> Pose:
    return Pose(
        rng.uniform(-reach_m, reach_m, 3), rpy_to_matrix(*rng.uniform(-math.pi, math.pi, 3))
    )


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_both_methods_recover_a_known_transform_within_noise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth = random_pose(rng, 2.0)
    offset = random_pose(rng, 0.1)
    flanges, sensors = pairs(rng, truth, offset, SPREAD_DEG)
    for reg in (register_points(flanges, sensors, offset), register_hand_eye(flanges, sensors)):
        x = reg.tracker_in_world
        assert rotation_angle_between(x.rotation, truth.rotation) < 0.01
        # what matters to the operator: a point of the working volume, seen by the tracker,
        # lands where it is in World (the origin itself may be metres away, its error
        # amplified by the lever arm)
        for point in rng.uniform(-0.6, 0.6, (20, 3)):
            seen = truth.rotation.T @ (point - truth.position_m)
            assert np.linalg.norm(x.position_m + x.rotation @ seen - point) < 0.004
        assert reg.rms_position_m < 4 * NOISE_M
        assert len(reg.residuals) == len(SPREAD_DEG)
    he = register_hand_eye(flanges, sensors)
    assert np.linalg.norm(he.sensor_in_flange.position_m - offset.position_m) < 0.005
    assert he.rms_rotation_rad is not None and he.rms_rotation_rad < 4 * NOISE_RAD


def test_without_noise_the_transform_is_exact() -> None:
    rng = np.random.default_rng(1)
    truth = random_pose(rng, 1.0)
    offset = random_pose(rng, 0.1)
    flanges, _ = pairs(rng, truth, offset, SPREAD_DEG)
    exact = []  # the readings without noise
    for a in flanges:
        r = truth.rotation.T @ a.rotation @ offset.rotation
        p = truth.rotation.T @ (a.position_m + a.rotation @ offset.position_m - truth.position_m)
        exact.append(Pose(p, r))
    reg = register_hand_eye(flanges, exact)
    np.testing.assert_allclose(reg.tracker_in_world.position_m, truth.position_m, atol=1e-8)
    np.testing.assert_allclose(reg.tracker_in_world.rotation, truth.rotation, atol=1e-8)
    np.testing.assert_allclose(reg.sensor_in_flange.position_m, offset.position_m, atol=1e-8)


def test_a_degenerate_set_is_refused_with_the_reason() -> None:
    rng = np.random.default_rng(3)
    truth, offset = random_pose(rng, 1.0), Pose(np.zeros(3), np.eye(3))
    with pytest.raises(DegenerateSet, match="at least 4"):
        register_points(*pairs(rng, truth, offset, SPREAD_DEG[:3]), offset)
    # only joint 1 turns: the flange stays on a horizontal circle -> coplanar positions
    flat = [[a, -60, 135, 0, 60, 0] for a in (-40, -20, 0, 20, 40)]
    with pytest.raises(DegenerateSet, match="coplanar"):
        register_points(*pairs(rng, truth, offset, flat), offset)
    # only joint 2 turns, a little: nearly collinear
    line = [[0, b, 135, 0, 60, 0] for b in (-62, -61, -60, -59, -58)]
    with pytest.raises(DegenerateSet, match="collinear|spread"):
        register_points(*pairs(rng, truth, offset, line), offset)
    # poses bunched together
    close = [[q + 0.2 * i for q in SPREAD_DEG[0]] for i in range(6)]
    with pytest.raises(DegenerateSet, match="spread only"):
        register_hand_eye(*pairs(rng, truth, offset, close))
    # positions spread in 3D but the tool only ever turns about z: fine for the point
    # registration, not for the hand-eye problem (the rotation about z is undetermined)
    flanges = [
        Pose(rng.uniform(-0.5, 0.5, 3), rpy_to_matrix(0.0, 0.0, yaw))
        for yaw in np.linspace(-1.0, 1.0, 6)
    ]
    sensors = [Pose(a.position_m, a.rotation) for a in flanges]
    register_points(flanges, sensors, offset)
    with pytest.raises(DegenerateSet, match="single axis"):
        register_hand_eye(flanges, sensors)
