"""Inverse kinematics of the RX90: closed form (all solutions), nearest choice, and DLS.

The RX90 has a spherical wrist and no shoulder or elbow offset (OPW parameters a1 = a2 = b = 0,
c2 = c3 = 0.45 m, c4 = 0.085 m; c1 = 0 since World is at the shoulder), so a tool pose has up
to 8 joint solutions, named after the Stäubli controller's configuration words:

- shoulder ``righty`` / ``lefty``: the wrist centre in front of the J1 axis (J1 points at it)
  or behind it (J1 turned half a turn, the arm reaching back over the shoulder);
- elbow ``up`` / ``down``: the elbow above or below the line from the shoulder to the wrist
  centre;
- wrist ``noflip`` / ``flip``: model J5 ≥ 0 or < 0 (J4 and J6 half a turn apart).

These are this project's geometric definitions (docs/arm.md). Joints whose range spans more
than a turn (J4, J6: ±270°) add ±360° variants. All joints are in rad, user convention; all
targets are tool poses in World.

At an exact singularity a joint is free: with J5 = 0 only J4 + J6 is fixed, so J4 keeps its
value in the reference joints; with the wrist centre on the J1 axis, J1 keeps its value.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from rx90tui.arm.model import ArmModel, Pose, joint_variants
from rx90tui.arm.rotations import rot_x, rot_z
from rx90tui.arm.settings import N_JOINTS

# Below this (m, or sin of an angle) a singularity is exact: the free joint is then taken
# from the reference instead of computed from rounding noise.
_EXACT_SINGULAR = 1e-12
# How far beyond full stretch (in cos of the elbow angle) rounding may push a reachable target.
_REACH_ROUNDING = 1e-10
_TWO_PI = 2.0 * math.pi
# A joint this close (rad) beyond a bound, from rounding, is taken as on it (clamped onto it).
# Near a wrist singularity rounding in J4 and J6 grows as 1/sin(J5): 1e-10 rad keeps a
# solution on a bound down to |J5| ~ 1e-6 rad, and clamping it moves the tool < 1e-9 m.
_BOUND_ROUNDING = 1e-10
# Well beyond _BOUND_ROUNDING's reach (and the last bits of the arithmetic near it): an
# angle this far (rad) outside a range is not taken onto a bound.
_TURN_MARGIN = 1e-9
# ‖Ra − Rb‖_F between two rotations half a turn apart
_CHORD_AT_HALF_TURN = 2.0 * math.sqrt(2.0)

_UNIT_WEIGHTS = (1.0,) * N_JOINTS
_FLOAT64 = np.dtype(np.float64)
_JOINTS_SHAPE = (N_JOINTS,)

SHOULDERS = ("righty", "lefty")
ELBOWS = ("up", "down")
WRISTS = ("noflip", "flip")
_CONFIG_CHOICES = {"shoulder": SHOULDERS, "elbow": ELBOWS, "wrist": WRISTS}


class IKError(Exception):
    """No joint solution for a target; `reason` says why, for the operator."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


class Unreachable(IKError):
    """The target is beyond the arm's reach (or an iterative solve did not converge)."""


class OutOfRange(IKError):
    """The target is reachable, but no solution (in the requested configuration) lies
    within the joint ranges."""


class NearSingular(IKError):
    """The chosen solution is at or near a singularity (wrist, elbow stretched, shoulder)."""


@dataclass(frozen=True)
class IKSolution:
    """One joint solution: q_rad (6,) in rad, user convention, and its configuration names."""

    q_rad: np.ndarray
    shoulder: str
    elbow: str
    wrist: str

    @property
    def config(self) -> dict[str, str]:
        """{"shoulder": ..., "elbow": ..., "wrist": ...}"""
        return {"shoulder": self.shoulder, "elbow": self.elbow, "wrist": self.wrist}

    @property
    def label(self) -> str:
        """e.g. "righty/up/noflip"."""
        return f"{self.shoulder}/{self.elbow}/{self.wrist}"


class _Candidate(NamedTuple):
    """One solution as plain floats; NamedTuple because dozens are made per solve."""

    q_user: list[float]
    shoulder: str
    elbow: str
    wrist: str


# One joint for the closed form: (sign, offset rad, min rad, max rad, turns), user convention.
# turns = 0 if the range lies inside (−π, π): an angle wrapped to (−π, π] is its only
# variant that can be in range; 1 if it spans under one turn otherwise (an angle in range
# has no other variant in range); 2 under two turns (at most angle ± 2π besides); else 3.
_Joint = tuple[float, float, float, float, int]


#: A joint's nearest fit: (model angle, current user angle, weight) -> (value, term) or None
_Fitter = Callable[[float, float, float], "tuple[float, float] | None"]


class _Geometry(NamedTuple):
    """Per-model constants of the closed form (model angles, metres)."""

    upper_arm_m: float
    forearm_m: float
    # wrist centre = p_tool − R_tool · wrist_in_tool
    wrist_in_tool: tuple[float, float, float]
    # R_tool · to_wrist_frame = flange rotation · (Rx(−90°) · Rz(180°))ᵀ, the matrix whose
    # rotation by R_03ᵀ leaves Ry(q4) · Rz(q5) · Ry(q6)
    to_wrist_frame: np.ndarray
    joints: tuple[_Joint, ...]
    # the same matrix row-major as floats, for the scalar code
    to_wrist_flat: tuple[float, ...]
    # True once _fk_errors agrees with Pinocchio's FK on this model (checked when the
    # geometry is built); otherwise verification goes through Pinocchio
    hand_fk: bool
    fitters: tuple[_Fitter, ...]  # per joint, _fitter's
    to_model: tuple[float, ...]  # (sign, offset) of J1, ..., J6, flat: model = sign · user + offset
    # Everything _closed_form_nearest reads, flat, so that one unpacking binds it (see
    # _nearest_constants).
    nearest: tuple[float | bool, ...]
    # What _fk_errors reads: the upper arm, the forearm (m), and to_wrist_frameᵀ ·
    # wrist_in_tool, the tool point from the wrist centre in the frame of
    # R_03 · Ry(q4) Rz(q5) Ry(q6) (what _fk_errors composes).
    fk: tuple[float, float, float, float, float]


def _geometry(model: ArmModel) -> _Geometry:
    geometry = model.ik_geometry
    if geometry is None:
        tool = model.tool_in_flange
        tool_rot_t = tool.rotation.T
        # flange = tool_target · tool⁻¹: R_f = R Rtᵀ, wrist centre = p − R Rtᵀ (t + c4 e_z)
        wrist = tool_rot_t @ (tool.translation + np.array([0.0, 0.0, model.wrist_to_flange_m]))
        # R_36 = Ry(q4) Rz(q5) Ry(q6) · Rx(−90°) Rz(180°), from DH rows 4–6 (α = −90°, +90°,
        # −90°; J6 offset 180°)
        wrist_const = rot_x(-math.pi / 2) @ rot_z(math.pi)
        joints = tuple(
            (sign, offset, lo, hi, _turns(lo, hi))
            for sign, offset, lo, hi in model.joint_conventions
        )
        to_wrist = tool_rot_t @ wrist_const.T
        geometry = _Geometry(
            model.upper_arm_m,
            model.forearm_m,
            tuple(wrist.tolist()),
            to_wrist,
            joints,
            tuple(to_wrist.ravel().tolist()),
            False,
            tuple(_fitter(joint) for joint in joints),
            tuple(v for sign, offset, _, _, _ in joints for v in (sign, offset)),
            _nearest_constants(model, wrist, to_wrist, joints),
            (model.upper_arm_m, model.forearm_m, *(to_wrist.T @ wrist).tolist()),
        )
        geometry = geometry._replace(hand_fk=_hand_fk_agrees(model, geometry))
        model.ik_geometry = geometry
    return geometry  # type: ignore[return-value]


# Configurations (model angles, rad) on which the hand-written FK is compared with
# Pinocchio's when a model's geometry is built: generic ones, none singular.
_FK_PROBES = (
    (0.3, -0.7, 1.1, 0.4, 0.9, -1.3),
    (-2.1, 0.5, -0.4, -2.6, -0.6, 2.9),
    (1.4, 1.9, 0.2, 1.0, 1.7, 0.1),
)


def _hand_fk_agrees(model: ArmModel, geo: _Geometry) -> bool:
    """Whether _fk_errors measures the same pose errors as Pinocchio on this model: it
    assumes the chain the closed form assumes (a URDF of another arm would not fit it)."""
    for q_model in _FK_PROBES:
        target = Pose.from_se3(model.tool_placement_model(np.array(q_model)))
        m = _times_wrist_frame(target.rotation.ravel().tolist(), geo.to_wrist_flat)
        position = target.position_m.tolist()
        position_error, rotation_error = _fk_errors(geo, list(q_model), m, position)
        if position_error > 1e-12 or rotation_error > 1e-9:
            return False
    return True


def _turns(lo_rad: float, hi_rad: float) -> int:
    """The `turns` code of a joint range (see _Joint)."""
    if -math.pi + _BOUND_ROUNDING < lo_rad and hi_rad < math.pi - _BOUND_ROUNDING:
        return 0
    span = hi_rad - lo_rad
    return 1 if span < _TWO_PI else 2 if span < 2.0 * _TWO_PI else 3


def _wrap_pi(angle: float) -> float:
    """Angle in (−π, π]."""
    wrapped = math.remainder(angle, _TWO_PI)
    return math.pi if wrapped == -math.pi else wrapped


class _Arm(NamedTuple):
    """What the closed form reads off a target before it branches (model angles, metres)."""

    # Per shoulder: (q1, signed reach of the wrist centre along J1's direction (m), the
    # direction of the wrist centre from the vertical in the arm's plane, name).
    shoulders: tuple[tuple[float, float, float, str], ...]
    # Per elbow: (q3, the angle at the shoulder between the upper arm and the line to the
    # wrist centre, so that q2 = direction − that); two elbows, one at full stretch or fold.
    elbows: tuple[tuple[float, float], ...]
    m: list[float]  # R_tool · to_wrist_frame, row-major (9)
    position: list[float]  # the tool point (m), World


def _arm(geo: _Geometry, target: Pose, q1_free: float) -> _Arm:
    """The branch-independent part of the closed form; `q1_free` (model angle, rad) is J1
    when the wrist centre is exactly on the J1 axis. Unreachable if out of reach."""
    rotation = target.rotation.ravel().tolist()
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = rotation
    px, py, pz = target.position_m.tolist()
    gx, gy, gz = geo.wrist_in_tool
    wx = px - (r00 * gx + r01 * gy + r02 * gz)
    wy = py - (r10 * gx + r11 * gy + r12 * gz)
    wz = pz - (r20 * gx + r21 * gy + r22 * gz)
    upper, fore = geo.upper_arm_m, geo.forearm_m
    rho = math.hypot(wx, wy)
    dist2 = rho * rho + wz * wz
    cos_elbow = (dist2 - upper * upper - fore * fore) / (2.0 * upper * fore)
    if not -1.0 - _REACH_ROUNDING <= cos_elbow <= 1.0 + _REACH_ROUNDING:
        raise _out_of_reach(cos_elbow, dist2, upper, fore)
    cos_elbow = min(1.0, max(-1.0, cos_elbow))
    sin_elbow = math.sqrt(1.0 - cos_elbow * cos_elbow)
    # in [−π, π], as q1_back's wrap below needs
    q1_front = _wrap_pi(q1_free) if rho < _EXACT_SINGULAR else math.atan2(wy, wx)
    # The elbow's two solutions are mirror images: q3 and the angle at the shoulder change
    # sign together (atan2 is odd in its first argument), and so does the direction of the
    # wrist centre between the shoulders.
    q3 = math.atan2(sin_elbow, cos_elbow)
    at_shoulder = math.atan2(fore * sin_elbow, upper + fore * cos_elbow)
    direction = math.atan2(rho, wz)
    q1_back = q1_front + math.pi if q1_front <= 0.0 else q1_front - math.pi  # in (−π, π]
    return _Arm(
        ((q1_front, rho, direction, "righty"), (q1_back, -rho, -direction, "lefty")),
        ((q3, at_shoulder), (-q3, -at_shoulder)) if sin_elbow > 0.0 else ((q3, at_shoulder),),
        _times_wrist_frame(rotation, geo.to_wrist_flat),
        [px, py, pz],
    )


def _out_of_reach(cos_elbow: float, dist2: float, upper: float, fore: float) -> Unreachable:
    """Why the wrist centre (`dist2` m² from the shoulder) is out of the arm's reach."""
    if cos_elbow > 1.0:
        return Unreachable(
            f"out of reach: the wrist centre is {math.sqrt(dist2):.4f} m from the shoulder, "
            f"the arm reaches {upper + fore:.4f} m"
        )
    return Unreachable(
        f"too close: the wrist centre is {math.sqrt(dist2):.4f} m from the shoulder, "
        f"the arm folds to {abs(upper - fore):.4f} m at least"
    )


def _times_wrist_frame(r: list[float], t: tuple[float, ...]) -> list[float]:
    """R · to_wrist_frame, row-major (9), R row-major too: 27 products in floats cost less
    than a numpy product of 3x3 matrices and its conversion back."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = r
    t00, t01, t02, t10, t11, t12, t20, t21, t22 = t
    return [
        r00 * t00 + r01 * t10 + r02 * t20, r00 * t01 + r01 * t11 + r02 * t21,
        r00 * t02 + r01 * t12 + r02 * t22,
        r10 * t00 + r11 * t10 + r12 * t20, r10 * t01 + r11 * t11 + r12 * t21,
        r10 * t02 + r11 * t12 + r12 * t22,
        r20 * t00 + r21 * t10 + r22 * t20, r20 * t01 + r21 * t11 + r22 * t21,
        r20 * t02 + r21 * t12 + r22 * t22,
    ]  # fmt: skip


def _elbow_name(q3: float, reach_r_m: float) -> str:
    """ "up" when the elbow is above the line from the shoulder to the wrist centre."""
    return "up" if (q3 >= 0.0) == (reach_r_m >= 0.0) else "down"


def _shoulder_rows(m: list[float], q1: float) -> tuple[float, float, float, float, float, float]:
    """Rows 0 and 1 of Rz(q1)ᵀ · m, flat: what the wrist needs of J1 (q1 model angle, rad)."""
    m00, m01, m02, m10, m11, m12 = m[:6]
    c1, s1 = math.cos(q1), math.sin(q1)
    return (
        c1 * m00 + s1 * m10,
        c1 * m01 + s1 * m11,
        c1 * m02 + s1 * m12,
        c1 * m10 - s1 * m00,
        c1 * m11 - s1 * m01,
        c1 * m12 - s1 * m02,
    )


def _wrist_solutions(
    m: list[float],
    rows: tuple[float, float, float, float, float, float],
    q23: float,
    q4_free: float,
) -> tuple[tuple[float, float, float], ...]:
    """(q4, q5, q6), model angles (rad), given m, its `rows` for J1 and J2 + J3 = q23: two
    solutions, or one at the exact singularity q5 = 0, where J4 is `q4_free`. q4 and q6
    of the second may lie outside (−π, π]."""
    u0, u1, u2, w20, w21, w22 = rows
    # w = R_03ᵀ · m = Ry(q4) · Rz(q5) · Ry(q6), with R_03 = Rz(q1) · Rx(−90°) · Rz(q23 − π);
    # only its row 0, its entry (1, 1) and its row 2 are needed.
    ct, st = -math.cos(q23), -math.sin(q23)
    w00, w01, w02 = ct * u0 - st * m[6], ct * u1 - st * m[7], ct * u2 - st * m[8]
    w11 = -st * u1 - ct * m[7]
    singular = math.hypot(w01, w21) < _EXACT_SINGULAR
    q4 = q4_free if singular else math.atan2(w21, -w01)  # the branch with q5 ≥ 0
    # N = Ry(q4)ᵀ · w = Rz(q5) · Ry(q6); read q5 and q6 from entries of order one, so that
    # near q5 = 0 the rounding in q4 is absorbed by q6 instead of amplified.
    c4, s4 = math.cos(q4), math.sin(q4)
    n01 = c4 * w01 - s4 * w21
    n20 = s4 * w00 + c4 * w20
    n22 = s4 * w02 + c4 * w22
    q5, q6 = math.atan2(-n01, w11), math.atan2(-n20, n22)
    if singular:
        return ((q4, q5, q6),)
    # The other: Ry(q4 + π) · Rz(−q5) · Ry(q6 + π) is the same w, since Ry(π) · Rz(−q5) ·
    # Ry(π) = Rz(q5). (Left unwrapped: the joint fit wraps anyway.)
    return (q4, q5, q6), (q4 + math.pi, -q5, q6 + math.pi)


def _fit(joint: _Joint, q_model: float) -> list[float]:
    """The joint's values (rad, user convention) within its range for a model angle, ascending:
    the angle wrapped to (−π, π] and its ±2π variants."""
    sign, offset, lo, hi, turns = joint
    angle = math.remainder(sign * (q_model - offset), _TWO_PI)
    if angle == -math.pi:
        angle = math.pi
    if lo <= angle <= hi:
        if turns <= 1:
            return [angle]
        if turns == 2:
            out = [angle]
            below, above = angle - _TWO_PI, angle + _TWO_PI
            if below >= lo - _BOUND_ROUNDING:
                out.insert(0, max(below, lo))
            if above <= hi + _BOUND_ROUNDING:
                out.append(min(above, hi))
            return out
    elif turns == 0:  # no variant a turn away; only rounding may put it just past a bound
        in_reach = lo - _BOUND_ROUNDING <= angle <= hi + _BOUND_ROUNDING
        return [min(max(angle, lo), hi)] if in_reach else []
    # also an off-centre range holding it a turn away
    variants = joint_variants(angle, lo - _BOUND_ROUNDING, hi + _BOUND_ROUNDING)
    return [min(max(value, lo), hi) for value in variants]


def _fit_nearest(
    joint: _Joint, q_model: float, current: float, weight: float
) -> tuple[float, float] | None:
    """Of _fit's values, the one nearest `current` (rad, user) and its distance term
    weight · (value − current)² (rad²); the lowest on a tie; None if none is in range."""
    sign, offset, lo, hi, turns = joint
    angle = math.remainder(sign * (q_model - offset), _TWO_PI)
    if angle == -math.pi:
        angle = math.pi
    in_range = lo <= angle <= hi
    if in_range and turns <= 1:  # the common case, without building a list
        delta = angle - current
        return angle, weight * delta * delta
    if not in_range and turns == 0 and not lo - _BOUND_ROUNDING <= angle <= hi + _BOUND_ROUNDING:
        return None  # the other common case
    if in_range and turns == 2:  # J4, J6: angle or a turn either side (as _fit)
        delta = angle - current
        best, best_term = angle, weight * delta * delta
        below, above = angle - _TWO_PI, angle + _TWO_PI
        if below >= lo - _BOUND_ROUNDING:
            below = max(below, lo)
            delta = below - current
            term = weight * delta * delta
            if term <= best_term:  # below comes first: it wins a tie
                best, best_term = below, term
        if above <= hi + _BOUND_ROUNDING:
            above = min(above, hi)
            delta = above - current
            term = weight * delta * delta
            if term < best_term:
                best, best_term = above, term
        return best, best_term
    choices = _fit(joint, q_model)
    if not choices:
        return None
    best = choices[0]
    delta = best - current
    best_term = weight * delta * delta
    for value in choices[1:]:
        delta = value - current
        term = weight * delta * delta
        if term < best_term:
            best, best_term = value, term
    return best, best_term


def _quick(joint: _Joint) -> tuple[float, float, float, float, float, float, float, float]:
    """What _closed_form_nearest's written-out fit of J1, J2, J3 or J5 needs: (sign,
    offset, lo, hi, below, above, under, over). An angle wrapped into [lo, hi] is the
    joint's value; one below `below` or above `above` has none. One above `over` has the
    angle a turn down as its only value if that lies in [lo, hi], and none if it lies
    below `under`; one below `under` likewise a turn up (none above `over`). For the rest
    the joint's fitter decides.
    So: for a range under one turn lo, hi are its bounds (an angle in it has no variant in
    it); for a wider one +inf, −inf (no angle passes). below, above are the reach of
    rounding for turns 0 (beyond it no variant can be in range), else ∓inf. under, over
    are lo, hi widened well past rounding's reach (_TURN_MARGIN), for turns 1 short of a
    whole turn by more than that margin: beyond them the angle itself is no value, and of
    its variants only the one a turn back across the range can be (the next is more than
    the range's span away); else ∓inf (no angle passes)."""
    sign, offset, lo, hi, turns = joint
    if turns == 0:
        return sign, offset, lo, hi, lo - _BOUND_ROUNDING, hi + _BOUND_ROUNDING, -math.inf, math.inf
    if turns == 1:
        if hi - lo < _TWO_PI - _TURN_MARGIN:
            under, over = lo - _TURN_MARGIN, hi + _TURN_MARGIN
        else:
            under, over = -math.inf, math.inf
        return sign, offset, lo, hi, -math.inf, math.inf, under, over
    return sign, offset, math.inf, -math.inf, -math.inf, math.inf, -math.inf, math.inf


def _wide(joint: _Joint) -> tuple[float, float, float, float, float, float] | None:
    """For J4 and J6, what the written-out fit needs if the range holds the whole of
    (−π, π] and spans under two turns (the RX90's ±270°): every angle is then in range,
    with a turn below or above it besides when within (lo, hi) up to rounding, clamped
    onto them; (sign, offset, lo, hi, lo − rounding, hi + rounding), else None."""
    sign, offset, lo, hi, turns = joint
    if turns == 2 and lo <= -math.pi and hi >= math.pi:
        return sign, offset, lo, hi, lo - _BOUND_ROUNDING, hi + _BOUND_ROUNDING
    return None


def _nearest_constants(
    model: ArmModel, wrist: np.ndarray, to_wrist: np.ndarray, joints: tuple[_Joint, ...]
) -> tuple[float | bool, ...]:
    """_Geometry.nearest: the arm's lengths and their squares, wrist_in_tool,
    to_wrist_flat, _quick's of J1, J2, J3, J5, then J4's and J6's: _wide's (or the sign
    and offset, then four unused) and whether it applies."""
    upper, fore = model.upper_arm_m, model.forearm_m
    out: list[float | bool] = [upper, fore, upper * upper, fore * fore, 2.0 * upper * fore]
    out += wrist.tolist() + to_wrist.ravel().tolist()
    for index in (0, 1, 2, 4):
        out += _quick(joints[index])
    for index in (3, 5):
        wide = _wide(joints[index])
        out += wide or (joints[index][0], joints[index][1], 0.0, 0.0, 0.0, 0.0)
        out.append(wide is not None)
    return tuple(out)


def _fitter(joint: _Joint) -> _Fitter:
    """_fit_nearest for one joint, its constants bound once: the solve calls it ~18 times,
    and the common cases (the angle in range; out of it with no variant) then take a few
    comparisons. The same values as _fit_nearest (tests/test_ik.py compares them)."""
    sign, offset, lo, hi, turns = joint
    two_pi = _TWO_PI
    remainder = math.remainder
    minus_pi = -math.pi
    if turns == 0:
        lo_reach, hi_reach = lo - _BOUND_ROUNDING, hi + _BOUND_ROUNDING

        def fit(q_model: float, current: float, weight: float) -> tuple[float, float] | None:
            angle = remainder(sign * (q_model - offset), two_pi)
            if angle == minus_pi:
                angle = math.pi
            if not lo <= angle <= hi:
                if not lo_reach <= angle <= hi_reach:
                    return None
                angle = lo if angle < lo else hi
            delta = angle - current
            return angle, weight * delta * delta

        return fit
    if turns == 2:
        lo_below, hi_above = lo - _BOUND_ROUNDING, hi + _BOUND_ROUNDING

        def fit(q_model: float, current: float, weight: float) -> tuple[float, float] | None:
            angle = remainder(sign * (q_model - offset), two_pi)
            if angle == minus_pi:
                angle = math.pi
            if not lo <= angle <= hi:
                return _fit_nearest(joint, q_model, current, weight)
            delta = angle - current
            best, best_term = angle, weight * delta * delta
            below = angle - two_pi
            if below >= lo_below:
                below = below if below > lo else lo
                delta = below - current
                term = weight * delta * delta
                if term <= best_term:  # below comes first: it wins a tie
                    best, best_term = below, term
            above = angle + two_pi
            if above <= hi_above:
                above = above if above < hi else hi
                delta = above - current
                term = weight * delta * delta
                if term < best_term:
                    best, best_term = above, term
            return best, best_term

        return fit

    def fit(q_model: float, current: float, weight: float) -> tuple[float, float] | None:
        angle = remainder(sign * (q_model - offset), two_pi)
        if angle == minus_pi:
            angle = math.pi
        if turns == 1 and lo <= angle <= hi:
            delta = angle - current
            return angle, weight * delta * delta
        return _fit_nearest(joint, q_model, current, weight)

    return fit


def _closed_form(
    model: ArmModel,
    target: Pose,
    q_reference_model: list[float] | None,
    rejected: list[_Candidate] | None = None,
) -> list[_Candidate]:
    """Every solution within the joint ranges (with ±2π variants), user convention.

    Branches out of range are pruned as early as possible; when `rejected` is a list, they
    are instead computed in full and appended to it (wrapped to (−π, π]) to explain an
    OutOfRange. `q_reference_model` (model angles) gives J1 and J4 where they are free.
    Raises Unreachable when the wrist centre is out of reach.
    Scalar math with `math`, not numpy: at this size numpy's per-call overhead dominates.
    """
    geo = _geometry(model)
    joint1, joint2, joint3, joint4, joint5, joint6 = geo.joints
    explain = rejected is not None
    ref = q_reference_model
    arm = _arm(geo, target, 0.0 if ref is None else ref[0])
    q4_free = 0.0 if ref is None else ref[3]
    fitted3 = [_fit(joint3, q3) for q3, _ in arm.elbows]
    out: list[_Candidate] = []
    for q1, reach_r, to_wrist, shoulder in arm.shoulders:
        j1 = _fit(joint1, q1)
        if not j1 and not explain:
            continue
        rows = _shoulder_rows(arm.m, q1)
        for (q3, at_shoulder), j3 in zip(arm.elbows, fitted3, strict=True):
            q2 = to_wrist - at_shoulder
            j2 = _fit(joint2, q2)
            if not (j2 and j3) and not explain:
                continue
            elbow = _elbow_name(q3, reach_r)
            for q4, q5, q6 in _wrist_solutions(arm.m, rows, q2 + q3, q4_free):
                wrist = "noflip" if q5 >= 0.0 else "flip"
                per_joint = (j1, j2, j3, _fit(joint4, q4), _fit(joint5, q5), _fit(joint6, q6))
                if all(per_joint):
                    out.extend(
                        _Candidate(list(q), shoulder, elbow, wrist)
                        for q in itertools.product(*per_joint)
                    )
                elif rejected is not None:
                    q_model = (q1, q2, q3, q4, q5, q6)
                    q_user = [
                        _wrap_pi(sign_j * (qm - off))
                        for qm, (sign_j, off, _, _, _) in zip(q_model, geo.joints, strict=True)
                    ]
                    rejected.append(_Candidate(q_user, shoulder, elbow, wrist))
    return out


def _closed_form_nearest(
    geo: _Geometry,
    target: Pose,
    current_user: list[float],
    weights: list[float] | tuple[float, ...],
    want_shoulder: str | None = None,
    want_elbow: str | None = None,
    want_wrist: str | None = None,
) -> tuple[list[float] | None, list[float], list[float]]:
    """The solution (rad, user convention) within the joint ranges, in the wanted
    configuration (None: any), nearest the current joints by Σ weights_i · (q_i −
    current_i)²; None if there is none; and what _arm reads off the target, m and the
    position (for the FK check). Raises Unreachable when the wrist centre is out of reach.

    The same solution as the nearest of _closed_form's, without building them all. The
    distance is a sum of one term per joint, so each joint takes its own nearest ±2π
    variant. The arm's (shoulder, elbow) branches are costed on J1–J3 first, cheap, and
    their wrists solved cheapest first: since the terms are ≥ 0, once a branch's J1–J3 cost
    more than the best whole solution so far, it and every branch after it are dropped
    unsolved. Of equal distances the first in _closed_form's order wins, as there.

    _arm, _wrist_solutions and the joint fits of the common cases are written out here
    rather than called (_quick says when the fits apply; the rest goes to the joint's
    fitter): a call costs more than the work, and a solve would make ~20. The arithmetic
    is theirs, operation for operation, so that the results are the same to the bit.
    """
    (
        upper, fore, upper2, fore2, two_upper_fore, gx, gy, gz,
        t00, t01, t02, t10, t11, t12, t20, t21, t22,
        s1, o1, lo1, hi1, no1, na1, _, _,
        s2, o2, lo2, hi2, no2, na2, under2, over2,
        s3, o3, lo3, hi3, no3, na3, under3, over3,
        s5, o5, lo5, hi5, no5, na5, _, _,
        s4, o4, lo4, hi4, below4, above4, wide4,
        s6, o6, lo6, hi6, below6, above6, wide6,
    ) = geo.nearest  # fmt: skip
    fit1, fit2, fit3, fit4, fit5, fit6 = geo.fitters
    c1, c2, c3, c4, c5, c6 = current_user
    k1, k2, k3, k4, k5, k6 = weights
    remainder, atan2, cos, sin, hypot = math.remainder, math.atan2, math.cos, math.sin, math.hypot
    two_pi, pi, minus_pi, exact_singular = _TWO_PI, math.pi, -math.pi, _EXACT_SINGULAR

    # _arm: the wrist centre, the elbow, both shoulders
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = target.rotation.tolist()
    px, py, pz = target.position_m.tolist()
    wx = px - (r00 * gx + r01 * gy + r02 * gz)
    wy = py - (r10 * gx + r11 * gy + r12 * gz)
    wz = pz - (r20 * gx + r21 * gy + r22 * gz)
    rho = hypot(wx, wy)
    dist2 = rho * rho + wz * wz
    cos_elbow = (dist2 - upper2 - fore2) / two_upper_fore
    if not -1.0 - _REACH_ROUNDING <= cos_elbow <= 1.0 + _REACH_ROUNDING:
        raise _out_of_reach(cos_elbow, dist2, upper, fore)
    if cos_elbow > 1.0:  # as min(1, max(−1, ·)), without the calls
        cos_elbow = 1.0
    elif cos_elbow < -1.0:
        cos_elbow = -1.0
    sin_elbow = math.sqrt(1.0 - cos_elbow * cos_elbow)
    # J1 and J4, where free at exact singularities, keep their current model angles.
    q1_front = _wrap_pi(s1 * c1 + o1) if rho < exact_singular else atan2(wy, wx)
    q4_free = s4 * c4 + o4
    q3 = atan2(sin_elbow, cos_elbow)
    at_shoulder = atan2(fore * sin_elbow, upper + fore * cos_elbow)
    direction = atan2(rho, wz)
    q1_back = q1_front + pi if q1_front <= 0.0 else q1_front - pi
    m00, m01, m02 = (
        r00 * t00 + r01 * t10 + r02 * t20,
        r00 * t01 + r01 * t11 + r02 * t21,
        r00 * t02 + r01 * t12 + r02 * t22,
    )
    m10, m11, m12 = (
        r10 * t00 + r11 * t10 + r12 * t20,
        r10 * t01 + r11 * t11 + r12 * t21,
        r10 * t02 + r11 * t12 + r12 * t22,
    )
    m20, m21, m22 = (
        r20 * t00 + r21 * t10 + r22 * t20,
        r20 * t01 + r21 * t11 + r22 * t21,
        r20 * t02 + r21 * t12 + r22 * t22,
    )

    # J3 per elbow: (q3, angle at the shoulder, user value, term), or None out of range
    fitted3: list[tuple[float, float, float, float] | None] = []
    for q3_e, at_e in (
        ((q3, at_shoulder), (-q3, -at_shoulder)) if sin_elbow > 0.0 else ((q3, at_shoulder),)
    ):
        a = remainder(s3 * (q3_e - o3), two_pi)
        if a == minus_pi:
            a = pi
        if lo3 <= a <= hi3:
            pass
        elif a > over3 and lo3 <= a - two_pi <= hi3:
            a -= two_pi
        elif a < under3 and lo3 <= a + two_pi <= hi3:
            a += two_pi
        elif (
            a < no3
            or a > na3
            or (a > over3 and a - two_pi < under3)
            or (a < under3 and a + two_pi > over3)
        ):
            fitted3.append(None)
            continue
        else:
            fitted = fit3(q3_e, c3, k3)
            fitted3.append(None if fitted is None else (q3_e, at_e, *fitted))
            continue
        d = a - c3
        fitted3.append((q3_e, at_e, a, k3 * d * d))
    # (J1–J3 cost, order in _closed_form, q1, q23 model; J1–J3 user)
    branches = []
    for order, q1, reach_r, to_wrist, shoulder in (
        (0, q1_front, rho, direction, "righty"),
        (2, q1_back, -rho, -direction, "lefty"),
    ):
        if want_shoulder is not None and want_shoulder != shoulder:
            continue
        a = remainder(s1 * (q1 - o1), two_pi)
        if a == minus_pi:
            a = pi
        if lo1 <= a <= hi1:
            d = a - c1
            u1, t1 = a, k1 * d * d
        elif a < no1 or a > na1:
            continue
        else:
            fitted = fit1(q1, c1, k1)
            if fitted is None:
                continue
            u1, t1 = fitted
        for fitted3_e in fitted3:
            order += 1
            if fitted3_e is None:
                continue
            q3_e, at_e, u3, t3 = fitted3_e
            if want_elbow is not None and want_elbow != (
                "up" if (q3_e >= 0.0) == (reach_r >= 0.0) else "down"
            ):
                continue
            q2 = to_wrist - at_e
            a = remainder(s2 * (q2 - o2), two_pi)
            if a == minus_pi:
                a = pi
            if lo2 <= a <= hi2:
                pass
            elif a > over2 and lo2 <= a - two_pi <= hi2:
                a -= two_pi
            elif a < under2 and lo2 <= a + two_pi <= hi2:
                a += two_pi
            elif (
                a < no2
                or a > na2
                or (a > over2 and a - two_pi < under2)
                or (a < under2 and a + two_pi > over2)
            ):
                continue
            else:
                fitted = fit2(q2, c2, k2)
                if fitted is None:
                    continue
                a, t2 = fitted
                branches.append((t1 + t2 + t3, order, q1, q2 + q3_e, u1, a, u3))
                continue
            d = a - c2
            # the sum in joint order, as Σ would
            branches.append((t1 + k2 * d * d + t3, order, q1, q2 + q3_e, u1, a, u3))
    if len(branches) > 1:
        branches.sort()

    best = None
    best_distance = math.inf
    best_order = (0, 0)
    for cost3, order, q1, q23, u1, u2, u3 in branches:
        if cost3 > best_distance:
            break  # sorted: every branch left costs more already
        # _wrist_solutions: w = R_03ᵀ · m = Ry(q4) Rz(q5) Ry(q6)
        cq1, sq1 = cos(q1), sin(q1)
        r0, r1, r2 = cq1 * m00 + sq1 * m10, cq1 * m01 + sq1 * m11, cq1 * m02 + sq1 * m12
        w20, w21, w22 = cq1 * m10 - sq1 * m00, cq1 * m11 - sq1 * m01, cq1 * m12 - sq1 * m02
        ct, st = -cos(q23), -sin(q23)
        w00, w01, w02 = ct * r0 - st * m20, ct * r1 - st * m21, ct * r2 - st * m22
        w11 = -st * r1 - ct * m21
        singular = hypot(w01, w21) < exact_singular
        q4 = q4_free if singular else atan2(w21, -w01)  # the branch with q5 ≥ 0
        cq4, sq4 = cos(q4), sin(q4)
        q5 = atan2(-(cq4 * w01 - sq4 * w21), w11)
        q6 = atan2(-(sq4 * w00 + cq4 * w20), sq4 * w02 + cq4 * w22)
        # index 1, the other: Ry(q4 + π) · Rz(−q5) · Ry(q6 + π) is the same w
        for index in (0,) if singular else (0, 1):
            if index:
                q4, q5, q6 = q4 + pi, -q5, q6 + pi
            if want_wrist is not None and want_wrist != ("noflip" if q5 >= 0.0 else "flip"):
                continue
            # J5 first: one in range or none, often out of it
            a = remainder(s5 * (q5 - o5), two_pi)
            if a == minus_pi:
                a = pi
            if lo5 <= a <= hi5:
                d = a - c5
                u5, t5 = a, k5 * d * d
            elif a < no5 or a > na5:
                continue
            else:
                fitted = fit5(q5, c5, k5)
                if fitted is None:
                    continue
                u5, t5 = fitted
            if wide4:  # the whole turn in range: the angle, or a turn either side
                a = remainder(s4 * (q4 - o4), two_pi)
                if a == minus_pi:
                    a = pi
                d = a - c4
                u4, t4 = a, k4 * d * d
                v = a - two_pi
                if v >= below4:
                    v = v if v > lo4 else lo4
                    d = v - c4
                    if k4 * d * d <= t4:  # below comes first: it wins a tie
                        u4, t4 = v, k4 * d * d
                v = a + two_pi
                if v <= above4:
                    v = v if v < hi4 else hi4
                    d = v - c4
                    if k4 * d * d < t4:
                        u4, t4 = v, k4 * d * d
            else:
                fitted = fit4(q4, c4, k4)
                if fitted is None:
                    continue
                u4, t4 = fitted
            cost4 = cost3 + t4
            if cost4 > best_distance:
                continue
            if wide6:
                a = remainder(s6 * (q6 - o6), two_pi)
                if a == minus_pi:
                    a = pi
                d = a - c6
                u6, t6 = a, k6 * d * d
                v = a - two_pi
                if v >= below6:
                    v = v if v > lo6 else lo6
                    d = v - c6
                    if k6 * d * d <= t6:
                        u6, t6 = v, k6 * d * d
                v = a + two_pi
                if v <= above6:
                    v = v if v < hi6 else hi6
                    d = v - c6
                    if k6 * d * d < t6:
                        u6, t6 = v, k6 * d * d
            else:
                fitted = fit6(q6, c6, k6)
                if fitted is None:
                    continue
                u6, t6 = fitted
            distance = cost4 + t5 + t6
            if distance < best_distance or (
                distance == best_distance and (order, index) < best_order
            ):
                best = [u1, u2, u3, u4, u5, u6]
                best_distance, best_order = distance, (order, index)
    return best, [m00, m01, m02, m10, m11, m12, m20, m21, m22], [px, py, pz]


def _fk_errors(
    geo: _Geometry, q_model: list[float], m: list[float], position: list[float]
) -> tuple[float, float]:
    """(position error m, orientation error rad) of the tool at q (model angles, rad)
    against a target given as _arm reads it (`m`, `position`): the RX90's chain written out
    in floats, R_03 = Rz(q1) Rx(−90°) Rz(q2 + q3 − π) times the wrist's Ry(q4) Rz(q5) Ry(q6),
    compared with m; the wrist centre from the two arm lengths. A quarter of Pinocchio's
    cost through its Python binding; _hand_fk_agrees checks it against Pinocchio."""
    q1, q2, q3, q4, q5, q6 = q_model
    upper, fore, hx, hy, hz = geo.fk
    cos, sin = math.cos, math.sin
    c1, s1 = cos(q1), sin(q1)
    q23 = q2 + q3
    cb, sb = -cos(q23), -sin(q23)  # of q23 − π
    c4, s4 = cos(q4), sin(q4)
    c5, s5 = cos(q5), sin(q5)
    c6, s6 = cos(q6), sin(q6)
    # w = Ry(q4) Rz(q5) Ry(q6)
    c5c6, c5s6 = c5 * c6, c5 * s6
    w00, w01, w02 = c4 * c5c6 - s4 * s6, -c4 * s5, c4 * c5s6 + s4 * c6
    w10, w11, w12 = s5 * c6, c5, s5 * s6
    w20, w21, w22 = -s4 * c5c6 - c4 * s6, s4 * s5, c4 * c6 - s4 * c5s6
    # R_03 = [[c1 cb, −c1 sb, −s1], [s1 cb, −s1 sb, c1], [−sb, −cb, 0]]; rows 0 and 1 share
    # g = cb · w_0 − sb · w_1 (J1 turns it), row 2 is −sb · w_0 − cb · w_1.
    g0, g1, g2 = cb * w00 - sb * w10, cb * w01 - sb * w11, cb * w02 - sb * w12
    a00, a01, a02 = c1 * g0 - s1 * w20, c1 * g1 - s1 * w21, c1 * g2 - s1 * w22
    a10, a11, a12 = s1 * g0 + c1 * w20, s1 * g1 + c1 * w21, s1 * g2 + c1 * w22
    a20, a21, a22 = -sb * w00 - cb * w10, -sb * w01 - cb * w11, -sb * w02 - cb * w12
    # the wrist centre: the upper arm at q2 and the forearm at q2 + q3 from the vertical
    reach = upper * sin(q2) + fore * sin(q23)
    px, py, pz = position
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = m
    # differences squared by a product: ** costs more
    dx = reach * c1 + a00 * hx + a01 * hy + a02 * hz - px
    dy = reach * s1 + a10 * hx + a11 * hy + a12 * hz - py
    dz = upper * cos(q2) + fore * cos(q23) + a20 * hx + a21 * hy + a22 * hz - pz
    position_error = math.sqrt(dx * dx + dy * dy + dz * dz)
    # ‖A − R_tool·W‖ = ‖A·Wᵀ − R_tool‖ (W a rotation): the chord of the tool's rotations
    d0, d1, d2 = a00 - b00, a01 - b01, a02 - b02
    d3, d4, d5 = a10 - b10, a11 - b11, a12 - b12
    d6, d7, d8 = a20 - b20, a21 - b21, a22 - b22
    chord = math.sqrt(
        d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4 + d5 * d5 + d6 * d6 + d7 * d7 + d8 * d8
    )
    return position_error, 2.0 * math.asin(min(1.0, chord / _CHORD_AT_HALF_TURN))


def _model_pose_errors(
    model: ArmModel, q_model_rad: list[float], target: Pose
) -> tuple[float, float]:
    """(position error m, orientation error rad) of the tool at q (rad, model angles) vs
    target: one Pinocchio forward kinematics of the tool frame, the rest in plain floats."""
    reached = model.tool_placement_model(np.array(q_model_rad))
    a00, a01, a02, ax, a10, a11, a12, ay, a20, a21, a22, az, *_ = (
        reached.homogeneous.ravel().tolist()
    )
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = target.rotation.ravel().tolist()
    bx, by, bz = target.position_m.tolist()
    position_error = math.sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2)
    # The angle θ between two rotations from the chord ‖Ra − Rb‖_F = 2√2 · sin(θ/2): as
    # accurate as the differences near θ = 0, where the tolerances are.
    chord = math.sqrt(
        (a00 - b00) ** 2 + (a01 - b01) ** 2 + (a02 - b02) ** 2
        + (a10 - b10) ** 2 + (a11 - b11) ** 2 + (a12 - b12) ** 2
        + (a20 - b20) ** 2 + (a21 - b21) ** 2 + (a22 - b22) ** 2
    )  # fmt: skip
    return position_error, 2.0 * math.asin(min(1.0, chord / _CHORD_AT_HALF_TURN))


def pose_errors(model: ArmModel, q_user_rad: ArrayLike, target: Pose) -> tuple[float, float]:
    """(position error m, orientation error rad) of the tool at q (rad, user) vs target.

    The angle is exact to rounding near 0 (where tolerances are), to ~1e-8 rad near π."""
    return _model_pose_errors(model, model.to_model(q_user_rad).tolist(), target)


def _joints(q: ArrayLike, name: str) -> np.ndarray:
    vector = np.asarray(q, dtype=float).reshape(-1)
    if vector.shape != (N_JOINTS,) or not np.all(np.isfinite(vector)):
        raise ValueError(f"{name} must be 6 finite values, got {q!r}")
    return vector


def _joint_list(q: ArrayLike, name: str) -> list[float]:
    """Six finite values as a list of floats (cheaper than an array for the scalar code)."""
    if type(q) is np.ndarray and q.dtype is _FLOAT64 and q.shape == _JOINTS_SHAPE:
        values = q.tolist()  # the usual case, floats already (other arrays: below)
    else:
        raw = q.tolist() if isinstance(q, np.ndarray) else np.asarray(q, dtype=float).tolist()
        if (
            not isinstance(raw, list)
            or len(raw) != N_JOINTS
            or not all(isinstance(v, float | int) for v in raw)
        ):
            raise ValueError(f"{name} must be 6 finite values, got {q!r}")
        values = [float(v) for v in raw]
    # One NaN or infinity makes the sum non-finite.
    if not math.isfinite(sum(values)):
        raise ValueError(f"{name} must be 6 finite values, got {q!r}")
    return values


def _check_config(config: Mapping[str, str] | None) -> dict[str, str]:
    if not config:
        return {}
    for key, value in config.items():
        if key not in _CONFIG_CHOICES:
            raise ValueError(f"unknown configuration key {key!r} (known: shoulder, elbow, wrist)")
        if value not in _CONFIG_CHOICES[key]:
            raise ValueError(
                f"configuration {key} must be one of {', '.join(_CONFIG_CHOICES[key])}, "
                f"got {value!r}"
            )
    return dict(config)


def solve_all(
    model: ArmModel,
    target: Pose,
    *,
    verify: bool = True,
    tol_m: float = 1e-9,
    tol_rad: float = 1e-9,
    reference_rad: ArrayLike | None = None,
) -> list[IKSolution]:
    """All solutions within the joint ranges (with ±360° variants), rad, user convention.

    With `verify`, each is checked by forward kinematics (position within tol_m, orientation
    within tol_rad) and dropped if it fails. `reference_rad` (user convention) supplies the
    free joints at exact singularities (default: model angle 0). An unreachable target gives
    an empty list; solve_nearest says why there is none.
    """
    ref = (
        None
        if reference_rad is None
        else model.to_model(_joints(reference_rad, "reference_rad")).tolist()
    )
    try:
        candidates = _closed_form(model, target, ref)
    except Unreachable:
        return []
    conventions = model.joint_conventions
    out = []
    for candidate in candidates:
        if verify:
            q_model = [
                sign * q + offset
                for q, (sign, offset, _, _) in zip(candidate.q_user, conventions, strict=True)
            ]
            position_error, rotation_error = _model_pose_errors(model, q_model, target)
            if position_error > tol_m or rotation_error > tol_rad:
                continue
        out.append(
            IKSolution(
                np.array(candidate.q_user), candidate.shoulder, candidate.elbow, candidate.wrist
            )
        )
    return out


def solve_nearest(
    model: ArmModel,
    target: Pose,
    q_current_rad: ArrayLike,
    *,
    weights: ArrayLike | None = None,
    config: Mapping[str, str] | None = None,
    verify: bool = True,
    check_singular: bool = True,
    tol_m: float = 1e-9,
    tol_rad: float = 1e-9,
) -> np.ndarray:
    """The in-range solution nearest the current joints, rad, user convention.

    Nearest = least Σ weights_i · (q_i − q_current_i)² (weights default to 1). `config`
    restricts the choice, e.g. {"elbow": "up"}. With `verify`, the chosen solution is checked
    by FK. Raises Unreachable (beyond reach), OutOfRange (no solution within the joint ranges,
    or none in the requested configuration), and with `check_singular` NearSingular (|J5|
    below `wrist_singular_deg`, or a Jacobian condition number ≥ `singular_halt_cond`).
    ValueError for malformed joints, weights or config.
    """
    current = _joint_list(q_current_rad, "current joints")
    if weights is None:
        weight = _UNIT_WEIGHTS
    else:
        w = _joints(weights, "weights")
        if np.any(w < 0.0):
            raise ValueError(f"weights must be non-negative, got {weights!r}")
        weight = w.tolist()
    wanted = _check_config(config)

    geo = _geometry(model)
    if wanted:
        best, m, position = _closed_form_nearest(
            geo,
            target,
            current,
            weight,
            wanted.get("shoulder"),
            wanted.get("elbow"),
            wanted.get("wrist"),
        )
    else:
        best, m, position = _closed_form_nearest(geo, target, current, weight)
    if best is None:
        conventions = model.joint_conventions
        current_model = [
            sign * q + offset for q, (sign, offset, _, _) in zip(current, conventions, strict=True)
        ]
        others_in_range = {
            f"{c.shoulder}/{c.elbow}/{c.wrist}"
            for c in (_closed_form(model, target, current_model) if wanted else ())
        }
        raise OutOfRange(_out_of_range_reason(model, target, wanted, others_in_range))

    if verify or check_singular:
        s1, o1, s2, o2, s3, o3, s4, o4, s5, o5, s6, o6 = geo.to_model
        u1, u2, u3, u4, u5, u6 = best
        q_model = [s1 * u1 + o1, s2 * u2 + o2, s3 * u3 + o3, s4 * u4 + o4, s5 * u5 + o5]
        q_model.append(s6 * u6 + o6)
        if verify:
            if geo.hand_fk:
                position_error, rotation_error = _fk_errors(geo, q_model, m, position)
            else:
                position_error, rotation_error = _model_pose_errors(model, q_model, target)
            if position_error > tol_m or rotation_error > tol_rad:
                raise Unreachable(
                    f"the closed-form solution failed FK verification (position error "
                    f"{position_error:.3g} m, orientation error {rotation_error:.3g} rad)"
                )
        if check_singular:
            _raise_if_singular(model, best, q_model, target)
    return np.array(best)


def _out_of_range_reason(
    model: ArmModel, target: Pose, wanted: dict[str, str], others_in_range: set[str]
) -> str:
    if wanted and others_in_range:
        requested = ", ".join(f"{k}={v}" for k, v in wanted.items())
        return (
            f"no solution with {requested} within the joint ranges "
            f"(in range: {', '.join(sorted(others_in_range))})"
        )
    rejected: list[_Candidate] = []
    _closed_form(model, target, None, rejected)
    reasons = [
        f"{c.shoulder}/{c.elbow}/{c.wrist}: {', '.join(model.limit_violations(c.q_user))}"
        for c in rejected
        if all(getattr(c, key) == value for key, value in wanted.items())
    ]
    return "no solution within the joint ranges: " + "; ".join(reasons)


def _raise_if_singular(
    model: ArmModel, q_user: list[float], q_model: list[float], target: Pose
) -> None:
    """NearSingular if the solution (the same joints in rad, user and model convention) is
    at or near a singularity."""
    settings = model.settings
    q5_deg = math.degrees(q_model[4])
    if abs(q5_deg) < settings.wrist_singular_deg:
        raise NearSingular(
            f"wrist singular: J5 = {q5_deg:.3f}° (|J5| < {settings.wrist_singular_deg:g}°), "
            "J4 and J6 turn about the same axis"
        )
    cond = model.condition_number(q_user)
    if cond >= settings.singular_halt_cond:
        geo = _geometry(model)
        wrist_centre = target.position_m - target.rotation @ np.array(geo.wrist_in_tool)
        causes = []
        if math.hypot(wrist_centre[0], wrist_centre[1]) < 0.05:
            causes.append("the wrist centre is near the J1 axis")
        if abs(math.sin(q_model[2])) < 0.1:
            causes.append("the elbow is nearly stretched")
        why = " and ".join(causes) if causes else "near a singularity"
        raise NearSingular(
            f"near-singular: Jacobian condition number {cond:.1f} >= "
            f"{settings.singular_halt_cond:g} ({why})"
        )


def solve_dls(
    model: ArmModel,
    target: Pose,
    q0_rad: ArrayLike,
    *,
    max_iter: int = 100,
    tol: float = 1e-9,
    tol_rad: float = 1e-9,
    damping: float = 1e-10,
    max_step_rad: float = 0.5,
) -> np.ndarray:
    """Iterative IK by damped least squares on Pinocchio's Jacobian (rad, user convention).

    Each iteration: e = log6(tool⁻¹ · target) in the tool frame, J = −Jlog6 · J_local,
    Δq = −Jᵀ (J Jᵀ + damping·I)⁻¹ e, scaled down so that no joint moves more than
    `max_step_rad`. Stopping rule: success as soon as the position error ≤ `tol` (m) and the
    orientation error ≤ `tol_rad` (rad); failure (Unreachable) after `max_iter` iterations.
    The converged joints are shifted by whole turns into the ranges, nearest q0; OutOfRange
    if that is impossible. No singularity check: this is the fallback and the reference.
    """
    q0 = _joints(q0_rad, "initial joints")
    pm, data, fid = model.pinocchio_model, model.pinocchio_data, model.tool_frame_id
    desired = target.to_se3()
    q = model.to_model(q0)
    eye = np.eye(6)
    position_error = rotation_error = math.inf
    for _ in range(max_iter + 1):
        pin.computeJointJacobians(pm, data, q)  # also the forward kinematics
        reached = pin.updateFramePlacement(pm, data, fid)
        position_error = float(np.linalg.norm(reached.translation - desired.translation))
        tool_to_target = reached.actInv(desired)
        error = pin.log6(tool_to_target).vector
        rotation_error = float(np.linalg.norm(error[3:]))
        if position_error <= tol and rotation_error <= tol_rad:
            q_user = model.from_model(q)
            wrapped = model.wrap_into_limits(np.array([_wrap_pi(v) for v in q_user.tolist()]), q0)
            if wrapped is None:
                raise OutOfRange(
                    "the iterative solution is outside the joint ranges: "
                    + ", ".join(model.limit_violations(q_user))
                )
            return wrapped
        jac = -pin.Jlog6(tool_to_target.inverse()) @ pin.getFrameJacobian(pm, data, fid, pin.LOCAL)
        step = -jac.T @ np.linalg.solve(jac @ jac.T + damping * eye, error)
        biggest = float(np.max(np.abs(step)))
        if biggest > max_step_rad:
            step *= max_step_rad / biggest
        q = q + step  # revolute joints only: integration is a plain sum
    raise Unreachable(
        f"iterative IK did not converge in {max_iter} iterations (position error "
        f"{position_error:.3g} m, orientation error {rotation_error:.3g} rad)"
    )
