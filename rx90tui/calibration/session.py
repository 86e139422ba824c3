"""A recorded session's still instants, registered: what ``rx90tui calibrate`` and the
console's calibration share. Every time shown is in seconds since the recording started, as
``session info`` shows them (the session header's ``t``), never the daemon's clock."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.rotations import rpy_to_matrix
from rx90tui.arm.settings import ArmSettings
from rx90tui.calibration.registration import (
    DEFAULT_MAX_RMS_M,
    MIN_PAIRS,
    TRACKER_SITES,
    DegenerateSet,
    Registration,
    project_rotation,
    register_hand_eye,
    register_points,
)
from rx90tui.core.events import Event, JointsSampled, SampleReceived
from rx90tui.record.format import SessionFormatError, SessionReader


# -- pairs from a recorded session ---------------------------------------------------------------
@dataclass(frozen=True)
class StillPair:
    """One stationary instant of a session: the arm's measured joints (rad, the configured
    convention) and the site's mean sample there (sensor_in_tracker), with when (s since the
    recording started)."""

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
    start_t: float = 0.0,
) -> tuple[list[StillPair], list[str]]:
    """The instants where the arm stood still for ``still_s`` (every measured joint within
    ``joint_tol_rad`` of the first) and the site's samples there: ``(pairs, skipped)``. Their
    times are seconds since ``start_t`` (the recording's start, on the events' clock).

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
        at = f"still at t={start[0] - start_t:.2f} s for {end_t - start[0]:.1f} s"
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
        rotation = project_rotation(sum(rpy_to_matrix(*v[4:7]) for v in values))
        pose = Pose(positions.mean(axis=0), rotation)
        pairs.append(StillPair(start[0] - start_t, tuple(start[1].tolist()), pose, len(samples)))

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
        reader = SessionReader(session)
        pairs, skipped = stationary_pairs(
            reader, TRACKER_SITES[site], still_s, start_t=reader.start_t
        )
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


__all__ = ["SessionCalibration", "StillPair", "calibrate_session", "stationary_pairs"]
