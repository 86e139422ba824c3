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

import math
from dataclasses import dataclass
from functools import cached_property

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

    @cached_property
    def hand_to_tool_rotation(self) -> np.ndarray:
        """R_hand_refᵀ · R_tool_ref: a relative orientation (unscaled) is R_hand times it,
        one product a sample instead of two."""
        product = self.hand_in_world.rotation.T @ self.tool_in_world.rotation
        product.setflags(write=False)
        return product


def calibration_pose(calibration: Calibration) -> Pose:
    """The tracker frame in World, from a site's calibration (m, rad RPY)."""
    return Pose(np.asarray(calibration.xyz_m, dtype=float), rpy_to_matrix(*calibration.rpy_rad))


def hand_in_world(sample: PoseSample, tracker_in_world: Pose) -> Pose:
    """The sample's pose in World: ``tracker_in_world · hand_in_tracker`` (no scaling)."""
    # Every sample, in plain floats: the numpy products of 3-vectors and 3x3 matrices and
    # the checking constructor cost several times the arithmetic (rpy_to_matrix's formula).
    values = (sample.x, sample.y, sample.z, sample.phi, sample.theta, sample.psi)
    # (one sum says all six are finite; only when it does not, look at each: huge ones may
    # add up to an infinity)
    if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):
        raise ValueError(f"a hand pose needs finite values, got {values!r}")
    x, y, z, phi, theta, psi = values
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    h00, h01, h02 = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    h10, h11, h12 = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    h20, h21, h22 = -st, ct * sf, ct * cf
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = tracker_in_world.rotation.tolist()
    tx, ty, tz = tracker_in_world.position_m.tolist()
    position = (
        tx + r00 * x + r01 * y + r02 * z,
        ty + r10 * x + r11 * y + r12 * z,
        tz + r20 * x + r21 * y + r22 * z,
    )
    if not math.isfinite(sum(position)):  # finite inputs, huge: overflowed
        raise ValueError(f"position must be 3 finite numbers (m), got {position!r}")
    rotation = [
        [r00 * h00 + r01 * h10 + r02 * h20, r00 * h01 + r01 * h11 + r02 * h21,
         r00 * h02 + r01 * h12 + r02 * h22],
        [r10 * h00 + r11 * h10 + r12 * h20, r10 * h01 + r11 * h11 + r12 * h21,
         r10 * h02 + r11 * h12 + r12 * h22],
        [r20 * h00 + r21 * h10 + r22 * h20, r20 * h01 + r21 * h11 + r22 * h21,
         r20 * h02 + r21 * h12 + r22 * h22],
    ]  # fmt: skip
    # A finite position, and a product of two rotations (a validated one and one made of
    # finite angles): a valid pose, without the checks.
    return Pose._trusted(np.array(position), np.array(rotation))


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
    coef = mapping.coef_dem
    if mapping.abs_pos:
        local = np.array([sample.x, sample.y, sample.z]) * coef
        position = tracker_in_world.position_m + tracker_in_world.rotation @ local
        px, py, pz = position.tolist()
    else:
        assert reference is not None
        # Every sample: three floats rather than numpy's per-call cost on 3-vectors.
        hx, hy, hz = hand.position_m.tolist()
        rx, ry, rz = reference.hand_in_world.position_m.tolist()
        tx, ty, tz = reference.tool_in_world.position_m.tolist()
        px, py, pz = tx + coef * (hx - rx), ty + coef * (hy - ry), tz + coef * (hz - rz)
        position = np.array([px, py, pz])
    if not math.isfinite(px + py + pz):  # (as numpy's sum of three: an overflow counts too)
        raise ValueError(f"position must be 3 finite numbers (m), got {position!r}")
    if mapping.abs_ori:
        rotation = hand.rotation
    else:
        assert reference is not None
        if mapping.orientation_scale == 1.0:
            rotation = hand.rotation @ reference.hand_to_tool_rotation
        else:
            turned = hand.rotation @ reference.hand_in_world.rotation.T
            turned = scale_rotation(turned, mapping.orientation_scale)
            rotation = turned @ reference.tool_in_world.rotation
    # Products of validated rotations (or the hand's own, read-only: shared) and a finite
    # position: a valid pose, without the checks.
    return Pose._trusted(position, rotation)


__all__ = [
    "EngagementReference",
    "Mapping",
    "calibration_pose",
    "hand_in_world",
    "target_tool_pose",
]
