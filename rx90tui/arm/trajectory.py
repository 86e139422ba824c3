"""Joint-space trajectories with Ruckig: move orders (offline) and streaming (online).

All joint values are in the user (V+) convention, in radians; speeds in rad/s, accelerations
in rad/s², jerks in rad/s³, times in seconds.

The original controller protected its quintic ``jtraj`` with one test, ``Dmax/tf >= VMAX``:
a mean speed against one scalar limit. A quintic's peak speed is 15/8 of its mean speed, so
done properly per joint the shortest safe quintic is :func:`quintic_min_duration`. Ruckig
(repository ``pantor/ruckig``) goes further: it plans time-optimal, jerk-limited profiles
within per-joint speed, acceleration and jerk limits, and its ``minimum_duration`` makes the
operator's ``tps`` a lower bound — a move too short is slowed to the shortest safe duration,
never refused, never faster (:attr:`MovePlan.slowed` tells the operator).

Ruckig's community edition does not limit position (this build accepts ``max_position`` but
ignores it: a target beyond it is planned anyway), so position ranges are enforced here:
move targets are checked against the ranges, planned profiles are checked through their
position extrema, and streamed targets are clamped with the braking distance in mind
(:func:`clamp_target_for_braking`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import ruckig

#: Absolute tolerance (rad) when checking a position against a joint range: floating-point
#: round-off of a profile that ends exactly on a bound, nothing more.
RANGE_TOLERANCE_RAD = 1e-9

#: Peak-to-mean speed ratio of a rest-to-rest quintic (Corke, ``jtraj.m``): 15/8.
QUINTIC_PEAK_SPEED_RATIO = 1.875


#: Relative jerk reductions tried, in turn, when Ruckig fails on a numerically degenerate input.
_JERK_NUDGES = (1.0, 1.0 - 1e-9, 1.0 - 1e-7, 1.0 - 1e-5)

#: Ruckig's longest trajectory (s): above it, it answers -101 (``ErrorTrajectoryDuration``;
#: ``pantor/ruckig``, ``calculator_target.hpp``: ``if (duration > 7.6e3)``).
RUCKIG_MAX_DURATION_S = 7.6e3

#: Ruckig's result codes (``pantor/ruckig``, ``include/ruckig/result.hpp``), in words. The
#: Python binding's ``Result`` enum (ruckig 0.19.4) lacks -101 and -104: a call returning one
#: raises ``ValueError("-101 is not a valid Result.")`` instead of returning it.
RUCKIG_ERRORS: dict[int, str] = {
    -1: "unclassified error",
    -100: "invalid input",
    -101: f"trajectory duration beyond the planner's numerical limit of {RUCKIG_MAX_DURATION_S:g} s",
    -102: "positional limits",
    -104: "zero limits conflict",
    -110: "execution time calculation",
    -111: "synchronization calculation",
}

#: The binding's message for a result code its enum does not know.
_UNKNOWN_RESULT = re.compile(r"^\s*(-?\d+) is not a valid Result")


class PlannerFailure(Exception):
    """Ruckig could not compute a trajectory.

    ``code`` is Ruckig's result code (None when the binding raised without one); ``detail``
    what the binding said, if anything. ``str()`` is one phrase for the operator, e.g.
    "Ruckig error -101: trajectory duration beyond the planner's numerical limit of 7600 s".
    """

    def __init__(self, code: int | None, detail: str = "") -> None:
        self.code = code
        self.detail = detail
        super().__init__(describe_ruckig_failure(code, detail))


def describe_ruckig_failure(code: int | None, detail: str = "") -> str:
    """Ruckig's failure in words: its code and meaning (unknown codes are said to be so)."""
    if code is None:
        text = "Ruckig failed without a result code"
    else:
        meaning = RUCKIG_ERRORS.get(code, "a result code this project does not know")
        text = f"Ruckig error {code}: {meaning}"
    return f"{text} ({detail})" if detail else text


def _result_code(result: ruckig.Result | int) -> int:
    return int(result.value) if isinstance(result, ruckig.Result) else int(result)


def _call_ruckig(attempt: Callable[[], ruckig.Result]) -> ruckig.Result:
    """``attempt()``, with every way the binding fails turned into :class:`PlannerFailure`."""
    try:
        result = attempt()
    except ruckig.RuckigError as error:
        raise PlannerFailure(None, str(error)) from None
    except ValueError as error:  # a result code the binding's enum lacks
        match = _UNKNOWN_RESULT.match(str(error))
        if match is None:
            raise PlannerFailure(None, str(error)) from None
        raise PlannerFailure(int(match.group(1))) from None
    except RuntimeError as error:  # a C++ exception the binding did not translate
        raise PlannerFailure(None, str(error)) from None
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise PlannerFailure(_result_code(result))
    return result


def _with_jerk_nudges(
    inp: ruckig.InputParameter, attempt: Callable[[], ruckig.Result]
) -> ruckig.Result:
    """Run ``attempt()`` (a Ruckig calculate/update on ``inp``), retrying with the jerk limits
    lowered by a few parts per billion when Ruckig reports an error.

    ruckig 0.19.4 fails ("error in step 1") on some inputs that sit exactly on the boundary
    between two profile shapes — e.g. a 90° move of J6 with this project's default limits,
    whose jerk, acceleration and speed are in round ratios. A jerk limit lowered by 1e-9 moves
    the input off that boundary; the result stays within the true limits. The limits are
    restored afterwards. Returns ``Working`` or ``Finished``; raises :class:`PlannerFailure`
    (the last attempt's) when every attempt failed.
    """
    # The first attempt with the limits as they are (nudge 1): reading and writing the
    # binding's limit vectors costs more than most updates, so only a failure pays for it.
    try:
        return _call_ruckig(attempt)
    except PlannerFailure as error:
        failure = error
        if error.code == -101:  # too long a trajectory: no nudge shortens it
            raise
    jerk = list(inp.max_jerk)
    try:
        for nudge in _JERK_NUDGES[1:]:
            inp.max_jerk = [j * nudge for j in jerk]
            try:
                return _call_ruckig(attempt)
            except PlannerFailure as error:
                failure = error
                if error.code == -101:
                    break
        raise failure
    finally:
        inp.max_jerk = jerk


class MoveRejected(Exception):
    """A move cannot be made as asked; ``reason`` says why, for the operator and the log."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


class _LimitSettings(Protocol):
    q_min_rad: np.ndarray
    q_max_rad: np.ndarray
    vmax_rad_s: np.ndarray
    amax_rad_s2: np.ndarray
    jmax_rad_s3: np.ndarray


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits: ``vmax`` rad/s, ``amax`` rad/s², ``jmax`` rad/s³, range ``q_min``..``q_max`` rad."""

    vmax: np.ndarray
    amax: np.ndarray
    jmax: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray

    def __post_init__(self) -> None:
        arrays = [np.asarray(x, dtype=float) for x in (self.vmax, self.amax, self.jmax)]
        ranges = [np.asarray(x, dtype=float) for x in (self.q_min, self.q_max)]
        n = arrays[0].shape
        if len(n) != 1 or any(a.shape != n for a in arrays + ranges):
            raise ValueError("joint limits must be 1-D arrays of one length")
        if any(not np.all(np.isfinite(a)) or np.any(a <= 0.0) for a in arrays):
            raise ValueError("vmax, amax and jmax must be finite and positive")
        if not np.all(np.isfinite(ranges[0])) or not np.all(ranges[0] < ranges[1]):
            raise ValueError("each joint range needs q_min < q_max, both finite")
        for name, value in zip(
            ("vmax", "amax", "jmax", "q_min", "q_max"), arrays + ranges, strict=True
        ):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def from_settings(cls, settings: _LimitSettings) -> JointLimits:
        """The limits of an :class:`~rx90tui.arm.settings.ArmSettings`, in radian units."""
        return cls(
            vmax=settings.vmax_rad_s,
            amax=settings.amax_rad_s2,
            jmax=settings.jmax_rad_s3,
            q_min=settings.q_min_rad,
            q_max=settings.q_max_rad,
        )

    @property
    def dofs(self) -> int:
        return int(self.vmax.shape[0])

    def out_of_range(self, q_rad: np.ndarray, tol_rad: float = RANGE_TOLERANCE_RAD) -> np.ndarray:
        """Mask of the joints of ``q_rad`` outside their range by more than ``tol_rad``."""
        return (q_rad < self.q_min - tol_rad) | (q_rad > self.q_max + tol_rad)


def quintic_min_duration(displacement_rad: np.ndarray, vmax_rad_s: np.ndarray) -> float:
    """Shortest duration (s) of a rest-to-rest quintic whose peak speed stays within VMAX.

    ``max_i 1.875·|D_i| / VMAX_i``: the original's ``Dmax/tf >= VMAX`` protection done per joint
    and with the quintic's peak speed (15/8 of the mean) instead of its mean speed. It ignores
    acceleration and jerk; it is kept as the baseline Ruckig's durations are compared with.
    """
    d = np.abs(np.asarray(displacement_rad, dtype=float))
    return float(np.max(QUINTIC_PEAK_SPEED_RATIO * d / np.asarray(vmax_rad_s, dtype=float)))


def braking_distance(speed_rad_s: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> np.ndarray:
    """A conservative distance (rad) to stop from ``|speed|`` with the acceleration/jerk limits.

    Worst case: the joint is still accelerating at ``amax`` towards the bound, so its speed
    first grows by ``amax²/(2 jmax)`` while the acceleration is ramped down; from that peak
    speed ``v_p`` a stop ramped at ``jmax`` takes at most ``v_p²/(2 amax) + v_p·amax/(2 jmax)``
    (for ``v_p < amax²/jmax`` the triangular stop is shorter, by AM-GM), and the ramp-down
    itself at most ``v_p·amax/jmax``. Hence ``v_p²/(2 amax) + 1.5·v_p·amax/jmax``.
    """
    v_peak = np.abs(speed_rad_s) + amax**2 / (2.0 * jmax)
    return v_peak**2 / (2.0 * amax) + 1.5 * v_peak * amax / jmax


def clamp_target_for_braking(
    q_rad: np.ndarray,
    v_rad_s: np.ndarray,
    q_target_rad: np.ndarray,
    limits: JointLimits,
    margin_rad: float | np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Clamp a streamed target so that the arm can always stop before the end of a range.

    The target is kept inside ``[q_min + margin, q_max - margin]``; a joint already inside its
    margin band (a move order may end there) may stay where it is but not go deeper. Ruckig
    then stops exactly at a clamped target whenever its current state allows it, so the arm
    never crosses that band; the margin absorbs the rest. A joint is also reported *bound*
    when its conservative stopping point (:func:`braking_distance`, at its current speed)
    already reaches the edge of the band: the arm is braking against a bound, and the
    online generator then plans that joint alone, time-optimally, so that it brakes as hard
    as its limits allow rather than stretched to the other joints' duration.

    Returns ``(q_target_clamped_rad, bound_mask)``.
    """
    # Called for every streamed sample and every control cycle: plain floats joint by joint,
    # which for six joints costs a fraction of the dozen numpy reductions it replaces. The
    # arithmetic is :func:`braking_distance`'s, operation for operation (numpy's ``x**2`` is
    # ``x * x``): the same values, bit for bit.
    n = limits.dofs
    q = _float_list(q_rad, n)
    v = _float_list(v_rad_s, n)
    target = _float_list(q_target_rad, n)
    if not all(map(math.isfinite, q + v + target)):
        raise ValueError("joint state and target must be finite")
    # A streamer previews a target and then streams it, from the same state: the second
    # call is the first's, answered from the last one kept (read-only arrays, shared).
    global _clamp_cache
    cached = _clamp_cache
    key = (q, v, target)
    scalar = type(margin_rad) is float
    if (
        scalar
        and cached is not None
        and cached[0] is limits
        and cached[1] == margin_rad
        and cached[2] == key
    ):
        return cached[3], cached[4]
    clamped: list[float] = []
    bound: list[bool] = []
    for qj, vj, tj, (q_min, q_max, band_lo, band_hi, v_rise, twice_amax, amax, jmax) in zip(
        q, v, target, _joint_constants(limits, margin_rad), strict=True
    ):
        q_in = min(max(qj, q_min), q_max)
        hi = max(band_hi, q_in)
        lo = min(band_lo, q_in)
        clamped.append(min(max(tj, lo), hi))
        if tj > hi or tj < lo:
            bound.append(True)
        elif vj > 0.0:
            v_peak = vj + v_rise
            bound.append(qj + (v_peak * v_peak / twice_amax + 1.5 * v_peak * amax / jmax) >= hi)
        elif vj < 0.0:
            v_peak = -vj + v_rise
            bound.append(qj - (v_peak * v_peak / twice_amax + 1.5 * v_peak * amax / jmax) <= lo)
        else:
            bound.append(False)
    clamped_array, bound_array = np.array(clamped), np.array(bound)
    if scalar:
        clamped_array.setflags(write=False)
        bound_array.setflags(write=False)
        _clamp_cache = (limits, margin_rad, key, clamped_array, bound_array)
    return clamped_array, bound_array


#: The last call of :func:`clamp_target_for_braking` with a scalar margin: (limits, margin,
#: (q, v, target) as float lists, clamped target, bound mask).
_clamp_cache: tuple[JointLimits, float, tuple, np.ndarray, np.ndarray] | None = None


#: The last (limits, margin) :func:`check_joint_margin` accepted (limits are immutable):
#: a streamer checks its one margin twice a sample.
_margin_checked: tuple[JointLimits, float] | None = None


def check_joint_margin(margin_rad: float, limits: JointLimits) -> None:
    """ValueError unless ``margin_rad`` (rad) is a finite non-negative angle that leaves part
    of every joint range once taken from both of its ends."""
    global _margin_checked
    checked = _margin_checked
    if (
        type(margin_rad) is float
        and checked is not None
        and checked[0] is limits
        and checked[1] == margin_rad
    ):
        return  # (a NaN margin never equals: it is never taken as checked)
    if not isinstance(margin_rad, int | float) or not math.isfinite(margin_rad) or margin_rad < 0:
        raise ValueError(f"joint margin must be a non-negative angle, got {margin_rad!r}")
    if np.any(limits.q_min + 2.0 * margin_rad >= limits.q_max):
        raise ValueError(f"a joint margin of {margin_rad} rad leaves no joint range")
    _margin_checked = (limits, float(margin_rad))


def _float_list(value: np.ndarray, n: int) -> list[float]:
    """``value`` as n floats (ValueError for another shape)."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"need {n} joint values, got shape {arr.shape}")
    return arr.tolist()


_JointConstants = list[tuple[float, float, float, float, float, float, float, float]]

#: The last (limits, margin) :func:`_joint_constants` computed, and its result (limits are
#: immutable: their arrays are read-only).
_joint_constants_cache: tuple[JointLimits, float, _JointConstants] | None = None


def _joint_constants(limits: JointLimits, margin_rad: float | np.ndarray) -> _JointConstants:
    """Per joint, as floats: (q_min, q_max, q_min + margin, q_max − margin, amax²/(2 jmax),
    2 amax, amax, jmax), after checking the margin (ValueError). Cached for the last limits
    and scalar margin seen: a controller streams against one set."""
    global _joint_constants_cache
    scalar = isinstance(margin_rad, (int, float))
    cached = _joint_constants_cache
    if scalar and cached is not None and cached[0] is limits and cached[1] == margin_rad:
        return cached[2]
    n = limits.dofs
    margin = np.broadcast_to(np.asarray(margin_rad, dtype=float), (n,))
    # ``not >= 0`` also refuses a NaN margin, which would otherwise clamp nothing.
    if not np.all(margin >= 0.0) or np.any(limits.q_min + margin >= limits.q_max - margin):
        raise ValueError("joint margin must be non-negative and leave part of each range")
    amax, jmax = limits.amax, limits.jmax
    constants = list(
        zip(
            limits.q_min.tolist(),
            limits.q_max.tolist(),
            (limits.q_min + margin).tolist(),
            (limits.q_max - margin).tolist(),
            (amax**2 / (2.0 * jmax)).tolist(),
            (2.0 * amax).tolist(),
            amax.tolist(),
            jmax.tolist(),
            strict=True,
        )
    )
    if scalar:
        _joint_constants_cache = (limits, float(margin_rad), constants)
    return constants


def _as_vector(name: str, value: np.ndarray | list[float], dofs: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (dofs,):
        raise MoveRejected(f"{name} needs {dofs} values, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise MoveRejected(f"{name} has a value that is not a finite number")
    return arr


def _check_in_range(name: str, q: np.ndarray, limits: JointLimits) -> None:
    bad = limits.out_of_range(q)
    if np.any(bad):
        parts = [
            f"J{i + 1}={np.degrees(q[i]):.3f}° not in [{np.degrees(limits.q_min[i]):.1f}°, "
            f"{np.degrees(limits.q_max[i]):.1f}°]"
            for i in np.flatnonzero(bad)
        ]
        raise MoveRejected(f"{name} outside the joint range: " + ", ".join(parts))


def _set_limits(inp: ruckig.InputParameter, limits: JointLimits) -> None:
    inp.max_velocity = limits.vmax.tolist()
    inp.max_acceleration = limits.amax.tolist()
    inp.max_jerk = limits.jmax.tolist()


@dataclass(frozen=True)
class MovePlan:
    """A planned joint move: a Ruckig trajectory from the start state to rest at ``target``.

    ``requested_duration`` is the operator's ``tps`` (s); ``duration`` is what the move takes;
    ``slowed`` is true when the limits needed longer than requested (tell the operator both).
    """

    trajectory: ruckig.Trajectory
    start: np.ndarray
    target: np.ndarray
    requested_duration: float

    @property
    def duration(self) -> float:
        return float(self.trajectory.duration)

    @property
    def slowed(self) -> bool:
        return self.duration > self.requested_duration * (1.0 + 1e-9) + 1e-12

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity, acceleration at ``t_s`` seconds into the move (clamped to it)."""
        if t_s >= self.duration:
            # Exactly on target and at rest at the end, not merely within round-off.
            zeros = np.zeros_like(self.target)
            return self.target.copy(), zeros, zeros.copy()
        q, v, a = self.trajectory.at_time(max(0.0, t_s))
        return np.asarray(q), np.asarray(v), np.asarray(a)


def plan_joint_move(
    q0_rad: np.ndarray,
    v0_rad_s: np.ndarray,
    a0_rad_s2: np.ndarray,
    q_target_rad: np.ndarray,
    min_duration_s: float,
    limits: JointLimits,
) -> MovePlan:
    """Plan a time-synchronised, jerk-limited joint move from (q0, v0, a0) to rest at the target.

    ``min_duration_s`` is the *minimum* duration (Ruckig's ``minimum_duration``): the move
    takes exactly that long when the limits allow, longer otherwise. Raises
    :class:`MoveRejected` for a target outside the joint ranges, a non-positive or non-finite
    duration, or a profile that would leave a range (possible only when starting at speed).
    """
    n = limits.dofs
    q0 = _as_vector("start position", q0_rad, n)
    v0 = _as_vector("start velocity", v0_rad_s, n)
    a0 = _as_vector("start acceleration", a0_rad_s2, n)
    target = _as_vector("target", q_target_rad, n)
    if not np.isfinite(min_duration_s) or min_duration_s <= 0.0:
        raise MoveRejected(f"duration must be a positive number of seconds, got {min_duration_s}")
    _check_in_range("target", target, limits)
    _check_in_range("start position", q0, limits)

    inp = ruckig.InputParameter(n)
    inp.current_position = q0.tolist()
    inp.current_velocity = v0.tolist()
    inp.current_acceleration = a0.tolist()
    inp.target_position = target.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    _set_limits(inp, limits)
    inp.synchronization = ruckig.Synchronization.Time
    inp.minimum_duration = float(min_duration_s)
    trajectory = ruckig.Trajectory(n)
    otg = ruckig.Ruckig(n)
    try:
        _with_jerk_nudges(inp, lambda: otg.calculate(inp, trajectory))
    except PlannerFailure as failure:
        raise MoveRejected(f"the planner could not time this joint move ({failure})") from None
    _check_extrema(trajectory, limits)
    return MovePlan(trajectory, q0, target, float(min_duration_s))


def _phase_extrema(
    durations: list[float], p: list[float], v: list[float], a: list[float], j: list[float]
) -> tuple[float, float]:
    """Exact min and max of position over constant-jerk phases starting at (p, v, a)."""
    lo = hi = p[0]
    for k, duration in enumerate(durations):
        if duration <= 0.0:
            continue
        p0, v0, a0, j0 = p[k], v[k], a[k], j[k]
        # Interior extrema where v(τ) = v0 + a0·τ + j0·τ²/2 crosses zero.
        if j0 != 0.0:
            disc = a0 * a0 - 2.0 * j0 * v0
            roots = [] if disc < 0.0 else [(-a0 + sg * math.sqrt(disc)) / j0 for sg in (1.0, -1.0)]
        else:
            roots = [-v0 / a0] if a0 != 0.0 else []
        for tau in (*roots, duration):
            if 0.0 < tau <= duration:
                pos = p0 + v0 * tau + a0 * tau * tau / 2.0 + j0 * tau**3 / 6.0
                lo, hi = min(lo, pos), max(hi, pos)
    return lo, hi


def position_extrema(trajectory: ruckig.Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, the exact lowest and highest position (rad) of a planned trajectory.

    Computed here from the profiles' constant-jerk phases (the brake pre-phase included):
    ruckig 0.19.4's own ``position_extrema`` misses an extremum inside a constant-acceleration
    phase (a joint reversing from speed), which this project's property tests found.
    """
    n = trajectory.degrees_of_freedom
    lows, highs = np.empty(n), np.empty(n)
    for i, profile in enumerate(trajectory.profiles[0]):
        brake = profile.brake
        lo, hi = _phase_extrema(
            list(brake.t), list(brake.p), list(brake.v), list(brake.a), list(brake.j)
        )
        if brake.duration <= 0.0:
            lo = hi = profile.p[0]
        p_lo, p_hi = _phase_extrema(
            list(profile.t), list(profile.p), list(profile.v), list(profile.a), list(profile.j)
        )
        lows[i], highs[i] = min(lo, p_lo), max(hi, p_hi)
    return lows, highs


def _check_extrema(trajectory: ruckig.Trajectory, limits: JointLimits) -> None:
    lows, highs = position_extrema(trajectory)
    for i in range(limits.dofs):
        if (
            lows[i] < limits.q_min[i] - RANGE_TOLERANCE_RAD
            or highs[i] > limits.q_max[i] + RANGE_TOLERANCE_RAD
        ):
            raise MoveRejected(
                f"from the current speed J{i + 1} would overshoot its range "
                f"(reaching [{np.degrees(lows[i]):.2f}°, {np.degrees(highs[i]):.2f}°])"
            )


def plan_stop(
    q0_rad: np.ndarray, v0_rad_s: np.ndarray, a0_rad_s2: np.ndarray, limits: JointLimits
) -> MovePlan:
    """Plan the quickest stop from (q0, v0, a0): each joint brakes to rest on its own limits.

    Used to bring a running move to rest before a straight line (which can only start from
    rest); its ``target`` is where the arm comes to rest. Raises :class:`MoveRejected` if the
    stop would leave a range.
    """
    n = limits.dofs
    q0 = _as_vector("start position", q0_rad, n)
    v0 = _as_vector("start velocity", v0_rad_s, n)
    a0 = _as_vector("start acceleration", a0_rad_s2, n)
    inp = ruckig.InputParameter(n)
    inp.control_interface = ruckig.ControlInterface.Velocity
    # Each joint on its own: a synchronised stop would stretch, and so lengthen, some brakes.
    inp.synchronization = ruckig.Synchronization.No
    inp.current_position = q0.tolist()
    inp.current_velocity = v0.tolist()
    inp.current_acceleration = a0.tolist()
    inp.target_velocity = [0.0] * n
    inp.target_acceleration = [0.0] * n
    _set_limits(inp, limits)
    trajectory = ruckig.Trajectory(n)
    otg = ruckig.Ruckig(n)
    try:
        _with_jerk_nudges(inp, lambda: otg.calculate(inp, trajectory))
    except PlannerFailure as failure:
        raise MoveRejected(f"the planner could not plan a stop ({failure})") from None
    _check_extrema(trajectory, limits)
    rest = np.asarray(trajectory.at_time(trajectory.duration)[0])
    return MovePlan(trajectory, q0, rest, float(trajectory.duration))


@dataclass(frozen=True)
class PlannedPath:
    """The setpoints the online generator will command, from its state now, if nothing changes.

    ``trajectory`` is Ruckig's (offline, the same inputs as the generator's next update, hence
    the same trajectory); the generator samples it at ``period_s``, ``2·period_s``, … and lands
    on ``end_rad`` at rest on the first cycle past its ``duration``. Joint values rad.
    """

    trajectory: ruckig.Trajectory
    start_rad: np.ndarray
    end_rad: np.ndarray
    period_s: float

    @property
    def duration(self) -> float:
        return float(self.trajectory.duration)

    def extent_rad(self) -> np.ndarray:
        """Per joint, the largest \\|q(t) − start\\| (rad) over the whole path (Ruckig's exact
        position extrema: no sampling). Read-only, computed once (the workspace and the
        collision checks both ask)."""
        extent = self.__dict__.get("_extent")
        if extent is None:
            start = self.start_rad.tolist()
            extent = np.array(
                [
                    max(q0 - e.min, e.max - q0, 0.0)
                    for q0, e in zip(start, self._extrema(), strict=True)
                ]
            )
            extent.setflags(write=False)
            self.__dict__["_extent"] = extent  # frozen: not through setattr
        return extent

    def end_extent_rad(self) -> list[float]:
        """Per joint, the largest abs(q(t) − end) (rad) over the whole path, as
        :meth:`extent_rad` from the other end (floats: its one caller sums them)."""
        end = self.end_rad.tolist()
        return [
            max(q1 - e.min, e.max - q1, 0.0) for q1, e in zip(end, self._extrema(), strict=True)
        ]

    def _extrema(self) -> list:
        """Ruckig's position extrema, read once (each read of the property builds them anew)."""
        extrema = self.__dict__.get("_position_extrema")
        if extrema is None:
            extrema = self.__dict__["_position_extrema"] = self.trajectory.position_extrema
        return extrema

    def setpoints(self) -> np.ndarray:
        """The positions (k × dofs, rad) the generator commands, one per control period, the
        last at rest at ``end_rad``."""
        duration = self.duration
        # Ruckig online reports Finished on the first cycle whose time passes the duration.
        cycles = math.floor(duration / self.period_s) + 1
        at_time = self.trajectory.at_time
        rows = [at_time(k * self.period_s)[0] for k in range(1, cycles)]
        rows.append(self.end_rad.tolist())
        return np.array(rows)


class OnlineGenerator:
    """Ruckig online: one jerk-limited step per control period towards a target that may change.

    The loop of Ruckig's examples: ``update(input, output)`` then ``output.pass_to_input``.
    Targets are taken as given (clamp them first with :func:`clamp_target_for_braking`);
    joints flagged in ``independent`` are planned time-optimally on their own rather than
    synchronised with the others (used for joints braking against a bound).
    """

    def __init__(self, limits: JointLimits, period_s: float) -> None:
        if not np.isfinite(period_s) or period_s <= 0.0:
            raise ValueError(f"control period must be positive, got {period_s}")
        self.limits = limits
        self.period_s = float(period_s)
        n = limits.dofs
        self._otg = ruckig.Ruckig(n, self.period_s)
        self._inp = ruckig.InputParameter(n)
        self._out = ruckig.OutputParameter(n)
        _set_limits(self._inp, limits)
        self._inp.synchronization = ruckig.Synchronization.Time
        self._q = np.zeros(n)
        self._v = np.zeros(n)
        self._a = np.zeros(n)
        self._finished = True
        # The previews' own planner and input (offline: they never disturb the online one).
        self._preview_otg = ruckig.Ruckig(n)
        self._preview_inp = ruckig.InputParameter(n)
        _set_limits(self._preview_inp, limits)
        self._preview_inp.target_velocity = [0.0] * n  # every preview ends at rest
        self._preview_inp.target_acceleration = [0.0] * n
        self.reset(self._q, self._v, self._a)

    @property
    def dofs(self) -> int:
        return self.limits.dofs

    @property
    def finished(self) -> bool:
        """True once the generator has reached its target (or rest, when stopping)."""
        return self._finished

    @property
    def stopping(self) -> bool:
        return self._inp.control_interface == ruckig.ControlInterface.Velocity

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The current (q rad, v rad/s, a rad/s²)."""
        return self._q.copy(), self._v.copy(), self._a.copy()

    def reset(self, q_rad: np.ndarray, v_rad_s: np.ndarray, a_rad_s2: np.ndarray) -> None:
        """Start from (q, v, a), holding position there until a target or a stop is given."""
        n = self.dofs
        q = _vector(q_rad, n)
        v = _vector(v_rad_s, n)
        a = _vector(a_rad_s2, n)
        self._q, self._v, self._a = q, v, a
        self._inp.current_position = q.tolist()
        self._inp.current_velocity = v.tolist()
        self._inp.current_acceleration = a.tolist()
        self._inp.control_interface = ruckig.ControlInterface.Position
        self._inp.synchronization = ruckig.Synchronization.Time
        self._inp.per_dof_synchronization = None
        self._inp.target_position = q.tolist()
        self._inp.target_velocity = [0.0] * n
        self._inp.target_acceleration = [0.0] * n
        self._finished = not (np.any(v) or np.any(a))

    def set_target(
        self,
        q_target_rad: np.ndarray,
        v_target_rad_s: np.ndarray | None = None,
        independent: np.ndarray | None = None,
    ) -> None:
        """Head for ``q_target_rad`` (arriving with ``v_target_rad_s``, default at rest)."""
        n = self.dofs
        target = _vector(q_target_rad, n)
        v_target = np.zeros(n) if v_target_rad_s is None else _vector(v_target_rad_s, n)
        self._inp.control_interface = ruckig.ControlInterface.Position
        self._inp.target_position = target.tolist()
        self._inp.target_velocity = v_target.tolist()
        self._inp.target_acceleration = [0.0] * n
        flags = _flags(independent)
        if flags is not None:
            self._inp.per_dof_synchronization = [
                ruckig.Synchronization.No if flag else ruckig.Synchronization.Time for flag in flags
            ]
        else:
            self._inp.per_dof_synchronization = None
        self._finished = False

    def stop(self) -> None:
        """Decelerate to rest within the limits (velocity interface, target velocity 0)."""
        n = self.dofs
        self._inp.control_interface = ruckig.ControlInterface.Velocity
        # Each joint brakes on its own limits: the shortest stop for every joint.
        self._inp.synchronization = ruckig.Synchronization.No
        self._inp.per_dof_synchronization = None
        self._inp.target_velocity = [0.0] * n
        self._inp.target_acceleration = [0.0] * n
        self._finished = not (np.any(self._v) or np.any(self._a))

    def preview(
        self,
        q_target_rad: np.ndarray | None = None,
        independent: np.ndarray | None = None,
        *,
        start: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> PlannedPath:
        """The path the generator would follow after :meth:`set_target` ``(q_target_rad,
        independent=independent)`` — or :meth:`stop` when ``q_target_rad`` is None — were
        called now, after :meth:`reset` ``(*start)`` when ``start`` (q, v, a) is given (what a
        stream started from rest or from a move order does). Changes nothing; the generator's
        next update computes the same trajectory from the same inputs. Raises RuntimeError
        when Ruckig fails, as :meth:`step` would.
        """
        n = self.dofs
        inp = self._preview_inp
        if start is None:
            q0, v0, a0 = self._q, self._v, self._a
        else:
            q0, v0, a0 = (_vector(x, n) for x in start)
        inp.current_position = q0.tolist()
        inp.current_velocity = v0.tolist()
        inp.current_acceleration = a0.tolist()
        # (the target velocity and acceleration stay the zeros set in __init__)
        if q_target_rad is None:
            inp.control_interface = ruckig.ControlInterface.Velocity
            inp.synchronization = ruckig.Synchronization.No
            inp.per_dof_synchronization = None
        else:
            target = _vector(q_target_rad, n)
            inp.control_interface = ruckig.ControlInterface.Position
            inp.target_position = target.tolist()
            # set_target keeps the synchronisation the generator has (reset() sets Time).
            inp.synchronization = (
                ruckig.Synchronization.Time if start is not None else self._inp.synchronization
            )
            flags = _flags(independent)
            if flags is not None:
                inp.per_dof_synchronization = [
                    ruckig.Synchronization.No if flag else ruckig.Synchronization.Time
                    for flag in flags
                ]
            else:
                inp.per_dof_synchronization = None
        trajectory = ruckig.Trajectory(n)
        try:
            _with_jerk_nudges(inp, lambda: self._preview_otg.calculate(inp, trajectory))
        except PlannerFailure as failure:
            raise RuntimeError(f"online trajectory generator failed ({failure})") from None
        if q_target_rad is None:
            end = np.asarray(trajectory.at_time(trajectory.duration)[0])
        else:
            end = target
        return PlannedPath(trajectory, q0.copy(), end, self.period_s)

    def step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one control period; returns the new (q rad, v rad/s, a rad/s²)."""
        if self._finished:
            if self.stopping:
                self._v = np.zeros(self.dofs)
                self._a = np.zeros(self.dofs)
            return self.state()
        try:
            result = _with_jerk_nudges(self._inp, lambda: self._otg.update(self._inp, self._out))
        except PlannerFailure as failure:
            raise RuntimeError(f"online trajectory generator failed ({failure})") from None
        self._out.pass_to_input(self._inp)
        self._q = np.asarray(self._out.new_position)
        self._v = np.asarray(self._out.new_velocity)
        self._a = np.asarray(self._out.new_acceleration)
        if result == ruckig.Result.Finished:
            self._finished = True
            if not self.stopping:
                # Land exactly on the target, at rest.
                self._q = np.asarray(self._inp.target_position, dtype=float)
                self._v = np.zeros(self.dofs)
                self._a = np.zeros(self.dofs)
                self._sync_input()
        return self.state()

    def _sync_input(self) -> None:
        self._inp.current_position = self._q.tolist()
        self._inp.current_velocity = self._v.tolist()
        self._inp.current_acceleration = self._a.tolist()


def _flags(independent: np.ndarray | None) -> list[bool] | None:
    """The joints flagged to be planned on their own, as bools, or None when none is (in
    plain Python: np.any's dispatch on six flags costs more, every sample and cycle)."""
    if independent is None:
        return None
    flags = np.asarray(independent, dtype=bool).tolist()
    return flags if True in flags else None


def _vector(value: np.ndarray | list[float], dofs: int) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.shape != (dofs,):
        raise ValueError(f"need {dofs} joint values, got shape {arr.shape}")
    # Scalar checks: cheaper than np.all/np.isfinite on six values (a new target per sample).
    if not all(map(math.isfinite, arr.tolist())):
        raise ValueError("joint values must be finite")
    return arr
