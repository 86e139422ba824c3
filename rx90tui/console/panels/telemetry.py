"""Telemetry panel: the six joints now, where each stands in its range, the flange pose, a plot.

The table is one line-API widget (:class:`JointTable`): the panel builds its nine lines as
Rich segments with styles made once, and the widget hands them to the compositor as they are.
Going through ``Static.update`` instead (Rich ``Text`` → Textual ``Content`` → wrapping →
strips) cost about twice the UI thread's time per redraw, and the UI thread's time holding
the GIL is what the daemon's control thread waits behind (``bench/console_latency.py``).

Values are redrawn at the refresh rate (10 Hz); the strip charts, which span seconds, at
:data:`CHART_EVERY` times less, from at most :data:`CHART_SAMPLES_PER_COLUMN` readings a
column. Forward kinematics runs on the UI thread's own :class:`~rx90tui.arm.model.ArmModel`
(one Pinocchio work area per thread), not on the daemon's.
"""

from __future__ import annotations

import math
from typing import Any

from rich.segment import Segment
from rich.style import Style
from textual.app import ComposeResult
from textual.strip import Strip
from textual.widget import Widget

from rx90tui.arm.model import ArmModel
from rx90tui.console.bridge import JointReading, Snapshot
from rx90tui.console.format import display_deg, range_bar, strip_chart
from rx90tui.console.link import ConsoleBridge
from rx90tui.console.panels.base import Panel

#: Seconds of history in the strip charts.
PLOT_SECONDS = 10.0
#: Smallest vertical span of a strip chart (deg): an arm at rest draws a flat line.
PLOT_MIN_SPAN_DEG = 2.0
RANGE_BAR_WIDTH = 18
#: The strip charts are recomputed every this many refreshes (10 Hz / 4: 2.5 Hz).
CHART_EVERY = 4
#: Readings averaged into one chart column at most (the ring holds 50 Hz × 10 s).
CHART_SAMPLES_PER_COLUMN = 2
#: A joint within this many degrees of an end of its range is drawn in red.
NEAR_END_DEG = 5.0
#: Commanded − measured beyond this (deg) is drawn in yellow.
DIFF_WARN_DEG = 0.5

_BOLD = Style(bold=True)
_PLAIN = Style()
_CHART = Style(color="green")
_BAR = Style(color="cyan")
_BAR_NEAR_END = Style(color="red", bold=True)
_DIFF_WARN = Style(color="yellow")


class JointTable(Widget):
    """A fixed block of lines drawn as given: no markup, no wrapping, no layout on redraw."""

    DEFAULT_CSS = """
    JointTable { height: 9; width: 100%; }
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._lines: list[list[Segment]] = [[Segment("no joint reading yet")]]

    def set_lines(self, lines: list[list[Segment]]) -> None:
        """Show ``lines`` (one list of segments each); repaints without a layout pass."""
        if lines != self._lines:
            self._lines = lines
            self.refresh()

    @property
    def text(self) -> str:
        """What the table shows, as plain text (one line each)."""
        return "\n".join("".join(s.text for s in line) for line in self._lines)

    def render_line(self, y: int) -> Strip:
        width, base = self.size.width, self.rich_style  # the widget's colours under each line
        if y >= len(self._lines):
            return Strip.blank(width, base)
        return Strip(self._lines[y]).crop_extend(0, width, None).apply_style(base)


class TelemetryPanel(Panel):
    """Read-only; redrawn only while shown."""

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        super().__init__(bridge, model, **kwargs)
        self._charts: list[str] = []
        self._ticks = 0
        self._table: JointTable | None = None

    def compose(self) -> ComposeResult:
        self._table = JointTable(id="telemetry-table")
        yield self._table

    def update_view(self, snap: Snapshot) -> None:
        reading = self.bridge.latest_joints()
        if reading is None or self._table is None:
            return
        settings = self.bridge.config.arm
        lo_deg, hi_deg = settings.joint_min_deg, settings.joint_max_deg
        fixed = 4 + 9 + RANGE_BAR_WIDTH + 1 + 10 + 2
        plot_width = max(0, self.size.width - fixed - 2)
        head = f"{'':4}{'deg':>8} {'range':^{RANGE_BAR_WIDTH}} {'cmd−meas':>10}"
        if plot_width >= 8:
            head += f"  last {PLOT_SECONDS:g} s"
        lines: list[list[Segment]] = [[Segment(head, _BOLD)]]
        self._ticks += 1
        if plot_width < 8:
            self._charts = []
        elif self._ticks % CHART_EVERY == 1 or len(self._charts) != 6:
            self._charts = self._draw_charts(plot_width)
        for j in range(6):
            q_deg = math.degrees(reading.measured_rad[j])
            diff_deg = math.degrees(reading.commanded_rad[j] - reading.measured_rad[j])
            near_end = min(q_deg - lo_deg[j], hi_deg[j] - q_deg) < NEAR_END_DEG
            row = [
                Segment(f"J{j + 1}  {q_deg:+8.2f} ", _PLAIN),
                Segment(
                    range_bar(q_deg, lo_deg[j], hi_deg[j], RANGE_BAR_WIDTH),
                    _BAR_NEAR_END if near_end else _BAR,
                ),
                Segment(
                    f" {diff_deg:+9.3f}°", _DIFF_WARN if abs(diff_deg) > DIFF_WARN_DEG else _PLAIN
                ),
            ]
            if self._charts:
                row += [Segment("  ", _PLAIN), Segment(self._charts[j], _CHART)]
            lines.append(row)
        lines.append([Segment("flange ", _BOLD), Segment(self._pose_text(reading), _PLAIN)])
        self._table.set_lines(lines)

    def _draw_charts(self, plot_width: int) -> list[str]:
        """The six strip charts (deg), from at most a few readings per column."""
        history = self.bridge.joint_history(PLOT_SECONDS)
        step = max(1, len(history) // (plot_width * CHART_SAMPLES_PER_COLUMN))
        if step > 1:
            history = history[len(history) - 1 :: -step][::-1]  # keep the newest reading
        return [
            strip_chart(
                [math.degrees(r.measured_rad[j]) for r in history], plot_width, PLOT_MIN_SPAN_DEG
            )
            for j in range(6)
        ]

    def _pose_text(self, reading: JointReading) -> str:
        pose = self.model.flange_pose(reading.measured_rad)
        x, y, z, roll, pitch, yaw = pose.to_xyz_rpy()
        # one line at 80 columns: x y z in mm, then roll pitch yaw in degrees
        return (
            f"xyz {x * 1000:+7.1f} {y * 1000:+7.1f} {z * 1000:+7.1f} mm  "
            f"rpy {display_deg(roll):+7.2f} {display_deg(pitch):+7.2f} {display_deg(yaw):+7.2f}°"
        )
