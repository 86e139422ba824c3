"""Registering a tracker to the robot (the original's ``rx90RTLtoSNA``): the tracker frame's
pose in World, from pairs (sensor pose in the tracker frame, flange pose in World) recorded
with the tracker's sensor fixed to the tool at N ≥ 4 well-spread arm positions.

Frames and unknowns (metres, radians):

- ``A_i`` = flange_in_world (from the arm's measured joints), ``B_i`` = sensor_in_tracker (the
  site's sample); ``X`` = tracker_in_world (wanted), ``Y`` = sensor_in_flange (the sensor's
  offset on the tool). Each pair satisfies ``A_i · Y = X · B_i``.
- **Offset known** (:func:`register_points`): ``Y`` is given; the sensor's positions in World
  (``A_i · y``) and in the tracker (``B_i`` positions) are matched by least-squares point
  registration (Kabsch, with the reflection fix).
- **Offset unknown** (:func:`register_hand_eye`): the robot-world/hand-eye problem, solved in
  closed form as Shah does (rotations from the null space of the Kronecker-product system,
  then translations by linear least squares; M. Shah, "Solving the robot-world/hand-eye
  calibration problem using the Kronecker product", J. Mech. Robotics 5(3), 2013), then
  refined by Gauss-Newton on all twelve parameters (rotation errors weighed by
  :data:`ROTATION_WEIGHT_M`).

A degenerate set is refused (:class:`DegenerateSet`) with the reason: positions too close
together, nearly collinear or coplanar; for the hand-eye problem also orientations that turn
about fewer than two distinct axes. Every solution reports its residual per pair and overall.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from rx90tui.arm.model import Pose
from rx90tui.arm.rotations import matrix_to_rpy, rotation_angle_between
from rx90tui.core.platforms import FOB, OPTO, SOURIS
from rx90tui.drivers.optotrak import rigid_fit

#: The set's positions must spread at least this far (RMS from their centre, m) …
MIN_SPREAD_M = 0.05
#: … and off their best line and plane by at least this fraction of that spread.
MIN_FLATNESS = 0.05
#: The relative orientations must span two axes, by at least this much (rad, ~10°).
MIN_TURN_RAD = math.radians(10.0)
#: In the refinement, 1 rad of rotation error weighs like this many metres of position error.
ROTATION_WEIGHT_M = 0.1
MIN_PAIRS = 4
#: A solution whose position residual RMS is larger is not written (m; ``--max-rms-mm``).
DEFAULT_MAX_RMS_M = 0.005
#: The trackers that can be registered, by configuration name (``[teleop.calibration.<name>]``)
#: and their master-site number (SPEC §2.2).
TRACKER_SITES: dict[str, int] = {"opto": OPTO, "fob": FOB, "souris": SOURIS}


class DegenerateSet(ValueError):
    """The pairs cannot determine the transform (the reason says why and what to do)."""


@dataclass(frozen=True)
class PairResidual:
    """One pair's misfit: position (m) and, for the hand-eye solution, rotation (rad)."""

    position_m: float
    rotation_rad: float | None = None


@dataclass(frozen=True)
class Registration:
    """``tracker_in_world`` (the calibration), ``sensor_in_flange`` (given or solved), the
    residuals per pair, their RMS (m, rad) and the method (``points`` or ``hand-eye``)."""

    tracker_in_world: Pose
    sensor_in_flange: Pose
    residuals: tuple[PairResidual, ...]
    rms_position_m: float
    rms_rotation_rad: float | None
    method: str

    def xyz_rpy(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The calibration as ``[teleop.calibration.<site>]`` holds it: xyz (m), rpy (rad)."""
        x, y, z = self.tracker_in_world.position_m.tolist()
        return (x, y, z), matrix_to_rpy(self.tracker_in_world.rotation)


def check_positions(points_m: np.ndarray, what: str) -> None:
    """Refuse points that do not span space: too close, nearly collinear or coplanar."""
    if len(points_m) < MIN_PAIRS:
        raise DegenerateSet(f"{len(points_m)} {what}: at least {MIN_PAIRS} are needed")
    s = np.linalg.svd(points_m - points_m.mean(axis=0), compute_uv=False) / math.sqrt(len(points_m))
    if s[0] < MIN_SPREAD_M:
        raise DegenerateSet(
            f"the {what} spread only {1000 * s[0]:.0f} mm (RMS): spread the arm's positions "
            f"over at least {1000 * MIN_SPREAD_M:.0f} mm"
        )
    if s[1] < MIN_FLATNESS * s[0]:
        raise DegenerateSet(
            f"the {what} are nearly collinear ({1000 * s[1]:.1f} mm off their line): "
            "move the arm off that line"
        )
    if s[2] < MIN_FLATNESS * s[0]:
        raise DegenerateSet(
            f"the {what} are nearly coplanar ({1000 * s[2]:.1f} mm off their plane): "
            "move the arm off that plane"
        )


def register_points(
    flange_in_world: Sequence[Pose], sensor_in_tracker: Sequence[Pose], sensor_in_flange: Pose
) -> Registration:
    """The tracker frame in World when the sensor's offset on the flange is known."""
    if len(flange_in_world) != len(sensor_in_tracker):
        raise ValueError("as many flange poses as sensor poses are needed")
    world = np.array(
        [a.position_m + a.rotation @ sensor_in_flange.position_m for a in flange_in_world]
    )
    tracker = np.array([b.position_m for b in sensor_in_tracker])
    check_positions(world, "sensor positions")
    rotation, translation, rms = rigid_fit(tracker, world)
    residuals = tuple(
        PairResidual(float(np.linalg.norm(w - (rotation @ p + translation))))
        for w, p in zip(world, tracker, strict=True)
    )
    return Registration(
        Pose(translation, rotation), sensor_in_flange, residuals, rms, None, "points"
    )


def project_rotation(m: np.ndarray) -> np.ndarray:
    """The rotation nearest ``m`` (Frobenius), scale and sign taken out."""
    u, _, vt = np.linalg.svd(m)
    r = u @ vt
    if np.linalg.det(r) < 0:
        r = u @ np.diag([1.0, 1.0, -1.0]) @ vt
    return r


def check_orientations(flange_in_world: Sequence[Pose]) -> None:
    """Refuse orientations that turn about fewer than two distinct axes (the hand-eye
    rotation is then not determined about the missing one)."""
    r0 = flange_in_world[0].rotation
    turns = np.array([pin.log3(a.rotation @ r0.T) for a in flange_in_world[1:]])
    s = np.linalg.svd(turns, compute_uv=False) / math.sqrt(len(turns))
    if len(s) < 2 or s[1] < MIN_TURN_RAD / 2:
        raise DegenerateSet(
            "the tool's orientations turn about a single axis (or barely turn): with the "
            f"offset unknown, turn the tool by at least {math.degrees(MIN_TURN_RAD):.0f}° "
            "about two different axes (or give the offset)"
        )


def register_hand_eye(
    flange_in_world: Sequence[Pose], sensor_in_tracker: Sequence[Pose], iterations: int = 20
) -> Registration:
    """``X`` (tracker_in_world) and ``Y`` (sensor_in_flange) from ``A_i · Y = X · B_i``."""
    n = len(flange_in_world)
    if n != len(sensor_in_tracker):
        raise ValueError("as many flange poses as sensor poses are needed")
    if n < MIN_PAIRS:
        raise DegenerateSet(f"{n} pairs: at least {MIN_PAIRS} are needed")
    check_positions(np.array([a.position_m for a in flange_in_world]), "flange positions")
    check_orientations(flange_in_world)
    ra = [a.rotation for a in flange_in_world]
    rb = [b.rotation for b in sensor_in_tracker]
    ta = [a.position_m for a in flange_in_world]
    tb = [b.position_m for b in sensor_in_tracker]
    # Rotations: R_A·R_Y = R_X·R_B  ⇔  (I⊗R_A)·vec(R_Y) − (R_Bᵀ⊗I)·vec(R_X) = 0 (column-major
    # vec); the stacked system's null vector holds both, up to scale (Shah's closed form).
    eye = np.eye(3)
    system = np.vstack(
        [np.hstack([np.kron(eye, a), -np.kron(b.T, eye)]) for a, b in zip(ra, rb, strict=True)]
    )
    null = np.linalg.svd(system)[2][-1]
    vy, vx = null[:9].reshape(3, 3, order="F"), null[9:].reshape(3, 3, order="F")
    if np.linalg.det(vx) < 0:  # the null vector's sign is arbitrary
        vx, vy = -vx, -vy
    rx, ry = project_rotation(vx), project_rotation(vy)
    # Translations: R_A·t_Y + t_A = R_X·t_B + t_X  ⇔  [R_A  −I]·[t_Y; t_X] = R_X·t_B − t_A.
    lhs = np.vstack([np.hstack([a, -eye]) for a in ra])
    rhs = np.concatenate([rx @ b - a for a, b in zip(ta, tb, strict=True)])
    t = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    ty, tx = t[:3], t[3:]
    # Refinement: Gauss-Newton on (δx, δy) ∈ se(3)², the errors of A·Y against X·B.
    params = (rx, tx, ry, ty)
    for _ in range(iterations):
        jac, err = _hand_eye_jacobian(params, ra, ta, rb, tb)
        step = np.linalg.lstsq(jac, -err, rcond=None)[0]
        params = _apply(params, step)
        if np.linalg.norm(step) < 1e-12:
            break
    rx, tx, ry, ty = params
    residuals = tuple(
        PairResidual(
            float(np.linalg.norm((a @ ty + pa) - (rx @ pb + tx))),
            rotation_angle_between(a @ ry, rx @ b),
        )
        for a, pa, b, pb in zip(ra, ta, rb, tb, strict=True)
    )
    rms_p = math.sqrt(sum(r.position_m**2 for r in residuals) / n)
    rms_r = math.sqrt(sum((r.rotation_rad or 0.0) ** 2 for r in residuals) / n)
    return Registration(Pose(tx, rx), Pose(ty, ry), residuals, rms_p, rms_r, "hand-eye")


def _errors(params, ra, ta, rb, tb) -> np.ndarray:
    rx, tx, ry, ty = params
    out = []
    for a, pa, b, pb in zip(ra, ta, rb, tb, strict=True):
        out.append(ROTATION_WEIGHT_M * pin.log3((rx @ b).T @ (a @ ry)))
        out.append((a @ ty + pa) - (rx @ pb + tx))
    return np.concatenate(out)


def _apply(params, step: np.ndarray):
    rx, tx, ry, ty = params
    return (
        rx @ pin.exp3(step[0:3]),
        tx + step[3:6],
        ry @ pin.exp3(step[6:9]),
        ty + step[9:12],
    )


def _hand_eye_jacobian(params, ra, ta, rb, tb) -> tuple[np.ndarray, np.ndarray]:
    """Numerical Jacobian of :func:`_errors` (12 parameters: a few dozen pairs at most)."""
    err = _errors(params, ra, ta, rb, tb)
    jac = np.empty((len(err), 12))
    h = 1e-7
    for k in range(12):
        step = np.zeros(12)
        step[k] = h
        jac[:, k] = (_errors(_apply(params, step), ra, ta, rb, tb) - err) / h
    return jac, err


__all__ = [
    "DEFAULT_MAX_RMS_M",
    "MIN_PAIRS",
    "TRACKER_SITES",
    "DegenerateSet",
    "PairResidual",
    "Registration",
    "check_orientations",
    "check_positions",
    "project_rotation",
    "register_hand_eye",
    "register_points",
]
