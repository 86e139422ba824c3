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
import os
import re
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.rotations import matrix_to_rpy, rotation_angle_between, rpy_to_matrix
from rx90tui.arm.settings import ArmSettings
from rx90tui.core.events import Event, JointsSampled, SampleReceived
from rx90tui.core.platforms import FOB, OPTO, SOURIS
from rx90tui.drivers.optotrak import rigid_fit
from rx90tui.errors import ConfigError
from rx90tui.record.format import SessionFormatError, SessionReader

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


def _project_rotation(m: np.ndarray) -> np.ndarray:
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
    rx, ry = _project_rotation(vx), _project_rotation(vy)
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


# -- pairs from a recorded session ---------------------------------------------------------------
@dataclass(frozen=True)
class StillPair:
    """One stationary instant of a session: the arm's measured joints (rad, the configured
    convention) and the site's mean sample there (sensor_in_tracker), with when (s)."""

    t_s: float
    joints_rad: tuple[float, ...]
    sensor_in_tracker: Pose
    samples: int


def stationary_pairs(
    events: Iterable[Event],
    site: int,
    still_s: float = 1.0,
    joint_tol_rad: float = 1e-4,
    sample_tol_m: float = 0.002,
) -> tuple[list[StillPair], list[str]]:
    """The instants where the arm stood still for ``still_s`` (every measured joint within
    ``joint_tol_rad`` of the first) and the site's samples there: ``(pairs, skipped)``.

    A stillness whose samples spread more than ``sample_tol_m`` RMS (the sensor moved, or the
    tracker lost it) or that has fewer than 3 samples is skipped, with the reason.
    """
    pairs: list[StillPair] = []
    skipped: list[str] = []
    start: tuple[float, np.ndarray] | None = None
    last_t = 0.0
    samples: list[tuple[float, ...]] = []

    def close(end_t: float) -> None:
        if start is None or end_t - start[0] < still_s:
            return
        at = f"still at t={start[0]:.2f} s for {end_t - start[0]:.1f} s"
        if len(samples) < 3:
            skipped.append(f"{at}: {len(samples)} site samples (3 needed)")
            return
        values = np.array(samples)
        positions = values[:, 1:4]
        deviations = positions - positions.mean(axis=0)
        spread = math.sqrt(float(np.mean(np.sum(deviations * deviations, axis=1))))
        if spread > sample_tol_m:
            skipped.append(f"{at}: the site's samples spread {1000 * spread:.1f} mm RMS")
            return
        rotation = _project_rotation(sum(rpy_to_matrix(*v[4:7]) for v in values))
        pose = Pose(positions.mean(axis=0), rotation)
        pairs.append(StillPair(start[0], tuple(start[1].tolist()), pose, len(samples)))

    for event in events:
        payload = event.payload
        if isinstance(payload, JointsSampled):
            q = np.asarray(payload.measured_rad, dtype=float)
            if start is None or np.max(np.abs(q - start[1])) > joint_tol_rad:
                close(last_t)
                start, samples = (event.t, q), []
            last_t = event.t
        elif (
            isinstance(payload, SampleReceived)
            and payload.site == site
            and start is not None
            and len(payload.values) == 7
            and all(map(math.isfinite, payload.values))
        ):
            samples.append(tuple(payload.values))
    close(last_t)
    return pairs, skipped


# -- from a session file to a result: the command and the console share this -------------------
@dataclass(frozen=True)
class SessionCalibration:
    """What registering ``site`` from the session file ``session`` gave.

    ``registration`` is None when it was refused before a solution (``refusal`` says why:
    the file, too few still instants, a degenerate set); with a solution, ``refusal`` is set
    when its residual is over ``max_rms_m`` (the solution is shown, not written).
    ``refusal_kind`` is ``file``, ``too-few``, ``degenerate`` or ``residual`` (None: fine).
    """

    site: str
    session: str
    pairs: tuple[StillPair, ...]
    skipped: tuple[str, ...]
    registration: Registration | None
    refusal: str | None
    refusal_kind: str | None
    max_rms_m: float

    @property
    def writable(self) -> bool:
        """A solution within the residual limit: it may go into the configuration file."""
        return self.registration is not None and self.refusal is None

    def comment(self, when: str) -> str:
        """The comment written above the table (``when``: the local date and time)."""
        reg = self._solved()
        return (
            f"rx90tui calibrate {when}: {reg.method}, {len(self.pairs)} positions, "
            f"residual {1000 * reg.rms_position_m:.2f} mm RMS"
        )

    def table_lines(self) -> list[str]:
        """The ``[teleop.calibration.<site>]`` table as it would be written (6 decimals)."""
        xyz, rpy = self._solved().xyz_rpy()
        return [
            f"[teleop.calibration.{self.site}]",
            f"xyz_m = [{', '.join(f'{v:.6f}' for v in xyz)}]",
            f"rpy_rad = [{', '.join(f'{v:.6f}' for v in rpy)}]",
        ]

    def report_lines(self) -> list[str]:
        """The method, the residual per still instant (mm, and deg for the hand-eye method),
        overall, and the solved sensor offset: what the command prints and the console shows."""
        reg = self._solved()
        rotation = reg.rms_rotation_rad is not None
        lines = [f"method: {reg.method}; residual per still instant:"]
        for pair, r in zip(self.pairs, reg.residuals, strict=True):
            extra = f"  {math.degrees(r.rotation_rad or 0.0):6.3f} deg" if rotation else ""
            lines.append(f"  t={pair.t_s:10.2f} s  {1000 * r.position_m:7.3f} mm{extra}")
        overall = f"overall: {1000 * reg.rms_position_m:.3f} mm RMS"
        if reg.rms_rotation_rad is not None:
            overall += f", {math.degrees(reg.rms_rotation_rad):.3f} deg RMS"
        lines.append(overall)
        if reg.method == "hand-eye":
            lines.append(
                "sensor in flange: xyz_m = ["
                + ", ".join(f"{v:.6f}" for v in reg.sensor_in_flange.position_m)
                + "]"
            )
        return lines

    def _solved(self) -> Registration:
        if self.registration is None:
            raise ValueError(f"no solution: {self.refusal}")
        return self.registration


def calibrate_session(
    session: str | Path,
    site: str,
    arm: ArmSettings,
    *,
    offset_m: Sequence[float] | None = None,
    still_s: float = 1.0,
    max_rms_m: float = DEFAULT_MAX_RMS_M,
) -> SessionCalibration:
    """Register the tracker ``site`` (``opto``, ``fob``, ``souris``) from a recorded session:
    its still instants, the flange poses of the measured joints (``arm``'s model), then point
    registration when ``offset_m`` (the sensor in the flange frame, m) is given, else the
    hand-eye problem. Never raises for a bad file or set: the result says why it was refused.

    Reads the file and builds its own :class:`ArmModel`, so it may run on any thread (a
    console worker): Pinocchio's work area is per model, never shared with the daemon's.
    """
    name = str(session)

    def refused(
        kind: str, why: str, pairs: Sequence[StillPair] = (), skipped: Sequence[str] = ()
    ) -> SessionCalibration:
        return SessionCalibration(
            site, name, tuple(pairs), tuple(skipped), None, why, kind, max_rms_m
        )

    if site not in TRACKER_SITES:
        raise ValueError(f"{site!r} is not a tracker ({', '.join(TRACKER_SITES)})")
    try:
        pairs, skipped = stationary_pairs(SessionReader(session), TRACKER_SITES[site], still_s)
    except SessionFormatError as exc:
        return refused("file", str(exc))
    if len(pairs) < MIN_PAIRS:
        return refused(
            "too-few",
            f"{len(pairs)} still instants with {site} samples in {name} "
            f"(at least {MIN_PAIRS} needed): stand the arm still at more positions while "
            "recording",
            pairs,
            skipped,
        )
    model = ArmModel(arm)
    flanges = [model.flange_pose(np.asarray(p.joints_rad)) for p in pairs]
    sensors = [p.sensor_in_tracker for p in pairs]
    try:
        if offset_m is not None:
            reg = register_points(flanges, sensors, Pose(np.asarray(offset_m, float), np.eye(3)))
        else:
            reg = register_hand_eye(flanges, sensors)
    except DegenerateSet as exc:
        return refused(
            "degenerate", f"degenerate set of {len(pairs)} positions: {exc}", pairs, skipped
        )
    refusal = kind = None
    if not reg.rms_position_m <= max_rms_m:  # a NaN residual is refused too
        kind = "residual"
        refusal = (
            f"residual {1000 * reg.rms_position_m:.2f} mm RMS over the limit "
            f"{1000 * max_rms_m:g} mm: not written (a pair taken while something moved, or a "
            "wrong offset)"
        )
    return SessionCalibration(
        site, name, tuple(pairs), tuple(skipped), reg, refusal, kind, max_rms_m
    )


# -- writing the result into the configuration file ----------------------------------------------
class CalibrationWriteError(Exception):
    """The configuration file was not changed (the reason says why)."""


def _calibration_header(site: str) -> re.Pattern[str]:
    return re.compile(rf"^\s*\[\s*teleop\s*\.\s*calibration\s*\.\s*{site}\s*\]\s*(#.*)?$")


def write_calibration(
    path: str | Path,
    site: str,
    xyz_m: Sequence[float],
    rpy_rad: Sequence[float],
    comment: str,
) -> Path:
    """Write ``[teleop.calibration.<site>]`` into the configuration file ``path``, keeping
    the rest of the file as it is; the previous file is kept as ``FILE.bak``. Returns it.

    The new text is first written beside the file and loaded as a configuration: only if it
    is valid and holds exactly these values does it replace the file. Raises
    :class:`CalibrationWriteError` (the file untouched) otherwise.
    """
    from rx90tui.config import load_config

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationWriteError(f"cannot read {path}: {exc.strerror or exc}") from None
    keys = [
        f"# {comment}\n",
        f"xyz_m = [{', '.join(repr(float(v)) for v in xyz_m)}]\n",
        f"rpy_rad = [{', '.join(repr(float(v)) for v in rpy_rad)}]\n",
    ]
    lines = text.splitlines(keepends=True)
    header = _calibration_header(site)
    at = next((i for i, line in enumerate(lines) if header.match(line)), None)
    if at is not None:
        end = next(
            (j for j in range(at + 1, len(lines)) if lines[j].lstrip().startswith("[")),
            len(lines),
        )
        kept = [
            line
            for line in lines[at + 1 : end]
            if not re.match(r"\s*(xyz_m|rpy_rad)\s*=", line)
            and not line.lstrip().startswith("# rx90tui calibrate")
        ]
        new_lines = lines[: at + 1] + keys + kept + lines[end:]
    else:
        if lines and not lines[-1].endswith("\n"):
            lines[-1] += "\n"
        new_lines = [*lines, "\n", f"[teleop.calibration.{site}]\n", *keys]
    new_text = "".join(new_lines)
    trial = path.with_name(path.name + ".calibrate-new")
    try:
        trial.write_text(new_text, encoding="utf-8")
        try:
            got = load_config(trial).teleop.calibration[site]
        except ConfigError as exc:
            raise CalibrationWriteError(
                f"{path}: the edited file would not be a valid configuration ({exc}); "
                f"add [teleop.calibration.{site}] by hand"
            ) from None
        if got.xyz_m != tuple(map(float, xyz_m)) or got.rpy_rad != tuple(map(float, rpy_rad)):
            raise CalibrationWriteError(
                f"{path}: [teleop.calibration.{site}] is written in a form this command does "
                "not edit (an inline table, dotted keys or a multi-line array): edit it by hand"
            )
        backup = path.with_name(path.name + ".bak")
        shutil.copy2(path, backup)
        os.replace(trial, path)
    except OSError as exc:
        raise CalibrationWriteError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        trial.unlink(missing_ok=True)
    return backup


__all__ = [
    "DEFAULT_MAX_RMS_M",
    "MIN_PAIRS",
    "TRACKER_SITES",
    "CalibrationWriteError",
    "DegenerateSet",
    "PairResidual",
    "Registration",
    "SessionCalibration",
    "StillPair",
    "calibrate_session",
    "check_orientations",
    "check_positions",
    "register_hand_eye",
    "register_points",
    "stationary_pairs",
    "write_calibration",
]
