"""The teleoperation safety rules, as pure functions (issue 4; MoveIt Servo's practice).

- *watchdog*: the selected site has sent nothing for ``watchdog_s`` → the arm decelerates and
  holds (MoveIt Servo: ``incoming_command_timeout`` 0.1 s);
- *jump rejection*: a sample whose target is farther than ``jump_max_m`` / ``jump_max_deg``
  from the previous target, or whose joint solution is farther than ``joint_jump_max_deg``
  from the previous joint target (a configuration change such as a wrist flip), is not
  followed;
- *workspace*: the flange never leaves a box (and never goes below a floor). Targets are
  clamped onto the box shrunk by ``workspace_guard_m`` and, on the faces the flange moves
  towards, by its stopping distance at the current speed. Those clamps bound *targets*, not
  the way there: from a moving state each joint's jerk-limited profile brakes, overshoots
  and comes back, and the flange's path bulges away from the line between two targets (by
  centimetres when a target lands behind a fast arm). So the path itself is checked
  (:func:`path_faces`): every setpoint the generator would command towards a new target,
  through the flange's kinematics (:class:`FlangeChain`), must be inside the box, or the
  target is not streamed;
- *singularities*: the Jacobian's condition number scales the motion — 1 below
  ``singular_slow_cond``, falling linearly to 0 at ``singular_halt_cond`` when the target is
  more singular than the arm's pose (approaching); when leaving, both thresholds are
  multiplied by ``leaving_multiplier`` (MoveIt Servo: 17, 30 and 2.0).

Positions in metres, angles in radians unless the name says ``_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.rotations import rotation_angle_between
from rx90tui.arm.trajectory import PlannedPath

AXES = ("x", "y", "z")


def watchdog_expired(last_arrival_s: float | None, now_s: float, timeout_s: float) -> bool:
    """True when no sample has arrived for more than ``timeout_s`` (or none ever arrived
    since ``last_arrival_s`` was reset to None, which the caller treats as "waiting")."""
    return last_arrival_s is not None and now_s - last_arrival_s > timeout_s


def jump_reason(previous: Pose, new: Pose, max_m: float, max_rad: float) -> str | None:
    """Why ``new`` is a jump from ``previous`` (tool poses in World), or None if it is not."""
    # In floats (every sample): numpy's calls on 3-vectors cost more than the arithmetic.
    (ax, ay, az), (bx, by, bz) = new.position_m.tolist(), previous.position_m.tolist()
    distance = math.sqrt((ax - bx) ** 2 + (ay - by) ** 2 + (az - bz) ** 2)
    if distance > max_m:
        return f"tool jump of {distance * 1e3:.1f} mm in one sample (limit {max_m * 1e3:.1f} mm)"
    angle = rotation_angle_between(previous.rotation, new.rotation)
    if angle > max_rad:
        return (
            f"tool turn of {math.degrees(angle):.1f}° in one sample "
            f"(limit {math.degrees(max_rad):.1f}°)"
        )
    return None


def joint_jump_reason(
    q_previous_rad: np.ndarray, q_new_rad: np.ndarray, max_rad: float
) -> str | None:
    """Why the joint solution ``q_new_rad`` is too far from the previous target, or None."""
    # (in floats: numpy's subtraction, abs and conversion cost more on six values)
    step = [
        abs(a - b)
        for a, b in zip(
            np.asarray(q_new_rad).tolist(), np.asarray(q_previous_rad).tolist(), strict=True
        )
    ]
    largest = max(step)  # as np.argmax: the first joint with the largest step
    if largest > max_rad:
        j = step.index(largest)
        return (
            f"the joint solution moves J{j + 1} by {math.degrees(largest):.1f}° in one sample "
            f"(limit {math.degrees(max_rad):.1f}°): a change of arm configuration"
        )
    return None


@dataclass(frozen=True)
class Workspace:
    """The box (World frame, m) the flange never leaves; ``floor_z_m`` raises its bottom."""

    min_m: tuple[float, float, float]
    max_m: tuple[float, float, float]
    floor_z_m: float

    @property
    def lower_m(self) -> np.ndarray:
        """The effective lower corner: the box's, with z raised to the floor if it is higher."""
        lo = np.array(self.min_m, dtype=float)
        lo[2] = max(lo[2], self.floor_z_m)
        return lo

    @property
    def upper_m(self) -> np.ndarray:
        return np.array(self.max_m, dtype=float)

    @cached_property
    def _corners(self) -> tuple[list[float], list[float], list[float]]:
        """(lower, upper, centre) as lists of floats: the hot path's copy of the box (the
        dataclass is frozen, so it never changes)."""
        lower, upper = self.lower_m, self.upper_m
        return lower.tolist(), upper.tolist(), ((lower + upper) / 2.0).tolist()

    def contains(self, position_m: np.ndarray, tol_m: float = 0.0) -> bool:
        p = np.asarray(position_m, dtype=float)
        return bool(np.all(p >= self.lower_m - tol_m) and np.all(p <= self.upper_m + tol_m))


def clamp_position(
    position_m: np.ndarray,
    workspace: Workspace,
    guard_m: float,
    stopping_m: np.ndarray | None = None,
) -> tuple[np.ndarray, list[str]]:
    """Clamp a flange position into the workspace shrunk by ``guard_m`` on every face, and
    further, on the faces the flange is moving towards, by its stopping distance.

    ``stopping_m`` is the flange's displacement (World axes, m) if it braked now (see
    :func:`stopping_displacement`): as for the joint ranges, a target that far inside the
    face lets the arm stop before it, whatever its speed. Returns the clamped position and the
    faces it was clamped at (``"x max"``, ``"z floor"``…). A shrink wider than half the box
    shrinks that axis to its centre.
    """
    p = np.asarray(position_m, dtype=float).tolist()
    if len(p) != len(AXES):
        raise ValueError(f"a position needs {len(AXES)} values (m), got {position_m!r}")
    clamped, faces = _clamp_floats(p, workspace, guard_m, stopping_m)
    return np.array(clamped), faces


def _clamp_floats(
    p: list[float], workspace: Workspace, guard_m: float, stopping_m: np.ndarray | None
) -> tuple[list[float], list[str]]:
    """clamp_position's work on a position given as three floats."""
    # Axis by axis in plain floats (every sample): three values do not pay for numpy calls.
    stop = None if stopping_m is None else np.asarray(stopping_m, dtype=float).tolist()
    lower, upper, centre = workspace._corners
    floor = workspace.floor_z_m >= workspace.min_m[2]
    clamped: list[float] = []
    faces: list[str] = []
    for i, axis in enumerate(AXES):
        lo, hi = lower[i] + guard_m, upper[i] - guard_m
        if stop is not None:
            hi = hi - max(stop[i], 0.0)
            lo = lo - min(stop[i], 0.0)
        lo, hi = min(lo, centre[i]), max(hi, centre[i])
        if p[i] < lo:
            faces.append(f"{axis} {'floor' if i == 2 and floor else 'min'}")
        elif p[i] > hi:
            faces.append(f"{axis} max")
        clamped.append(min(max(p[i], lo), hi))
    return clamped, faces


def stopping_displacement(
    jacobian: np.ndarray,
    v_rad_s: np.ndarray,
    a_rad_s2: np.ndarray,
    amax: np.ndarray,
    jmax: np.ndarray,
) -> np.ndarray:
    """The flange's displacement (World axes, m) if every joint braked now, through the
    translational rows of the flange's Jacobian (:meth:`ArmModel.flange_jacobian_and_position`;
    6 rows or those 3): ``J[:3] @`` :func:`braking_displacement`."""
    dq = braking_displacement(v_rad_s, a_rad_s2, amax, jmax)
    return np.asarray(jacobian)[:3] @ np.array(dq)


def braking_displacement(
    v_rad_s: np.ndarray, a_rad_s2: np.ndarray, amax: np.ndarray, jmax: np.ndarray
) -> list[float]:
    """Each joint's travel (rad, signed along its speed) if it braked now.

    Per joint: its speed may first grow by ``a²/(2 jmax)`` while an acceleration along the
    motion is ramped down; from that peak ``v_p`` a jerk-limited stop covers at most
    ``v_p²/(2 amax) + 1.5·v_p·amax/jmax`` (the bound of
    :func:`rx90tui.arm.trajectory.braking_distance`, from the actual acceleration instead of
    the worst one, so that it vanishes at rest).
    """
    # Joint by joint in plain floats (every sample while moving).
    v = np.asarray(v_rad_s, dtype=float).tolist()
    a = np.asarray(a_rad_s2, dtype=float).tolist()
    amax_list = _per_joint(amax, len(v))
    jmax_list = _per_joint(jmax, len(v))
    dq = []
    for vj, aj, amax_j, jmax_j in zip(v, a, amax_list, jmax_list, strict=True):
        # The sign of the speed: 0 at rest (NaN stays NaN, as with np.sign).
        direction = 1.0 if vj > 0.0 else -1.0 if vj < 0.0 else vj * 0.0
        along = max(aj * direction, 0.0)
        v_peak = abs(vj) + along * along / (2.0 * jmax_j)
        dq.append(direction * (v_peak * v_peak / (2.0 * amax_j) + 1.5 * v_peak * amax_j / jmax_j))
    return dq


def stopping_bound_m(braking_rad: list[float], chain: FlangeChain) -> float:
    """A bound (m) of every component of :func:`stopping_displacement` for these joint
    travels, without the Jacobian: its column j's translational part is z_j × (p − o_j), no
    longer than the flange's farthest from joint j's axis, so ``|(J·dq)_i| ≤ ‖J·dq‖ ≤
    Σ_j reach_m[j]·|dq_j|`` (:meth:`FlangeChain.excursion_bound_m` of the travels), inflated
    for the rounding of the computed Jacobian and product (a few ulps). NaN travels give NaN
    (no bound)."""
    return chain.excursion_bound_m(braking_rad) * (1.0 + 1e-9) + 1e-12


def _per_joint(value: np.ndarray | float, n: int) -> list[float]:
    """A per-joint limit (an array of n, or one value for all) as n floats."""
    arr = np.asarray(value, dtype=float)
    if arr.shape == (n,):
        return arr.tolist()
    return np.broadcast_to(arr, (n,)).tolist()


def clamp_tool_target(
    target: Pose,
    tool_in_flange_m: np.ndarray,
    tool_rotation: np.ndarray,
    workspace: Workspace,
    guard_m: float,
    stopping_m: np.ndarray | Callable[[], np.ndarray] | None = None,
    stopping_bound_m: float | None = None,
) -> tuple[Pose, list[str], list[float]]:
    """Clamp a tool target so that its *flange* stays inside the workspace (see
    :func:`clamp_position`); the orientation is kept. ``tool_in_flange_m`` / ``tool_rotation``
    are the tool's offset in the flange frame. Returns the clamped target, the faces it was
    clamped at, and its flange's position (World, m, 3 floats: the path check starts there).

    ``stopping_m`` may be a function that computes it, with ``stopping_bound_m`` a bound of
    its components (:func:`stopping_bound_m`): a flange that much farther inside than the
    guard on every face is clamped by no stopping displacement within the bound (each face
    moves in by at most the bound), so the function is only called nearer the faces.
    """
    flange, offset = flange_of_tool_target(target, tool_in_flange_m, tool_rotation)
    if callable(stopping_m):
        clear = stopping_bound_m is not None and _inside(
            flange, workspace, guard_m + stopping_bound_m
        )
        stopping_m = None if clear else stopping_m()
    clamped, faces = _clamp_floats(flange, workspace, guard_m, stopping_m)
    if not faces:
        return target, faces, flange
    # The clamped position is finite (between finite bounds) and the rotation a validated
    # pose's: no need to check them again.
    tool = np.array([c + o for c, o in zip(clamped, offset, strict=True)])
    return Pose._trusted(tool, target.rotation), faces, clamped


def flange_of_tool_target(
    target: Pose, tool_in_flange_m: np.ndarray, tool_rotation: np.ndarray
) -> tuple[list[float], tuple[float, float, float]]:
    """The flange's position (World, m, 3 floats) for a tool at ``target``, and the tool's
    offset from it in World: ``R_target · R_toolᵀ · t_tool``."""
    # In floats (every sample): numpy's calls on 3-vectors cost more than the arithmetic.
    (t00, t01, t02), (t10, t11, t12), (t20, t21, t22) = np.asarray(tool_rotation).tolist()
    tx, ty, tz = np.asarray(tool_in_flange_m, dtype=float).tolist()
    kx = t00 * tx + t10 * ty + t20 * tz
    ky = t01 * tx + t11 * ty + t21 * tz
    kz = t02 * tx + t12 * ty + t22 * tz
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = target.rotation.tolist()
    offset = (
        r00 * kx + r01 * ky + r02 * kz,
        r10 * kx + r11 * ky + r12 * kz,
        r20 * kx + r21 * ky + r22 * kz,
    )
    px, py, pz = target.position_m.tolist()
    return [px - offset[0], py - offset[1], pz - offset[2]], offset


def path_inside_near_end(
    chain: FlangeChain,
    path: PlannedPath,
    workspace: Workspace,
    end_m: list[float],
    tolerance_m: float = 0.0,
) -> bool:
    """True when the flange provably stays inside the workspace along ``path`` (then
    :func:`path_faces` finds no face), from its position at the path's end, ``end_m``
    (World, m, within ``tolerance_m``, at least ``END_TOLERANCE_M``), without the one at its
    start: every setpoint's
    joints are within :meth:`PlannedPath.end_extent_rad` of the end's, so its flange is
    within :meth:`FlangeChain.excursion_bound_m` of the end's, and a flange that far inside
    every face never reaches one. False says nothing: ask :func:`path_faces`."""
    bound = chain.excursion_bound_m(path.end_extent_rad()) + max(tolerance_m, END_TOLERANCE_M)
    return _inside(end_m, workspace, bound)


#: How far (m) a flange position given as a path's end may be from the flange there, at
#: least: the IK's verified tolerance (1e-9 m and 1e-9 rad, at a tool within a metre), with
#: room (``FollowRules.end_tolerance_m`` adds the angle's share at a longer tool).
END_TOLERANCE_M = 1e-6


def _inside(p: list[float], workspace: Workspace, shrink_m: float) -> bool:
    """True when ``p`` (3 floats, m) is inside the workspace shrunk by ``shrink_m`` on every
    face (False for a NaN)."""
    lower, upper, _ = workspace._corners
    (x, y, z), (lx, ly, lz), (hx, hy, hz) = p, lower, upper
    return (
        lx + shrink_m <= x <= hx - shrink_m
        and ly + shrink_m <= y <= hy - shrink_m
        and lz + shrink_m <= z <= hz - shrink_m
    )


#: Pinocchio's axis-aligned revolute joints → the coordinates (u, w) their rotation turns:
#: u' = c·u − s·w, w' = s·u + c·w.
_ROTATED_PLANES = {"JointModelRZ": (0, 1), "JointModelRX": (1, 2), "JointModelRY": (2, 0)}


class FlangeChain:
    """The flange's position (World, m) for many joint vectors at once, from the model's chain.

    ``positions`` walks the chain from the flange back to the base with numpy over all the
    vectors at once: one call for a path of a few hundred setpoints costs about what three
    single Pinocchio forward kinematics do. ``reach_m[j]`` bounds the distance (m) from joint
    j's axis to the flange in any configuration (the lengths of the links after it, end to
    end), so that moving joint j by δ rad moves the flange by at most ``reach_m[j]·|δ|``, and
    any joint motion whose joints stay within ``extent`` rad of where they started moves the
    flange by at most ``reach_m · extent`` (:meth:`excursion_bound_m`).

    Raises ValueError when the chain is not six revolute joints about the axes of their
    frames, one after the other, or disagrees with the model's forward kinematics.
    """

    def __init__(self, model: ArmModel) -> None:
        pin_model = model.pinocchio_model
        flange = pin_model.frames[pin_model.getFrameId("flange")]
        n = pin_model.njoints - 1
        if flange.parentJoint != n or list(pin_model.parents)[1:] != list(range(n)):
            raise ValueError("the flange kinematics need a serial chain ending at the flange")
        self._planes: list[tuple[int, int]] = []
        self._rotations: list[np.ndarray] = []
        self._translations: list[np.ndarray] = []
        for j in range(1, n + 1):
            kind = pin_model.joints[j].shortname()
            if kind not in _ROTATED_PLANES:
                raise ValueError(f"joint {j} is a {kind}: the flange kinematics need RX/RY/RZ")
            self._planes.append(_ROTATED_PLANES[kind])
            placement = pin_model.jointPlacements[j]
            self._rotations.append(np.array(placement.rotation))
            self._translations.append(np.array(placement.translation))
        self._flange_m = np.array(flange.placement.translation)
        self._to_model = model.to_model
        # From joint j's origin (on its axis) to the flange: the links after it, end to end.
        lengths = [float(np.linalg.norm(t)) for t in self._translations[1:]]
        lengths.append(float(np.linalg.norm(self._flange_m)))
        self.reach_m = np.array([sum(lengths[j:]) for j in range(n)])
        self._reach_list: list[float] = self.reach_m.tolist()
        check = np.vstack([model.settings.start_pose_rad, np.linspace(-0.5, 0.7, n)])
        expected = np.array([model.flange_pose(q).position_m for q in check])
        if not np.allclose(self.positions(check), expected, rtol=0.0, atol=1e-9):
            raise ValueError("the flange kinematics disagree with the model's")

    def positions(self, q_user_rad: np.ndarray) -> np.ndarray:
        """The flange positions (k × 3, World, m) of k joint vectors (k × 6, rad, user)."""
        q = self._to_model(np.atleast_2d(np.asarray(q_user_rad, dtype=float)))
        p = np.broadcast_to(self._flange_m, (q.shape[0], 3))
        for j in range(q.shape[1] - 1, -1, -1):
            u, w = self._planes[j]
            c, s = np.cos(q[:, j]), np.sin(q[:, j])
            turned = p.copy()
            turned[:, u] = c * p[:, u] - s * p[:, w]
            turned[:, w] = s * p[:, u] + c * p[:, w]
            p = turned @ self._rotations[j].T + self._translations[j]
        return p

    def excursion_bound_m(self, extent_rad: np.ndarray) -> float:
        """How far (m) the flange can get from where it starts while each joint stays within
        ``extent_rad`` of its start: ``Σ reach_m[j]·extent[j]`` (one joint at a time, each
        turning the flange on a circle no larger than its reach)."""
        # In floats: six products cost less than numpy's calls on six values.
        extent = np.asarray(extent_rad, dtype=float).tolist()
        return sum(r * abs(e) for r, e in zip(self._reach_list, extent, strict=True))


def path_faces(
    chain: FlangeChain, path: PlannedPath, workspace: Workspace, start_m: np.ndarray
) -> list[str]:
    """The workspace faces the flange would cross along ``path`` (empty: it stays inside).

    Every setpoint of the path is checked — the very joint values the generator commands,
    one per control period — except when the whole path provably stays inside: the joints'
    exact extrema bound the flange's excursion from ``start_m`` (its position at the path's
    start, m) through :meth:`FlangeChain.excursion_bound_m`, and when that much room is left
    on every face, nothing needs computing. A face the flange already starts beyond (after a
    move order, the arm may rest outside the box) only bounds it where it starts: it may come
    in, never go farther out.
    """
    lower, upper, _ = workspace._corners
    start = np.asarray(start_m, dtype=float).tolist()
    lo = [min(b, p) for b, p in zip(lower, start, strict=True)]
    hi = [max(b, p) for b, p in zip(upper, start, strict=True)]
    bound = chain.excursion_bound_m(path.extent_rad())
    # (written out per axis: generator expressions cost more than the six comparisons)
    (x, y, z), (lx, ly, lz), (hx, hy, hz) = start, lo, hi
    if (
        x - bound >= lx
        and y - bound >= ly
        and z - bound >= lz
        and x + bound <= hx
        and y + bound <= hy
        and z + bound <= hz
    ):
        return []
    points = chain.positions(path.setpoints())
    below = (points < np.array(lo)).any(axis=0).tolist()
    above = (points > np.array(hi)).any(axis=0).tolist()
    floor = workspace.floor_z_m >= workspace.min_m[2]
    faces = []
    for i, axis in enumerate(AXES):
        if below[i]:
            faces.append(f"{axis} {'floor' if i == 2 and floor else 'min'}")
        if above[i]:
            faces.append(f"{axis} max")
    return faces


@dataclass(frozen=True)
class SingularityScale:
    """The verdict on a target's singularity: ``scale`` in [0, 1] of the step to take, and a
    ``status`` of ``"ok"``, ``"slowed"`` (approaching), ``"halted"`` (approaching past the
    hard threshold). Condition numbers are dimensionless (≥ 1, inf at a singularity);
    ``cond_now`` is nan when the verdict did not need it (a target within the slowdown
    threshold), and ``cond_target`` an upper bound of the target's when ``bounded``
    (:meth:`rx90tui.arm.model.ArmModel.condition_bound`)."""

    scale: float
    status: str
    cond_now: float
    cond_target: float
    bounded: bool = False


def singularity_scale(
    cond_now: float,
    cond_target: float,
    slow_cond: float,
    halt_cond: float,
    leaving_multiplier: float = 2.0,
) -> SingularityScale:
    """MoveIt Servo's rule on the Jacobian condition number.

    Approaching (``cond_target > cond_now``): scale 1 up to ``slow_cond``, linear to 0 at
    ``halt_cond``, 0 beyond. Leaving: the same with both thresholds × ``leaving_multiplier``,
    so that the arm leaves a singular region faster than it entered it.
    """
    approaching = cond_target > cond_now
    lo, hi = (
        (slow_cond, halt_cond)
        if approaching
        else (
            slow_cond * leaving_multiplier,
            halt_cond * leaving_multiplier,
        )
    )
    if not math.isfinite(cond_target) or cond_target >= hi:
        return SingularityScale(0.0, "halted", cond_now, cond_target)
    if cond_target <= lo:
        return SingularityScale(1.0, "ok", cond_now, cond_target)
    scale = (hi - cond_target) / (hi - lo)
    return SingularityScale(scale, "slowed", cond_now, cond_target)


__all__ = [
    "FlangeChain",
    "SingularityScale",
    "Workspace",
    "clamp_position",
    "clamp_tool_target",
    "flange_of_tool_target",
    "path_faces",
    "path_inside_near_end",
    "braking_displacement",
    "stopping_bound_m",
    "stopping_displacement",
    "joint_jump_reason",
    "jump_reason",
    "singularity_scale",
    "watchdog_expired",
]
