"""From a tracker sample to a target tool pose: calibration, then absolute or relative mapping.

Pure functions, no state. Frames:

- *tracker frame*: the fixed frame of a master site, in which P1 samples are expressed;
- *World*: the robot's base frame (V+ World, origin at the shoulder, SPEC §6);
- *hand*: the pose the tracker measures (the operator's hand, or the 3D mouse's puck).

``hand_in_world = tracker_in_world · hand_in_tracker`` is the site calibration (the original's
``rx90RTLtoSNA``), a fixed transform per site from configuration.

Mapping (``ABS_POS``, ``ABS_ORI``, ``CoefDem``, SPEC §2.1):

- relative position (``ABS_POS`` = 0): the tool moves by ``CoefDem`` times the hand's
  displacement since engagement, ``p = p_tool_ref + CoefDem · (p_hand − p_hand_ref)``
  (displacements in World axes);
- absolute position (``ABS_POS`` = 1): **Decision** — ``CoefDem`` scales the hand's
  coordinates in the tracker frame (about the tracker's origin) before calibration,
  ``p = t_cal + R_cal · (CoefDem · p_hand_in_tracker)``: a scaled master workspace placed in
  World by the calibration, so that ``CoefDem`` means the same thing in both modes (the tool
  moves ``CoefDem`` times as far as the hand);
- relative orientation (``ABS_ORI`` = 0): the hand's rotation since engagement, in World axes,
  scaled by ``orientation_scale`` (about its own axis), is applied to the tool's reference
  orientation: ``R = scale(R_hand · R_hand_refᵀ) · R_tool_ref``;
- absolute orientation (``ABS_ORI`` = 1): the tool takes the hand's orientation in World.
  (``orientation_scale`` has no meaning for an absolute orientation, so it is not applied.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rx90tui.arm.model import Pose
from rx90tui.arm.rotations import rpy_to_matrix, scale_rotation
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.teleop.settings import Calibration


@dataclass(frozen=True)
class Mapping:
    """The four mapping parameters in force (copied from ``IHM_Param`` at engagement)."""

    abs_pos: bool
    abs_ori: bool
    coef_dem: float
    orientation_scale: float = 1.0


@dataclass(frozen=True)
class EngagementReference:
    """What engagement (``BEGIN=1``) pairs: the hand's pose and the tool's, both in World."""

    hand_in_world: Pose
    tool_in_world: Pose


def calibration_pose(calibration: Calibration) -> Pose:
    """The tracker frame in World, from a site's calibration (m, rad RPY)."""
    return Pose(np.asarray(calibration.xyz_m, dtype=float), rpy_to_matrix(*calibration.rpy_rad))


def hand_in_world(sample: PoseSample, tracker_in_world: Pose) -> Pose:
    """The sample's pose in World: ``tracker_in_world · hand_in_tracker`` (no scaling)."""
    rotation = tracker_in_world.rotation
    local = np.array([sample.x, sample.y, sample.z])
    hand_rotation = rpy_to_matrix(sample.phi, sample.theta, sample.psi)
    return Pose(tracker_in_world.position_m + rotation @ local, rotation @ hand_rotation)


def target_tool_pose(
    sample: PoseSample,
    tracker_in_world: Pose,
    mapping: Mapping,
    reference: EngagementReference | None,
    hand: Pose | None = None,
) -> Pose:
    """The target tool pose in World for ``sample`` (see the module docstring).

    ``tracker_in_world`` is the site's calibration (:func:`calibration_pose`); ``hand`` the
    sample's :func:`hand_in_world`, when the caller has it already. ``reference`` is required
    when position or orientation is relative (ValueError otherwise).
    """
    if not (mapping.abs_pos and mapping.abs_ori) and reference is None:
        raise ValueError("relative mapping needs an engagement reference")
    if hand is None:
        hand = hand_in_world(sample, tracker_in_world)
    if mapping.abs_pos:
        local = np.array([sample.x, sample.y, sample.z]) * mapping.coef_dem
        position = tracker_in_world.position_m + tracker_in_world.rotation @ local
    else:
        assert reference is not None
        displacement = hand.position_m - reference.hand_in_world.position_m
        position = reference.tool_in_world.position_m + mapping.coef_dem * displacement
    if mapping.abs_ori:
        rotation = hand.rotation
    else:
        assert reference is not None
        turned = hand.rotation @ reference.hand_in_world.rotation.T
        turned = scale_rotation(turned, mapping.orientation_scale)
        rotation = turned @ reference.tool_in_world.rotation
    return Pose(position, rotation)


__all__ = [
    "EngagementReference",
    "Mapping",
    "calibration_pose",
    "hand_in_world",
    "target_tool_pose",
]
