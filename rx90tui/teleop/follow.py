"""The follow step of teleoperation, as a pure function: a target tool pose → a joint setpoint.

:func:`follow_step` takes one mapped tool target (World) and decides, without changing
anything, what the arm should do about it:

workspace clamp (the flange stays in the box, with the stopping distance at the current speed)
→ at engagement, the first target must be within a jump of the tool → IK, nearest the previous
joint target → joint jump check (a configuration change is not followed) → skip a target equal
to the previous one → singularity scaling (MoveIt Servo's rule on the condition number) → proximity scaling
(MoveIt Servo's collision rule: the step shrinks linearly from the slowdown distance to a
hold at the stop distance, unless it moves away from the nearest obstacle) → the path check
(every setpoint the generator would command on its way to the joint setpoint keeps the
flange in the box and every body beyond the stop distance, else the arm keeps heading for
its previous target) → the joint setpoint to stream.

The verdict (:class:`FollowVerdict`) says which of these ended the step and why; the pipeline
(:mod:`rx90tui.teleop.pipeline`) turns it into holds, status, counters and the streamed target.

Joint values rad (user convention), positions m, condition numbers dimensionless.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from rx90tui.arm import ik
from rx90tui.arm.collision import PATH_TOLERANCE_M, CollisionModel, PathContact, Proximity
from rx90tui.arm.model import ArmModel, Conditioning, Pose
from rx90tui.arm.robot import JointState
from rx90tui.arm.trajectory import JointLimits, PlannedPath
from rx90tui.teleop import safety
from rx90tui.teleop.settings import TeleopSettings


class Step(enum.Enum):
    """Where the follow step ended."""

    STREAM = "stream"  # a joint setpoint to stream (``q_send``)
    SKIP = "skip"  # the solution is the previous joint target (within skip_tolerance_rad)
    UNREACHABLE = "unreachable"  # no joint solution for the clamped target
    JOINT_JUMP = "joint_jump"  # the solution is another arm configuration
    HALTED = "halted"  # a singularity ahead: no step in that direction
    OUTSIDE = "outside"  # the way to the solution leaves the workspace: not streamed
    TOO_FAR = "too_far"  # engagement: the first target is farther than a jump from the tool
    COLLISION = "collision"  # at the stop distance, or the way there comes closer: not streamed


#: Within this much (m) of the stop distance the arm counts as holding at it: the linear
#: slowdown only reaches the stop distance asymptotically.
HOLD_BAND_M = 0.001


@dataclass(frozen=True)
class FollowRules:
    """What the follow step needs that does not change while teleoperating.

    ``guard_m``, ``jump_max_m`` m; ``jump_max_rad``, ``joint_jump_max_rad``,
    ``skip_tolerance_rad`` rad; the singularity thresholds are the arm's
    (``model.settings.singular_slow_cond`` / ``singular_halt_cond``); ``tool_offset_m`` and
    ``tool_rotation`` the tool in the flange frame (the workspace bounds the flange);
    ``chain`` the flange's kinematics for the path check (of ``model``); ``collision`` the
    arm's and the scene's shapes (None: no proximity rule).
    """

    model: ArmModel
    limits: JointLimits
    workspace: safety.Workspace
    tool_offset_m: np.ndarray
    tool_rotation: np.ndarray
    guard_m: float
    jump_max_m: float
    jump_max_rad: float
    joint_jump_max_rad: float
    skip_tolerance_rad: float
    leaving_multiplier: float
    chain: safety.FlangeChain
    collision: CollisionModel | None = None
    #: Try the bounds before the exact computations (False: the exact ones every sample, the
    #: baseline ``bench/collision.py`` measures them against; the verdicts are the same).
    bounds: bool = True

    def __post_init__(self) -> None:
        # The singularity rule's shortcuts (a target within the slowdown threshold is taken
        # whole, approaching or leaving) hold for leaving thresholds at least the approaching.
        if not self.leaving_multiplier >= 1.0:
            raise ValueError(
                f"the singularity leaving multiplier must be at least 1, got {self.leaving_multiplier}"
            )

    @cached_property
    def end_tolerance_m(self) -> float:
        """How far (m) the clamped target's flange may be from the flange at the IK's solution:
        the IK's verified 1e-9 m and 1e-9 rad, the angle at the tool's length, with room."""
        return safety.END_TOLERANCE_M + 1e-9 * float(np.linalg.norm(self.tool_offset_m))

    @classmethod
    def from_settings(
        cls,
        settings: TeleopSettings,
        model: ArmModel,
        limits: JointLimits,
        collision: CollisionModel | None = None,
    ) -> FollowRules:
        """The rules of a ``[teleop]`` table for this arm (and its cell's scene)."""
        return cls(
            model=model,
            limits=limits,
            workspace=safety.Workspace(
                settings.workspace_min_m, settings.workspace_max_m, settings.floor_z_m
            ),
            tool_offset_m=np.asarray(model.tool_in_flange.translation, dtype=float),
            tool_rotation=np.asarray(model.tool_in_flange.rotation, dtype=float),
            guard_m=settings.workspace_guard_m,
            jump_max_m=settings.jump_max_m,
            jump_max_rad=math.radians(settings.jump_max_deg),
            joint_jump_max_rad=math.radians(settings.joint_jump_max_deg),
            skip_tolerance_rad=settings.skip_tolerance_rad,
            leaving_multiplier=settings.singular_leaving_multiplier,
            chain=safety.FlangeChain(model),
            collision=collision,
        )


@dataclass(frozen=True)
class FollowVerdict:
    """What one follow step decided.

    ``target`` is the tool target after the workspace clamp (World), ``faces`` the workspace
    faces it was held at (empty: not clamped). ``reason`` says why the step ended short of
    streaming (for a hold or a note); ``out_of_range`` tells, for :attr:`Step.UNREACHABLE`,
    that a solution exists outside the joint ranges. For :attr:`Step.STREAM`: ``q_send`` is
    the joint setpoint (rad), ``singularity`` the scaling applied, and ``cond_next`` the
    condition number to take as the arm's "now" on the next step (nan: compute it then, at
    the arm's setpoint; None: not computed, the bound sufficed: compute it then, at this
    ``q_send``, the pose the arm heads for).
    ``proximity`` is the nearest pair at the arm's setpoint now (None: no collision model),
    ``proximity_scale`` the fraction of the step kept for it (1: not slowed).
    ``conditioning`` is the last exact decomposition (this step's, or the ``anchor`` it was
    given), to give the next step as its anchor.
    """

    step: Step
    target: Pose
    faces: tuple[str, ...] = ()
    reason: str = ""
    out_of_range: bool = False
    q_send: np.ndarray | None = None
    singularity: safety.SingularityScale | None = None
    cond_next: float | None = math.nan
    proximity: Proximity | None = None
    proximity_scale: float = 1.0
    conditioning: Conditioning | None = None


#: What the streamer would command towards a joint setpoint (rad) from the arm's state now
#: (``MotionController.preview_stream`` with the streamer's joint margin).
PathPlanner = Callable[[np.ndarray], PlannedPath]


def follow_step(
    rules: FollowRules,
    target: Pose,
    q_previous_rad: np.ndarray,
    commanded: JointState,
    cond_now: float | None = math.nan,
    engaged_from: Pose | None = None,
    plan: PathPlanner | None = None,
    anchor: Conditioning | None = None,
) -> FollowVerdict:
    """Decide what to do about one tool ``target`` (World); see the module docstring.

    ``q_previous_rad`` is the joint target last streamed (the IK stays nearest to it);
    ``commanded`` the motion controller's current setpoint; ``cond_now`` the condition number
    of the pose the arm heads for, when the previous step knew it (the previous verdict's
    ``cond_next``: nan, computed here at ``commanded``; None, at ``q_previous_rad``).
    ``engaged_from`` is the tool's pose at engagement, for the first target only: a clamped
    target farther than a jump from it ends the step (:attr:`Step.TOO_FAR`). ``plan`` gives
    the setpoints the generator would command towards the joint setpoint; when one of them
    puts the flange outside the workspace the step ends (:attr:`Step.OUTSIDE`, the faces
    added to ``faces``). None skips that check (a caller that streams nothing). ``anchor``
    is the previous step's :attr:`FollowVerdict.conditioning`: near it, a bound of the
    target's condition number may clear the singularity rule without a decomposition
    (the same verdict, see :func:`_scale_for_singularity`).
    """
    model, limits = rules.model, rules.limits
    stopping = None
    stopping_bound = None
    start_m = None  # the flange at the commanded joints, when the Jacobian's FK gives it
    if any(commanded.v.tolist()):  # (NaN counts as moving, as with ndarray.any)
        braking = safety.braking_displacement(commanded.v, commanded.a, limits.amax, limits.jmax)
        if rules.bounds:
            stopping_bound = safety.stopping_bound_m(braking, rules.chain)

        def stopping() -> np.ndarray:
            # Only near a face of the workspace (see clamp_tool_target): the flange's
            # Jacobian here, as the box bounds the flange.
            nonlocal start_m
            jacobian, start_m = model.flange_jacobian_and_position(commanded.q)
            return jacobian @ np.array(braking)

    clamped, faces_list, clamped_flange = safety.clamp_tool_target(
        target,
        rules.tool_offset_m,
        rules.tool_rotation,
        rules.workspace,
        rules.guard_m,
        stopping,
        stopping_bound,
    )
    faces = tuple(faces_list)
    if engaged_from is not None:
        too_far = safety.jump_reason(engaged_from, clamped, rules.jump_max_m, rules.jump_max_rad)
        if too_far is not None:
            return FollowVerdict(Step.TOO_FAR, clamped, faces, too_far)
    try:
        q_solution = ik.solve_nearest(model, clamped, q_previous_rad, check_singular=False)
    except ik.IKError as error:
        out_of_range = isinstance(error, ik.OutOfRange)
        return FollowVerdict(Step.UNREACHABLE, clamped, faces, error.reason, out_of_range)
    joint_jump = safety.joint_jump_reason(q_previous_rad, q_solution, rules.joint_jump_max_rad)
    if joint_jump is not None:
        return FollowVerdict(Step.JOINT_JUMP, clamped, faces, joint_jump)
    # (the largest joint change in floats: numpy's reduction costs more on six values)
    change = max(
        abs(a - b) for a, b in zip(q_solution.tolist(), q_previous_rad.tolist(), strict=True)
    )
    if change <= rules.skip_tolerance_rad:
        return FollowVerdict(Step.SKIP, clamped, faces)
    verdict = _scale_for_singularity(
        rules, clamped, faces, q_solution, commanded.q, cond_now, anchor, q_previous_rad
    )
    if verdict.step is Step.STREAM and rules.collision is not None:
        verdict = _scale_for_proximity(rules.collision, verdict, commanded.q)
    if plan is None or verdict.step is not Step.STREAM:
        return verdict
    assert verdict.q_send is not None
    path = plan(verdict.q_send)
    if start_m is not None and path.start_rad.tolist() != commanded.q.tolist():
        start_m = None  # a path from another state (the planner's own)
    # The IK's own solution, not slowed, is where the path ends (unless clamped for a joint
    # range): the clamped target's flange is there, within the IK's verified tolerance.
    ends_at_target = (
        rules.bounds
        and verdict.q_send is q_solution
        and path.end_rad.tolist() == q_solution.tolist()
    )
    return _check_path(rules, verdict, path, start_m, clamped_flange if ends_at_target else None)


def _scale_for_proximity(
    collision: CollisionModel, verdict: FollowVerdict, q_now: np.ndarray
) -> FollowVerdict:
    """MoveIt Servo's collision rule on a streamed step: a step that brings the nearest pair
    closer is scaled by :meth:`CollisionModel.speed_scale` of the distance now (1 beyond the
    slowdown distance, 0 at the stop distance, where the arm holds); a step that moves away
    is taken whole, so the operator backs out without clearing anything."""
    assert verdict.q_send is not None
    now = collision.proximity(q_now)
    # Beyond the slowdown distance the step is whole whatever it does: no need to know
    # where it leads (the query ahead is the costly one; the one now is the control cycle's).
    if (
        now.distance_m >= collision.slowdown_m
        or collision.proximity(verdict.q_send).distance_m >= now.distance_m
    ):
        # replace(verdict, proximity=now), field by field: dataclasses.replace costs several
        # times the constructor, and this is every streamed sample's
        v = verdict
        return FollowVerdict(
            step=v.step, target=v.target, faces=v.faces, reason=v.reason,
            out_of_range=v.out_of_range, q_send=v.q_send, singularity=v.singularity,
            cond_next=v.cond_next, proximity=now, proximity_scale=v.proximity_scale,
            conditioning=v.conditioning,
        )  # fmt: skip
    if now.distance_m <= collision.stop_m + HOLD_BAND_M:
        why = (
            f"holding at the stop distance: {now.describe()} "
            f"(stop at {collision.stop_m * 1e3:.0f} mm); move away to go on"
        )
        return replace(verdict, step=Step.COLLISION, reason=why, proximity=now, proximity_scale=0.0)
    scale = collision.speed_scale(now.distance_m)
    q_send = q_now + scale * (verdict.q_send - q_now)
    return replace(verdict, q_send=q_send, proximity=now, proximity_scale=scale, cond_next=math.nan)


def _check_path(
    rules: FollowRules,
    verdict: FollowVerdict,
    path: PlannedPath,
    start_m: np.ndarray | None = None,
    end_m: list[float] | None = None,
) -> FollowVerdict:
    """The path checks: the streamed step's verdict, :attr:`Step.OUTSIDE` (workspace) or
    :attr:`Step.COLLISION` (too close to the scene or to the arm itself). ``start_m``: the
    flange at the path's start, when known; ``end_m``: the flange at its end, when known
    (then a flange far enough inside there needs no position at the start:
    :func:`safety.path_inside_near_end`).

    The workspace clamp bounds the target, not the way there: from a moving state the joints'
    profiles overshoot and the flange bulges off the line, while "the flange never leaves the
    box" is a property of every setpoint commanded. Refusing the target keeps the generator on
    its previous trajectory, which passed this check when it was streamed (the first, from
    rest): by induction, every setpoint of the stream stays inside.
    """
    if (
        start_m is None
        and end_m is not None
        and safety.path_inside_near_end(
            rules.chain, path, rules.workspace, end_m, rules.end_tolerance_m
        )
    ):
        crossed: list[str] = []
    else:
        if start_m is None:  # (else the flange at the path's start, known already)
            start_m = rules.model.flange_position(path.start_rad)
        crossed = safety.path_faces(rules.chain, path, rules.workspace, start_m)
    if not crossed:
        return _check_clearance(rules, verdict, path)
    faces = verdict.faces + tuple(f for f in crossed if f not in verdict.faces)
    why = (
        f"the way to this target from the arm's motion would take the flange past the "
        f"workspace ({', '.join(crossed)}): the arm keeps to its previous target"
    )
    return FollowVerdict(Step.OUTSIDE, verdict.target, faces, why)


def _check_clearance(
    rules: FollowRules, verdict: FollowVerdict, path: PlannedPath
) -> FollowVerdict:
    """The collision path check: every setpoint on the way to the target keeps the stop
    distance (or, for an arm already closer, its distance now), by the bound of
    :meth:`CollisionModel.check_path`; else the arm keeps to its previous target, which passed
    this check when it was streamed: by induction no streamed setpoint comes closer."""
    collision = rules.collision
    if collision is None:
        return verdict
    now = verdict.proximity or collision.proximity(path.start_rad)
    contact = path_contact(collision, path, now)
    if contact is None:
        return verdict
    why = (
        f"the way to this target comes too close: {contact.proximity.describe()} "
        f"(stop at {collision.stop_m * 1e3:.0f} mm): the arm keeps to its previous target"
    )
    return replace(verdict, step=Step.COLLISION, reason=why, proximity=now)


def path_contact(
    collision: CollisionModel, path: PlannedPath, now: Proximity | None = None
) -> PathContact | None:
    """Where the generator's ``path`` comes closer than the stop distance (or, for an arm
    already closer, than it is now: ``now`` is the nearest pair at its start), or None."""
    if now is None:
        now = collision.proximity(path.start_rad)
    floor = min(collision.stop_m, now.distance_m - PATH_TOLERANCE_M)
    # Far from everything (the common case) one bound clears the whole path: no body can
    # move more than the sweep bound from where it is, so no pair closes by more than twice
    # that (Ruckig's exact position extrema give each joint's extent). Near something, the
    # same bound pair by pair (each pair's bodies' own reach) mostly still clears it: the
    # nearest pair is then often a body that the path hardly moves (the shoulder over the
    # table). Sampling is left for the paths neither bound clears.
    extent = path.extent_rad()
    if now.distance_m - 2.0 * collision.sweep_bound_m(extent) >= floor:
        return None
    if collision.pairs_clear(path.start_rad, extent, floor):
        return None
    contact, _ = collision.check_path(
        path.trajectory.at_time, path.duration, floor_m=floor, capped=False, start=now
    )
    return contact


def clearance_breached(collision: CollisionModel | None, path: PlannedPath) -> bool:
    """True when ``path`` (a stop, say) would come closer than the stop distance."""
    return collision is not None and path_contact(collision, path) is not None


def _scale_for_singularity(
    rules: FollowRules,
    clamped: Pose,
    faces: tuple[str, ...],
    q_solution: np.ndarray,
    q_now: np.ndarray,
    cond_now: float | None,
    anchor: Conditioning | None = None,
    q_previous: np.ndarray | None = None,
) -> FollowVerdict:
    """The last part of the step: MoveIt Servo's singularity scaling of the step to take.

    MoveIt Servo's rule (:func:`safety.singularity_scale`) takes the whole step whenever the
    target's condition number is at most the slowdown threshold, approaching or leaving (the
    leaving thresholds are the approaching ones × a multiplier ≥ 1): the condition number
    "now" only matters above it, and is only computed then. Below it the exact value is not
    needed either: when :meth:`ArmModel.condition_bound` from the ``anchor`` (the last
    decomposition, a few samples back) is within the threshold, the exact one is too, and
    the verdict is the one the decomposition would give. The wrist band is checked exactly
    every time. Such a step leaves its own condition number unknown (``cond_next`` None):
    the next step computes it at ``q_previous`` (this step's target) if it needs it, the
    value this step would have handed on.
    """
    model = rules.model
    arm = model.settings

    def whole_step(cond_target: float, conditioning: Conditioning | None) -> FollowVerdict:
        # the target within the slowdown threshold: the whole step (cond_target an upper
        # bound when it is not the decomposition's, and then not handed on)
        bounded = conditioning is anchor and anchor is not None
        known = math.nan if cond_now is None else cond_now
        return FollowVerdict(
            Step.STREAM,
            clamped,
            faces,
            q_send=q_solution,
            singularity=safety.SingularityScale(1.0, "ok", known, cond_target, bounded=bounded),
            cond_next=None if bounded else cond_target,
            conditioning=conditioning,
        )

    wrist = singular_reason(model, q_solution, wrist_only=True) is not None
    if anchor is not None and rules.bounds and not wrist:
        bound = model.condition_bound(anchor, q_solution)
        if bound <= arm.singular_slow_cond:
            return whole_step(bound, anchor)
    decomposed = None if wrist else model.conditioning(q_solution)
    cond_target = math.inf if decomposed is None else decomposed.condition
    conditioning = anchor if decomposed is None else decomposed
    if cond_target <= arm.singular_slow_cond:
        assert decomposed is not None  # (inside the wrist band the target is at inf)
        return whole_step(cond_target, decomposed)
    # "Now": the arm heads for the previous target, whose condition number the previous step
    # computed (one SVD a sample instead of two).
    if cond_now is None:  # the previous step's target, bounded: its value, computed now
        cond_now = condition_with_wrist(model, q_now if q_previous is None else q_previous)
    elif not math.isfinite(cond_now):
        cond_now = model.condition_number(q_now)
    verdict = safety.singularity_scale(
        cond_now,
        cond_target,
        arm.singular_slow_cond,
        arm.singular_halt_cond,
        rules.leaving_multiplier,
    )
    if verdict.status == "halted":
        why = (
            f"halted before a singularity: condition number {verdict.cond_target:.1f} ahead "
            f"(halt at {arm.singular_halt_cond:g})"
        )
        return FollowVerdict(
            Step.HALTED, clamped, faces, why, singularity=verdict, conditioning=conditioning
        )
    # Slowing: a step of the scaled fraction of the way from the arm to the solution.
    slowed = verdict.scale < 1.0
    q_send = q_now + verdict.scale * (q_solution - q_now) if slowed else q_solution
    return FollowVerdict(
        Step.STREAM,
        clamped,
        faces,
        q_send=q_send,
        singularity=verdict,
        cond_next=math.nan if slowed else cond_target,
        conditioning=conditioning,
    )


def condition_with_wrist(model: ArmModel, q_rad: np.ndarray) -> float:
    """The Jacobian's condition number, infinite inside the wrist band (|J5| <
    ``wrist_singular_deg``), where the condition number alone understates the danger."""
    if singular_reason(model, q_rad, wrist_only=True) is not None:
        return math.inf
    return model.condition_number(q_rad)


def singular_reason(model: ArmModel, q_rad: np.ndarray, wrist_only: bool = False) -> str | None:
    """Why the pose ``q_rad`` is singular (wrist band, or condition number at the halt
    threshold; the wrist only when ``wrist_only``), or None."""
    arm = model.settings
    sign, offset = model.joint_conventions[4][:2]
    j5_deg = math.degrees(sign * float(q_rad[4]) + offset)  # (model.to_model's, in a float)
    if abs(j5_deg) < arm.wrist_singular_deg:
        return f"wrist singular (J5 = {j5_deg:.2f}°)"
    if wrist_only:
        return None
    cond = model.condition_number(q_rad)
    if cond >= arm.singular_halt_cond:
        return f"singular pose (condition number {cond:.1f} ≥ {arm.singular_halt_cond:g})"
    return None


__all__ = [
    "FollowRules",
    "clearance_breached",
    "path_contact",
    "FollowVerdict",
    "Step",
    "condition_with_wrist",
    "follow_step",
    "singular_reason",
]
