"""``rx90tui session plot``: the six joints versus time, drawn by matplotlib (SVG or PNG).

One panel a joint: measured angle (solid) and commanded angle (dashed), in degrees in the
configured joint convention (SPEC §6), against seconds since the recording started; safety
events and holds being set are marked by a red vertical line on every panel. When the session
holds master-site samples, a seventh panel shows the tracker's hand position x, y, z (mm, the
site's frame): live (solid, as received) and delayed (dashed, as teleoperation applied it:
arrival + ``Retard``, see :class:`rx90tui.record.topics.DelayLine`). The last panel is the
nearest distance between the arm's bodies and the scene (or the arm itself) at the commanded
joints, in mm, with the slowdown and stop distances (docs/scene.md): the arm and scene of the
session's header, as ``session export --mcap`` takes them.

matplotlib is the optional extra ``rx90tui[plot]``; without it :func:`plot_session` raises
:class:`~rx90tui.record.extras.MissingExtraError` naming the extra. Only its object-oriented
API is used (a ``Figure`` on the Agg canvas, no ``pyplot``): no GUI, no global state.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rx90tui.arm.collision import CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.arm.settings import ArmSettings
from rx90tui.core.events import HoldChanged, JointsSampled, SafetyActed, SampleReceived
from rx90tui.record.extras import PLOT_EXTRA, import_extra
from rx90tui.record.format import SessionReader
from rx90tui.record.topics import DelayLine

MEASURED_COLOR, COMMANDED_COLOR, SAFETY_COLOR = "#1f77b4", "#ff7f0e", "#d62728"
XYZ_COLORS = ("#1f77b4", "#2ca02c", "#9467bd")
DISTANCE_COLOR, SLOWDOWN_COLOR = "#8c564b", "#bcbd22"
#: Figure size (inches) and resolution of a PNG (dots per inch): 1200 × 1000 pixels.
FIGSIZE_IN, PNG_DPI = (12.0, 10.0), 100


@dataclass(frozen=True)
class JointSeries:
    """The joints of a session: ``t_s`` (N,) seconds since the recording started;
    ``commanded_deg`` and ``measured_deg`` (N, 6) degrees; ``safety_t_s`` when a safety event
    acted or a hold was set. The hand of the most sampled site: ``hand_site``, live samples
    at ``live_t_s`` (M,) with ``live_mm`` (M, 3) x y z in mm, delayed ones likewise."""

    t_s: np.ndarray
    commanded_deg: np.ndarray
    measured_deg: np.ndarray
    safety_t_s: list[float] = field(default_factory=list)
    hand_site: int | None = None
    live_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    live_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    delayed_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    delayed_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    #: the nearest pair's distance at each commanded sample (N,), mm; the proximity rules, mm
    distance_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    slowdown_mm: float = 100.0
    stop_mm: float = 20.0


def load_joint_series(path: str | Path) -> JointSeries:
    """The ``joints`` events of session ``path`` (events with fewer than six joints skipped),
    its safety marks and its master-site hand positions, live and delayed."""
    reader = SessionReader(path)
    header = reader.header
    start_t = reader.start_t
    t: list[float] = []
    commanded: list[list[float]] = []
    measured: list[list[float]] = []
    safety: list[float] = []
    retard = (header.get("initial", {}).get("fields") or {}).get("Retard", 0.0)
    delay = DelayLine(float(retard) if isinstance(retard, int | float) else 0.0)
    live: list[tuple[int, float, list[float]]] = []
    delayed: list[tuple[int, float, list[float]]] = []

    def hand(event: Any) -> tuple[int, list[float]] | None:
        values = event.payload.values
        if len(values) < 4:
            return None
        return event.payload.site, [_float(v) * 1e3 for v in values[1:4]]

    for event in reader:
        for at, sample in delay.due(event.t):
            got = hand(sample)
            if got is not None:
                delayed.append((got[0], at - start_t, got[1]))
        delay.push(event)
        match event.payload:
            case JointsSampled(commanded_rad=c, measured_rad=m) if len(c) >= 6 and len(m) >= 6:
                t.append(event.t - start_t)
                commanded.append([_float(v) for v in c[:6]])
                measured.append([_float(v) for v in m[:6]])
            case SafetyActed() | HoldChanged(active=True):
                safety.append(event.t - start_t)
            case SampleReceived():
                got = hand(event)
                if got is not None:
                    live.append((got[0], event.t - start_t, got[1]))
    shape = (len(t), 6)
    site = Counter(s for s, _, _ in live).most_common(1)[0][0] if live else None

    def columns(rows: list[tuple[int, float, list[float]]]) -> tuple[np.ndarray, np.ndarray]:
        mine = [(when, xyz) for s, when, xyz in rows if s == site]
        times = np.asarray([when for when, _ in mine], dtype=float)
        return times, np.asarray([xyz for _, xyz in mine], dtype=float).reshape(len(mine), 3)

    live_t, live_mm = columns(live)
    delayed_t, delayed_mm = columns(delayed)
    collision = _recorded_collision(header)
    distance_mm = np.array(
        [
            collision.proximity(np.asarray(row)).distance_m * 1e3
            if all(map(math.isfinite, row))
            else math.nan
            for row in commanded
        ]
    )
    return JointSeries(
        np.asarray(t, dtype=float),
        np.degrees(np.asarray(commanded, dtype=float).reshape(shape)),
        np.degrees(np.asarray(measured, dtype=float).reshape(shape)),
        safety,
        site,
        live_t,
        live_mm,
        delayed_t,
        delayed_mm,
        distance_mm,
        collision.slowdown_m * 1e3,
        collision.stop_m * 1e3,
    )


def _recorded_collision(header: dict[str, Any]) -> CollisionModel:
    """The collision model of the session's recorded arm and scene (else the defaults)."""
    from rx90tui.record.mcap_export import recorded_arm, recorded_scene
    from rx90tui.scene.settings import SceneSettings

    arm, _ = recorded_arm(header, ArmSettings())
    return CollisionModel(ArmModel(arm), recorded_scene(header, SceneSettings()))


def _float(value: object) -> float:
    return float(value) if isinstance(value, int | float) else math.nan  # null: a gap


def draw(series: JointSeries, title: str) -> Any:
    """The figure (a matplotlib ``Figure``): six joint panels, the hand's if any, then the
    nearest distance."""
    figure_mod = import_extra("matplotlib.figure", "matplotlib", PLOT_EXTRA)
    has_hand = len(series.live_t_s) > 0
    rows = (7 if has_hand else 6) + 1
    fig = figure_mod.Figure(figsize=FIGSIZE_IN, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True)
    fig.suptitle(title)
    for joint in range(6):
        ax = axes[joint]
        for values, color, width, style, label in (
            (series.measured_deg, MEASURED_COLOR, 1.5, "-", "measured"),
            (series.commanded_deg, COMMANDED_COLOR, 1.0, "--", "commanded"),
        ):
            ax.plot(
                series.t_s, values[:, joint], color=color, linewidth=width, linestyle=style,
                label=label,
            )  # fmt: skip
        ax.set_ylabel(f"J{joint + 1} (deg)")
    if has_hand:
        ax = axes[6]
        for i, axis in enumerate("xyz"):
            ax.plot(
                series.live_t_s,
                series.live_mm[:, i],
                color=XYZ_COLORS[i],
                linewidth=1.2,
                label=f"{axis} live",
            )
            ax.plot(
                series.delayed_t_s,
                series.delayed_mm[:, i],
                color=XYZ_COLORS[i],
                linewidth=1.0,
                linestyle="--",
                label=f"{axis} delayed",
            )
        ax.set_ylabel(f"site {series.hand_site} hand (mm)")
        ax.legend(loc="upper right", ncol=6, fontsize="small")
    ax = axes[-1]
    ax.plot(series.t_s, series.distance_mm, color=DISTANCE_COLOR, linewidth=1.2, label="nearest")
    ax.axhline(series.slowdown_mm, color=SLOWDOWN_COLOR, linestyle=":", label="slowdown")
    ax.axhline(series.stop_mm, color=SAFETY_COLOR, linestyle=":", label="stop")
    ax.set_ylabel("min distance (mm)")
    ax.legend(loc="upper right", ncol=3, fontsize="small")
    for ax in axes:
        for when in series.safety_t_s:
            ax.axvline(when, color=SAFETY_COLOR, linewidth=1.0, alpha=0.7)
        ax.grid(True, color="#dddddd")
        ax.margins(x=0)
    handles, labels = axes[0].get_legend_handles_labels()
    if series.safety_t_s:
        handles.append(_safety_handle(SAFETY_COLOR))
        labels.append("safety event / hold set")
    axes[0].legend(handles, labels, loc="upper right", ncol=3, fontsize="small")
    axes[-1].set_xlabel("time since the recording started (s)")
    return fig


def _safety_handle(color: str) -> Any:
    lines = import_extra("matplotlib.lines", "matplotlib", PLOT_EXTRA)
    return lines.Line2D([], [], color=color, linewidth=1.0)


def plot_session(path: str | Path, out: str | Path) -> int:
    """Write the joints of session ``path`` to ``out`` (``.svg`` or ``.png``); points plotted.

    Raises ValueError for another extension or a session without ``joints`` events, and
    :class:`~rx90tui.record.extras.MissingExtraError` when matplotlib is not installed.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".svg", ".png"):
        raise ValueError(
            f"{out}: the plot is written as .svg or .png, not {out.suffix or 'no extension'!r}"
        )
    mpl = import_extra("matplotlib", "matplotlib", PLOT_EXTRA)  # before reading a long session
    series = load_joint_series(path)
    if len(series.t_s) == 0:
        raise ValueError(f"{path}: no joints events to plot (was the daemon running?)")
    duration = float(series.t_s[-1])
    fig = draw(series, f"rx90tui session {Path(path).name}: joints, {duration:.1f} s")
    # SVG labels stay text (searchable, editable), not outlines
    with mpl.rc_context({"svg.fonttype": "none"}):
        fig.savefig(out, format=suffix[1:], dpi=PNG_DPI)
    return len(series.t_s)


__all__ = ["JointSeries", "draw", "load_joint_series", "plot_session"]
