"""Optotrak: a rigid body's frame from whichever of its markers the camera sees (the original's
``OptoRepere``, made robust to occlusion), and the driver that streams it as P1.

Units: marker coordinates in millimetres (as NDI gives them), in the Optotrak's own frame;
the streamed pose in metres and radians (P1, SPEC §3), ``R = Rz(psi)·Ry(theta)·Rx(phi)``.

- **The body** (:class:`BodyLayout`): each marker's position in the body's frame (mm), from
  configuration (``[optotrak] markers_mm``; 6 markers by default, a cube and a sphere layout
  shipped in ``config/``). The streamed pose is that frame's pose in the Optotrak's frame.
- **A missing marker**: NDI reports an occluded marker as about −3.697e28; any coordinate
  ≤ :data:`MISSING_BELOW_MM` or not finite makes the marker missing.
- **The fit** (:func:`fit_body`): least-squares rigid registration (Kabsch/Horn) on the
  visible markers, with the reflection fix (a mirror image is never returned as a rotation).
  At least 3 visible markers, not collinear (their spread off their best line at least
  ``min_width_mm``), and a residual RMS within ``max_rms_mm``; otherwise the body is *lost*
  with the reason, and nothing is streamed (never a wrong pose).
- **Marker sources**: a replayed marker file (:func:`parse_marker_line`, format below) or the
  simulator (:mod:`rx90tui.sim.optotrak_sim`); :class:`MarkerRecorder` writes the frames a
  driver receives as such a file (``--save-markers``), and :data:`SAMPLE_MARKERS` is one that
  ships with the package. A driver for the real camera (NDI's closed API,
  ``OAPI``) implements one function, :meth:`MarkerSource.next_frame`, returning the next
  :class:`MarkerFrame` (a wrapper of ``DataGetNext3D``); :class:`OptotrakDriver` does the rest.

The marker file: one frame per line, ``time x1 y1 z1 x2 y2 z2 … xN yN zN`` separated by
spaces or tabs — the time in seconds, each marker's coordinates in mm, in the order of the
layout; a missing marker is written as NDI writes it (``-3.697e28``) or as ``nan``. Blank lines
and lines starting with ``#`` are skipped.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, TextIO

import numpy as np

from rx90tui.arm.rotations import matrix_to_rpy
from rx90tui.drivers.plausible import HandLimits, RejectionReport, StepCheck
from rx90tui.drivers.settings import (
    DEFAULT_MARKERS_MM,
    BodyLayout,
    load_layout_file,
    marker_width_mm,
)
from rx90tui.drivers.stream import P1Stream
from rx90tui.protocols.p1_site import PoseSample

#: Any coordinate at or below this (mm) marks a missing marker (NDI writes about −3.697e28).
MISSING_BELOW_MM = -1e28

#: The marker file shipped with the package: 4 s of the simulated default body, with a stretch
#: where it is covered (its header says how it was made).
SAMPLE_MARKERS = Path(__file__).resolve().parent.parent / "data" / "optotrak_sample.markers"


# -- one frame -----------------------------------------------------------------------------------
class MarkerLineError(ValueError):
    """A marker-file line that is not a frame (the reason says why)."""


@dataclass(frozen=True)
class MarkerFrame:
    """One camera frame: its time (s) and each marker's position (N×3, mm; NaN rows missing)."""

    time_s: float
    markers_mm: np.ndarray


def parse_marker_line(line: str, n_markers: int) -> MarkerFrame:
    """``time x1 y1 z1 … xN yN zN`` (s, mm) → a frame; missing markers become NaN rows.

    Raises :class:`MarkerLineError` for a wrong count, a non-number or a non-finite time.
    """
    fields = line.split()
    if len(fields) != 1 + 3 * n_markers:
        raise MarkerLineError(
            f"{len(fields)} fields, expected {1 + 3 * n_markers} (time and x y z of "
            f"{n_markers} markers)"
        )
    try:
        values = [float(f) for f in fields]
    except ValueError:
        bad = next(f for f in fields if not _is_float(f))
        raise MarkerLineError(f"{bad[:20]!r} is not a number") from None
    if not math.isfinite(values[0]):
        raise MarkerLineError("the time is not a finite number")
    markers = np.array(values[1:], dtype=float).reshape(n_markers, 3)
    markers[~visible_mask(markers)] = np.nan
    return MarkerFrame(values[0], markers)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def format_marker_line(frame: MarkerFrame) -> str:
    """A frame as a marker-file line (with its newline) that parses back to the very same
    numbers: ``repr`` is the shortest text that reads back exactly, so a saved file replays
    to the same poses. A missing marker keeps what the source gave (NDI's −3.697e28, NaN)."""
    values = [frame.time_s, *frame.markers_mm.ravel().tolist()]
    return " ".join(repr(float(v)) for v in values) + "\n"


def visible_mask(markers_mm: np.ndarray) -> np.ndarray:
    """Which markers are seen: every coordinate finite and above :data:`MISSING_BELOW_MM`."""
    with np.errstate(invalid="ignore"):
        return np.all(np.isfinite(markers_mm) & (markers_mm > MISSING_BELOW_MM), axis=1)


def rigid_fit(model: np.ndarray, measured: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares ``measured ≈ R·model + t`` (Kabsch/Horn): ``(R, t, rms)``.

    ``R`` is always a proper rotation: when the best orthogonal matrix would be a reflection
    (a mirrored point set, or coplanar points with noise) the singular direction of least
    weight is flipped (Kabsch's fix), and the residual then says how bad the fit is.
    ``rms``: root mean square of the residual distances, in the points' unit.
    """
    cm, cs = model.mean(axis=0), measured.mean(axis=0)
    h = (model - cm).T @ (measured - cs)
    u, _, vt = np.linalg.svd(h)
    d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0 else -1.0
    rotation = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    translation = cs - rotation @ cm
    residual = measured - (model @ rotation.T + translation)
    rms = float(math.sqrt(np.mean(np.sum(residual * residual, axis=1))))
    return rotation, translation, rms


@dataclass(frozen=True)
class BodyFit:
    """The fit of one frame: the body's pose (``rotation``, ``position_mm``) in the Optotrak's
    frame, or ``lost`` with the reason (then the pose is None). ``visible``: markers used."""

    visible: int
    rms_mm: float | None = None
    rotation: np.ndarray | None = None
    position_mm: np.ndarray | None = None
    lost: str | None = None


def fit_body(layout: BodyLayout, markers_mm: np.ndarray) -> BodyFit:
    """The body's pose from the visible markers, or why there is none (see the module doc)."""
    mask = visible_mask(markers_mm)
    n = int(mask.sum())
    if n < 3:
        return BodyFit(n, lost=f"body lost: {n} of {layout.count} markers visible (3 needed)")
    model = np.asarray(layout.markers_mm, dtype=float)[mask]
    width = marker_width_mm(model)
    if width < layout.min_width_mm:
        return BodyFit(
            n,
            lost=f"body lost: the {n} visible markers are collinear "
            f"(width {width:.2f} mm < {layout.min_width_mm:g} mm)",
        )
    rotation, translation, rms = rigid_fit(model, markers_mm[mask])
    if not rms <= layout.max_rms_mm:  # also refuses a NaN
        return BodyFit(
            n,
            rms_mm=rms,
            lost=f"body lost: fit residual {rms:.2f} mm RMS over {layout.max_rms_mm:g} mm "
            f"({n} markers)",
        )
    return BodyFit(n, rms, rotation, translation)


# -- recording the frames ------------------------------------------------------------------------
class MarkerRecorder:
    """``--save-markers``: every frame the driver receives, written as a marker file.

    Buffered (at most ``buffer_bytes`` in memory, written when full) and flushed every
    ``flush_s`` of the ``now`` clock and on :meth:`close`, so a crash loses at most that much
    and a 100 Hz camera does not cost a system call a frame. A write that fails (disk full,
    the file's device gone) is logged once with the file's name, and the recording stops;
    the driver keeps streaming (the operator's poses matter more than their copy).
    """

    def __init__(
        self,
        file: TextIO,
        name: str,
        log: logging.Logger,
        *,
        flush_s: float = 0.5,
        now: Any = time.monotonic,
    ) -> None:
        self.name = name
        self.log = log
        self.flush_s = flush_s
        self.now = now
        self.frames = 0  # frames written
        self.failed: str | None = None  # why the recording stopped (None: it goes on)
        self._file: TextIO | None = file
        self._flushed_at = now()

    @classmethod
    def create(
        cls, path: str | Path, header: str, log: logging.Logger, *, buffer_bytes: int = 65536
    ) -> MarkerRecorder:
        """A new file (an existing one is refused: a recording is never overwritten) that
        starts with ``header`` as ``#`` comment lines. Raises OSError."""
        file = open(path, "x", encoding="ascii", buffering=buffer_bytes)  # noqa: SIM115 (close())
        recorder = cls(file, str(path), log)
        try:
            file.write("".join(f"# {line}\n" for line in header.splitlines()))
            file.flush()
        except OSError:
            file.close()
            raise
        return recorder

    def write(self, frame: MarkerFrame) -> None:
        if self._file is None:
            return
        try:
            self._file.write(format_marker_line(frame))
            self.frames += 1
            now = self.now()
            if now - self._flushed_at >= self.flush_s:
                self._flushed_at = now
                self._file.flush()
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        if self._file is None:
            return
        try:
            self._file.flush()
        except OSError as exc:
            self._fail(exc)
            return
        self._file.close()
        self._file = None
        self.log.info("%d marker frames saved to %s", self.frames, self.name)

    def discard(self) -> None:
        """Close and remove the file (nothing was recorded: the driver could not start)."""
        file, self._file = self._file, None
        if file is not None:
            with contextlib.suppress(OSError):
                file.close()
        with contextlib.suppress(OSError):
            Path(self.name).unlink()

    def _fail(self, exc: OSError) -> None:
        self.failed = exc.strerror or str(exc)
        self.log.error(
            "cannot write marker frames to %s: %s; the recording stops after %d frames "
            "(streaming goes on)",
            self.name,
            self.failed,
            self.frames,
        )
        file, self._file = self._file, None
        if file is not None:
            # the buffer cannot be written: drop it rather than fail again on close
            with contextlib.suppress(OSError):
                file.close()


# -- the driver ----------------------------------------------------------------------------------
class MarkerSource(Protocol):
    """Where frames come from. A real-camera driver implements :meth:`frames` around NDI's
    ``DataGetNext3D`` (one blocking call a frame: run it in a thread, ``asyncio.to_thread``)."""

    def frames(self) -> AsyncIterator[MarkerFrame | MarkerLineError]:
        """Frames as they come (paced by the device or the replay rate); a bad frame is yielded
        as the :class:`MarkerLineError` saying why (it is counted and skipped)."""
        ...


@dataclass
class DriverCounters:
    frames: int = 0
    streamed: int = 0
    lost: int = 0
    bad_lines: int = 0
    implausible: int = 0  # poses a hand cannot have reached from the last one
    visible_hist: dict[int, int] = field(default_factory=dict)


class OptotrakDriver:
    """Frames from ``source`` → :func:`fit_body` → P1 samples on ``stream`` (a
    :class:`~rx90tui.drivers.stream.P1Stream`), or ``device_lost`` with the reason."""

    def __init__(
        self,
        layout: BodyLayout,
        source: MarkerSource,
        stream: P1Stream,
        limits: HandLimits | None = None,
        save_markers: MarkerRecorder | None = None,
    ) -> None:
        self.layout = layout
        self.source = source
        self.stream = stream
        self.save_markers = save_markers
        self.counters = DriverCounters()
        self.log = stream.log
        # the camera's frame times are exact: only frames less than 1 ms apart are floored
        self.steps = StepCheck(limits or HandLimits(min_step_s=0.001))
        self.report = RejectionReport(self.log, "frame")
        self._t0: float | None = None

    def handle(self, frame: MarkerFrame | MarkerLineError) -> bool:
        """One frame in; returns True if a pose was streamed."""
        c = self.counters
        if isinstance(frame, MarkerLineError):
            c.bad_lines += 1
            self.log.warning("frame skipped: %s (%d so far)", frame, c.bad_lines)
            return False
        c.frames += 1
        if self.save_markers is not None:
            self.save_markers.write(frame)  # as received, before anything judges it
        fit = fit_body(self.layout, frame.markers_mm)
        c.visible_hist[fit.visible] = c.visible_hist.get(fit.visible, 0) + 1
        if fit.lost is not None:
            c.lost += 1
            self.stream.device_lost(fit.lost)
            return False
        assert fit.rotation is not None and fit.position_mm is not None
        x, y, z = (fit.position_mm / 1000.0).tolist()
        # a marker swapped or a reflection fitted makes the body jump: a hand cannot
        why = self.steps.check(frame.time_s, (x, y, z), fit.rotation)
        if why is not None:
            c.implausible += 1
            self.report.reject(why, frame.time_s)
            return False
        self.report.tick(frame.time_s)
        phi, theta, psi = matrix_to_rpy(fit.rotation)
        self.stream.send(PoseSample(frame.time_s, x, y, z, phi, theta, psi))
        c.streamed += 1
        return True

    async def run(self) -> None:
        """Until the source ends (a replay's last line) or the task is cancelled."""
        async for frame in self.source.frames():
            self.handle(frame)
        c = self.counters
        self.log.info(
            "source ended: %d frames, %d streamed, %d body lost, %d bad lines, %d implausible",
            c.frames,
            c.streamed,
            c.lost,
            c.bad_lines,
            c.implausible,
        )


class ReplaySource:
    """Frames of a marker file, one every ``1/rate_hz`` s (``rate_hz`` 0: as fast as the
    clients take them). A bad line is yielded as its error, naming the file and the line."""

    def __init__(self, path: str | Path, n_markers: int, rate_hz: float) -> None:
        self.path = Path(path)
        self.n_markers = n_markers
        self.rate_hz = rate_hz

    async def frames(self) -> AsyncIterator[MarkerFrame | MarkerLineError]:
        period = 1.0 / self.rate_hz if self.rate_hz > 0 else 0.0
        t0 = time.monotonic()
        n = 0
        with open(self.path, encoding="ascii", errors="replace") as f:
            for number, line in enumerate(f, 1):
                text = line.strip()
                if not text or text.startswith("#"):
                    continue
                n += 1
                if period:
                    await asyncio.sleep(max(0.0, t0 + n * period - time.monotonic()))
                elif n % 64 == 0:
                    await asyncio.sleep(0)  # let the clients' writers run
                try:
                    yield parse_marker_line(text, self.n_markers)
                except MarkerLineError as exc:
                    yield MarkerLineError(f"{self.path}:{number}: {exc}")


__all__ = [
    "DEFAULT_MARKERS_MM",
    "MISSING_BELOW_MM",
    "BodyFit",
    "BodyLayout",
    "MarkerFrame",
    "MarkerLineError",
    "MarkerRecorder",
    "MarkerSource",
    "OptotrakDriver",
    "ReplaySource",
    "SAMPLE_MARKERS",
    "fit_body",
    "format_marker_line",
    "load_layout_file",
    "marker_width_mm",
    "parse_marker_line",
    "rigid_fit",
    "visible_mask",
]
