"""Cartesian straight-line moves (``ArtCart`` = 1), timed with Ruckig on a path variable.

Ruckig's community edition plans joint profiles only, so a straight line is built here:

1. the tool's path is parameterised by ``s`` in [0, 1]: position on the straight segment,
   orientation by slerp (``R(s) = R0·exp(s·log(R0ᵀR1))``);
2. the path is sampled (every few mm and degrees, refined wherever the joints move more
   than a couple of degrees between samples) and each sample is solved by IK nearest the
   previous one, so the joint path is continuous. A line that is unreachable, leaves a joint
   range, needs a configuration change (a jump between samples) or comes near a singularity
   (condition number above ``singular_halt_cond``) is refused before anything moves;
3. the joint samples are joined by a cubic spline ``q(s)`` (C², so joint speeds and
   accelerations are continuous), whose derivative bounds are exact per spline piece;
4. ``s(t)`` is a rest-to-rest 1-DoF Ruckig profile whose speed, acceleration and jerk limits
   are chosen through the chain rule (``q̇ = q'ṡ``, ``q̈ = q''ṡ² + q's̈``,
   ``q⃛ = q'''ṡ³ + 3q''ṡs̈ + q's⃛``) so that no joint can exceed VMAX, AMAX or JMAX.

Units: joints rad (user convention), positions m, times s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import ruckig

from rx90tui.arm import ik
from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.rotations import rotation_angle_between
from rx90tui.arm.trajectory import (
    JointLimits,
    MoveRejected,
    PlannerFailure,
    _as_vector,
    _check_in_range,
    _with_jerk_nudges,
)

#: IK for one sample: (model, target tool pose in World, joints to stay nearest, rad) -> rad.
IKSolve = Callable[[ArmModel, Pose, np.ndarray], np.ndarray]

# Lines shorter than this (m) and turning less than this (rad) are no motion at all.
_NULL_LENGTH_M = 1e-9
_NULL_ANGLE_RAD = 1e-9


MIN_STEPS = 4  # path samples of the shortest line


@dataclass(frozen=True)
class CubicJointPath:
    """A cubic spline ``q(s)`` through joint samples ``q_knots[k]`` at ``s_knots[k]``.

    ``second_derivatives[k]`` is ``q''`` at knot ``k`` (the spline's moments).
    """

    s_knots: np.ndarray
    q_knots: np.ndarray
    second_derivatives: np.ndarray

    @classmethod
    def through(cls, s_knots: np.ndarray, q_knots: np.ndarray) -> CubicJointPath:
        """The C² cubic spline through the samples, with parabolic run-out at both ends."""
        s = np.asarray(s_knots, dtype=float)
        y = np.asarray(q_knots, dtype=float)
        n = len(s) - 1
        moments = np.zeros_like(y)
        if n >= 2:
            h = np.diff(s)
            slope = np.diff(y, axis=0) / h[:, None]
            rhs = 6.0 * (slope[1:] - slope[:-1])
            diag = 2.0 * (h[:-1] + h[1:])
            # Parabolic run-out (equal q'' at the two knots of each end): a natural spline's
            # zero q'' at the ends would bend the path sharply there and inflate its jerk.
            diag[0] += h[0]
            diag[-1] += h[-1]
            # Thomas algorithm on the tridiagonal system, all joints at once.
            m = n - 1
            c_prime = np.zeros(m)
            d_prime = np.zeros((m, y.shape[1]))
            c_prime[0] = h[1] / diag[0] if m > 1 else 0.0
            d_prime[0] = rhs[0] / diag[0]
            for i in range(1, m):
                denom = diag[i] - h[i] * c_prime[i - 1]
                c_prime[i] = h[i + 1] / denom if i < m - 1 else 0.0
                d_prime[i] = (rhs[i] - h[i] * d_prime[i - 1]) / denom
            inner = np.zeros((m, y.shape[1]))
            inner[-1] = d_prime[-1]
            for i in range(m - 2, -1, -1):
                inner[i] = d_prime[i] - c_prime[i] * inner[i + 1]
            moments[1:-1] = inner
            moments[0] = moments[1]
            moments[-1] = moments[-2]
        return cls(s, y, moments)

    def _piece(self, s: float) -> tuple[int, float, float]:
        k = int(
            np.clip(np.searchsorted(self.s_knots, s, side="right") - 1, 0, len(self.s_knots) - 2)
        )
        h = float(self.s_knots[k + 1] - self.s_knots[k])
        return k, float(s - self.s_knots[k]), h

    def _coefficients(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Per piece: h, and q = a + b·t + c·t² + d·t³ with t = s − s_k."""
        h = np.diff(self.s_knots)[:, None]
        y, mom = self.q_knots, self.second_derivatives
        a = y[:-1]
        b = (y[1:] - y[:-1]) / h - h * (2.0 * mom[:-1] + mom[1:]) / 6.0
        c = mom[:-1] / 2.0
        d = (mom[1:] - mom[:-1]) / (6.0 * h)
        return h, a, b, c, d

    def evaluate(self, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q, q', q'')`` at path parameter ``s`` (rad, rad per unit s, rad per unit s²)."""
        k, t, h = self._piece(s)
        y0, y1 = self.q_knots[k], self.q_knots[k + 1]
        m0, m1 = self.second_derivatives[k], self.second_derivatives[k + 1]
        b = (y1 - y0) / h - h * (2.0 * m0 + m1) / 6.0
        d3 = (m1 - m0) / h
        q = y0 + b * t + m0 * t * t / 2.0 + d3 * t**3 / 6.0
        dq = b + m0 * t + d3 * t * t / 2.0
        ddq = m0 + d3 * t
        return q, dq, ddq

    def derivative_bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per joint, the exact maxima over s of ``|q'|``, ``|q''|``, ``|q'''|``."""
        h, _, b, c, d = self._coefficients()
        # q' = b + 2c t + 3d t² is largest at a piece's ends or at its vertex (q'' = 0).
        dq_end = b + 2.0 * c * h + 3.0 * d * h * h
        with np.errstate(divide="ignore", invalid="ignore"):
            t_vertex = np.where(d != 0.0, -c / (3.0 * d), -1.0)
        inside = (t_vertex > 0.0) & (t_vertex < h)
        t_v = np.where(inside, t_vertex, 0.0)
        dq_vertex = np.where(inside, b + 2.0 * c * t_v + 3.0 * d * t_v * t_v, 0.0)
        dq_max = np.max(np.abs(np.concatenate([b, dq_end, dq_vertex])), axis=0)
        ddq_max = np.max(np.abs(self.second_derivatives), axis=0)
        dddq_max = np.max(np.abs(6.0 * d), axis=0)
        return dq_max, ddq_max, dddq_max

    def position_extrema(self) -> tuple[np.ndarray, np.ndarray]:
        """Per joint, the exact minimum and maximum of ``q(s)`` over the whole path (rad)."""
        h, a, b, c, d = self._coefficients()
        candidates = [self.q_knots]
        # Roots of q' = 3d t² + 2c t + b inside each piece.
        qa, qb, qc = 3.0 * d, 2.0 * c, b
        disc = qb * qb - 4.0 * qa * qc
        sqrt_disc = np.sqrt(np.maximum(disc, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            quad = np.abs(qa) > 1e-300
            roots = [
                np.where(quad, (-qb + sqrt_disc) / (2.0 * qa), -qc / qb),
                np.where(quad, (-qb - sqrt_disc) / (2.0 * qa), -qc / qb),
            ]
        for t in roots:
            ok = np.isfinite(t) & (t > 0.0) & (t < h) & (disc >= 0.0)
            t_ok = np.where(ok, t, 0.0)
            value = a + b * t_ok + c * t_ok**2 + d * t_ok**3
            candidates.append(np.where(ok, value, a))
        stacked = np.concatenate(candidates)
        return np.min(stacked, axis=0), np.max(stacked, axis=0)


@dataclass(frozen=True)
class CartesianPlan:
    """A straight-line move of the tool, executed in joint space.

    ``duration`` (s) is what the move takes; ``requested_duration`` the operator's ``tps``;
    ``slowed`` is true when the joint limits needed longer. ``target`` is the final joints
    (rad), ``target_pose`` the final tool pose in World.
    """

    path: CubicJointPath
    s_profile: ruckig.Trajectory | None
    start: np.ndarray
    target: np.ndarray
    target_pose: Pose
    requested_duration: float
    path_length_m: float
    path_angle_rad: float

    @property
    def duration(self) -> float:
        if self.s_profile is None:
            return self.requested_duration
        return float(self.s_profile.duration)

    @property
    def slowed(self) -> bool:
        return self.duration > self.requested_duration * (1.0 + 1e-9) + 1e-12

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Joint position, velocity, acceleration at ``t_s`` seconds into the move (clamped)."""
        if self.s_profile is None or t_s >= self.duration:
            zeros = np.zeros_like(self.target)
            return self.target.copy(), zeros, zeros.copy()
        s_pos, s_vel, s_acc = self.s_profile.at_time(max(0.0, t_s))
        s, sd, sdd = s_pos[0], s_vel[0], s_acc[0]
        q, dq, ddq = self.path.evaluate(s)
        return q, dq * sd, ddq * sd * sd + dq * sdd


def _slerp_pose(start: Pose, target: Pose) -> Callable[[float], Pose]:
    """The tool pose at path parameter s: straight line in position, slerp in orientation."""
    rotation_step = pin.log3(start.rotation.T @ target.rotation)
    delta = target.position_m - start.position_m

    def pose_at(s: float) -> Pose:
        rotation = start.rotation @ pin.exp3(s * rotation_step)
        return Pose(start.position_m + s * delta, rotation)

    return pose_at


def plan_cartesian_move(
    model: ArmModel,
    q0_rad: np.ndarray,
    target_pose: Pose,
    min_duration_s: float,
    limits: JointLimits,
    ik_solve: IKSolve,
    *,
    singular_halt_cond: float | None = None,
    position_step_m: float = 0.005,
    angle_step_rad: float = math.radians(2.0),
    joint_step_rad: float = math.radians(2.0),
) -> CartesianPlan:
    """Plan a straight line of the tool from rest at ``q0_rad`` to ``target_pose`` (World).

    ``min_duration_s`` is the minimum duration (the move is slowed when the joints need
    longer). Raises :class:`MoveRejected` — before anything moves — for a non-positive
    duration, a line that is unreachable, leaves a joint range, crosses a singularity
    (condition number above ``singular_halt_cond``, default the model's settings) or would
    need a configuration change on the way.
    """
    q0 = _as_vector("start position", q0_rad, limits.dofs)
    if not np.isfinite(min_duration_s) or min_duration_s <= 0.0:
        raise MoveRejected(f"duration must be a positive number of seconds, got {min_duration_s}")
    _check_in_range("start position", q0, limits)
    halt_cond = (
        model.settings.singular_halt_cond if singular_halt_cond is None else singular_halt_cond
    )

    start_pose = model.fk(q0)
    length_m = float(np.linalg.norm(target_pose.position_m - start_pose.position_m))
    angle_rad = rotation_angle_between(start_pose.rotation, target_pose.rotation)
    if length_m < _NULL_LENGTH_M and angle_rad < _NULL_ANGLE_RAD:
        path = CubicJointPath.through(np.array([0.0, 1.0]), np.vstack([q0, q0]))
        return CartesianPlan(
            path, None, q0, q0.copy(), target_pose, float(min_duration_s), length_m, angle_rad
        )

    # The target first, for a clear reason when it is the target itself that cannot be had
    # (on the way there, an unreachable target shows up as the stretched-arm singularity).
    _check_line_target(model, target_pose, q0, ik_solve)
    solve = _line_solver(model, _slerp_pose(start_pose, target_pose), limits, ik_solve, halt_cond)
    # The start joints are the arm's own: the line starts exactly where the arm is.
    solve(0.0, q0)
    # at least MIN_STEPS knots, so that a line shorter than one step is still straight (the
    # joint spline through two knots alone strays ~10 µm from a 5 mm line)
    n_steps = max(
        MIN_STEPS, math.ceil(length_m / position_step_m), math.ceil(angle_rad / angle_step_rad)
    )
    s_knots, q_knots = _sample_line(solve, q0, n_steps, joint_step_rad, limits)
    path = CubicJointPath.through(s_knots, q_knots)
    lo, hi = path.position_extrema()
    _check_in_range("the joint path between samples (lowest)", lo, limits)
    _check_in_range("the joint path between samples (highest)", hi, limits)

    profile = _time_path(path, min_duration_s, limits)
    return CartesianPlan(
        path,
        profile,
        q0,
        q_knots[-1].copy(),
        target_pose,
        float(min_duration_s),
        length_m,
        angle_rad,
    )


def _check_line_target(
    model: ArmModel, target_pose: Pose, q0: np.ndarray, ik_solve: IKSolve
) -> None:
    """MoveRejected, naming why, when the line's target pose has no usable joint solution."""
    try:
        ik_solve(model, target_pose, q0)
    except ik.NearSingular as error:
        raise MoveRejected(f"the line's target pose is singular: {error.reason}") from None
    except ik.OutOfRange as error:
        raise MoveRejected(
            f"the line's target pose is outside the joint ranges: {error.reason}"
        ) from None
    except ik.IKError as error:
        raise MoveRejected(f"the line's target pose is unreachable: {error.reason}") from None


def _line_solver(
    model: ArmModel,
    pose_at: Callable[[float], Pose],
    limits: JointLimits,
    ik_solve: IKSolve,
    halt_cond: float,
) -> Callable[[float, np.ndarray], np.ndarray]:
    """IK of the line's pose at ``s``, nearest ``q_near``: MoveRejected (saying where on the
    line) when it is unreachable, leaves a joint range or comes near a singularity."""

    def solve(s: float, q_near: np.ndarray) -> np.ndarray:
        pose = pose_at(s)
        where = (
            f"at {100.0 * s:.1f}% of the line, x y z = "
            + " ".join(f"{v:.4f}" for v in pose.position_m)
            + " m"
        )
        try:
            q = np.asarray(ik_solve(model, pose, q_near), dtype=float)
        except ik.NearSingular as error:
            raise MoveRejected(f"the line crosses a singularity {where}: {error.reason}") from None
        except ik.OutOfRange as error:
            raise MoveRejected(f"the line leaves a joint range {where}: {error.reason}") from None
        except ik.IKError as error:
            raise MoveRejected(f"the line is unreachable {where}: {error.reason}") from None
        if np.any(limits.out_of_range(q)):
            raise MoveRejected(f"the line leaves a joint range {where}")
        cond = model.condition_number(q)
        if not cond <= halt_cond:
            raise MoveRejected(
                f"the line crosses a singularity {where} (condition number {cond:.1f} > {halt_cond:g})"
            )
        return q

    return solve


def _sample_line(
    solve: Callable[[float, np.ndarray], np.ndarray],
    q0: np.ndarray,
    n_steps: int,
    joint_step_rad: float,
    limits: JointLimits,
) -> tuple[np.ndarray, np.ndarray]:
    """The path knots ``(s, q)``: ``n_steps`` even steps of s, each refined (:func:`_refine`)
    until no joint moves more than ``joint_step_rad`` between two knots."""
    s_samples = [0.0]
    q_samples = [q0]
    for k in range(1, n_steps + 1):
        s_k = k / n_steps
        s_prev, q_prev = s_samples[-1], q_samples[-1]
        _refine(
            solve,
            s_prev,
            q_prev,
            s_k,
            solve(s_k, q_prev),
            joint_step_rad,
            limits,
            s_samples,
            q_samples,
        )
    return np.array(s_samples), np.vstack(q_samples)


def _refine(
    solve: Callable[[float, np.ndarray], np.ndarray],
    s_a: float,
    q_a: np.ndarray,
    s_b: float,
    q_b: np.ndarray,
    joint_step_rad: float,
    limits: JointLimits,
    s_out: list[float],
    q_out: list[np.ndarray],
) -> None:
    """Append samples on (s_a, s_b] until no joint moves more than ``joint_step_rad`` between
    two of them; a step that does not shrink when halved is a jump (configuration change)."""
    stack = [(s_b, q_b)]
    while stack:
        s_next, q_next = stack[-1]
        step = float(np.max(np.abs(q_next - q_a)))
        if step <= joint_step_rad:
            stack.pop()
            s_out.append(s_next)
            q_out.append(q_next)
            s_a, q_a = s_next, q_next
            continue
        if s_next - s_a < 1e-6:
            joint = int(np.argmax(np.abs(q_next - q_a)))
            # The nearest IK solution switches branch where the current one leaves a range.
            near_bound = (q_a - limits.q_min < 2.0 * joint_step_rad) | (
                limits.q_max - q_a < 2.0 * joint_step_rad
            )
            if np.any(near_bound):
                j = int(np.argmax(near_bound))
                raise MoveRejected(
                    f"the line leaves the joint range of J{j + 1} ({math.degrees(q_a[j]):.1f}°, "
                    f"at its bound) at {100.0 * s_a:.2f}% of the line"
                )
            raise MoveRejected(
                f"the line needs a configuration change: J{joint + 1} jumps by "
                f"{math.degrees(step):.1f}° at {100.0 * s_a:.2f}% of the line"
            )
        s_mid = 0.5 * (s_a + s_next)
        stack.append((s_mid, solve(s_mid, q_a)))


def _time_path(
    path: CubicJointPath, min_duration_s: float, limits: JointLimits
) -> ruckig.Trajectory:
    """A rest-to-rest Ruckig profile of s from 0 to 1 whose joint images respect the limits.

    Each joint's acceleration budget is split in halves between the ``q''ṡ²`` and ``q's̈``
    terms, and its jerk budget in thirds between the three terms of ``q⃛``; every bound is
    the worst case along the whole path, so it holds at every instant.
    """
    dq, ddq, dddq = path.derivative_bounds()
    tiny = 1e-300
    dq, ddq, dddq = np.maximum(dq, tiny), np.maximum(ddq, tiny), np.maximum(dddq, tiny)
    v_max, a_max, j_max = limits.vmax, limits.amax, limits.jmax
    s_vel = float(
        np.min(
            np.concatenate(
                [v_max / dq, np.sqrt(a_max / (2.0 * ddq)), np.cbrt(j_max / (3.0 * dddq))]
            )
        )
    )
    s_acc = float(np.min(np.concatenate([a_max / (2.0 * dq), j_max / (9.0 * ddq * s_vel)])))
    s_jerk = float(np.min(j_max / (3.0 * dq)))

    inp = ruckig.InputParameter(1)
    inp.current_position = [0.0]
    inp.current_velocity = [0.0]
    inp.current_acceleration = [0.0]
    inp.target_position = [1.0]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    inp.max_velocity = [s_vel]
    inp.max_acceleration = [s_acc]
    inp.max_jerk = [s_jerk]
    inp.minimum_duration = float(min_duration_s)
    trajectory = ruckig.Trajectory(1)
    otg = ruckig.Ruckig(1)
    try:
        _with_jerk_nudges(inp, lambda: otg.calculate(inp, trajectory))
    except PlannerFailure as failure:
        raise MoveRejected(f"the planner could not time this straight line ({failure})") from None
    return trajectory
