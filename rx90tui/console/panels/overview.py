"""The overview: on a big terminal (≥ :data:`OVERVIEW_SIZE`), what an operator watches at once,
beside the tabbed panels: the arm picture, the joint bars, the last log lines (wrapped, so a
rejection's reason reads whole). The status line (with the holds) stays above everything and
the first panel, Parameters, toggles in place on the left.

At 80×24 it is not displayed (the tabbed panels stay as they are) and costs nothing: the app
updates it only while it is shown.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from rich.segment import Segment
from rich.style import Style
from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Vertical
from textual.widgets import Static

from rx90tui.arm.model import ArmModel
from rx90tui.console.bridge import Snapshot
from rx90tui.console.format import range_bar
from rx90tui.console.link import ConsoleBridge
from rx90tui.console.panels.arm import ArmPicture, ArmView
from rx90tui.console.panels.log import format_line
from rx90tui.console.panels.telemetry import NEAR_END_DEG, JointTable

#: The smallest terminal (columns, rows) that shows the overview beside the panels.
OVERVIEW_SIZE = (120, 40)
#: The overview's arm picture and joint bars are redrawn every this many UI refreshes (10 Hz / 2:
#: 5 Hz): drawn beside a panel all the time, each repaint of the picture costs the UI thread
#: ~10 ms of Textual's compositing at 120×40, which the daemon's control thread waits behind
#: (``bench/console_latency.py``); the Arm panel redraws at the full 10 Hz.
OVERVIEW_EVERY = 2
#: Log lines the overview keeps (it shows as many of the newest as fit, wrapped).
LOG_TAIL = 12
_BAR = Style(color="cyan")
_BAR_NEAR_END = Style(color="red", bold=True)  # as the Telemetry panel's bars
_LEVEL_STYLES = {"WARNING": "yellow", "ERROR": "bold red", "CRITICAL": "bold red"}


def wants_overview(width: int, height: int) -> bool:
    """Whether a terminal of ``width`` × ``height`` cells shows the overview."""
    return width >= OVERVIEW_SIZE[0] and height >= OVERVIEW_SIZE[1]


class Overview(Vertical):
    """The arm, the joints, the log tail (see the module docstring)."""

    DEFAULT_CSS = """
    Overview { width: 1fr; height: 100%; border-left: vkey $panel; padding: 0 0 0 1; }
    Overview #overview-arm { height: 1fr; min-height: 14; }
    Overview #overview-joints { height: 3; }
    Overview #overview-log { height: 10; }
    """

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.bridge = bridge
        self.picture = ArmPicture(id="overview-arm")
        self.arm = ArmView(bridge, model, self.picture)
        # a line-API widget, as the Telemetry panel's: Static.update costs twice the time
        self._joints = JointTable(id="overview-joints")
        self._log = Static("", id="overview-log")
        self._tail: deque[str] = deque(maxlen=LOG_TAIL)
        self._tail_styles: deque[str] = deque(maxlen=LOG_TAIL)
        self._seq = 0
        self._log_shown = -1
        self._ticks = 0
        self._version = -1

    def compose(self) -> ComposeResult:
        yield self.picture
        yield self._joints
        yield self._log

    def update_view(self, snap: Snapshot) -> None:
        """Redraw what changed (the app calls this at its refresh rate while shown)."""
        self._ticks += 1
        if self._ticks % OVERVIEW_EVERY == 1 or snap.version != self._version:
            self._version = snap.version  # a change of state shows at once
            self.arm.update(snap)
            self._update_joints()
        self._update_log()

    def _update_joints(self) -> None:
        reading = self.bridge.latest_joints()
        if reading is None:
            return
        arm = self.bridge.config.arm
        bar_width = max(6, min(24, self.size.width // 2 - 14))
        lines: list[list[Segment]] = []
        for j in range(6):
            q_deg = math.degrees(reading.measured_rad[j])
            lo, hi = arm.joint_min_deg[j], arm.joint_max_deg[j]
            near = min(q_deg - lo, hi - q_deg) < NEAR_END_DEG
            if j % 2 == 0:
                lines.append([])
            else:
                lines[-1].append(Segment("  "))
            lines[-1] += [
                Segment(f"J{j + 1} {q_deg:+7.1f}° "),
                Segment(range_bar(q_deg, lo, hi, bar_width), _BAR_NEAR_END if near else _BAR),
            ]
        self._joints.set_lines(lines)  # repaints only if changed, without a layout pass

    def _update_log(self) -> None:
        for line in self.bridge.log_since(self._seq):
            self._seq = line.seq
            self._tail.append(format_line(line))
            self._tail_styles.append(_LEVEL_STYLES.get(line.level_name, ""))
        if self._seq == self._log_shown:
            return
        self._log_shown = self._seq
        # The newest lines that fit once wrapped (the widget's height, its width).
        width = max(20, self.size.width - 1)
        rows = max(1, self._log.size.height or 10)
        shown: list[tuple[str, str]] = []
        used = 0
        for line, style in zip(reversed(self._tail), reversed(self._tail_styles), strict=True):
            need = max(1, math.ceil(len(line) / width))
            if used + need > rows and shown:
                break
            shown.append((line, style))
            used += need
        text = Text()
        for i, (line, style) in enumerate(reversed(shown)):
            if i:
                text.append("\n")
            text.append(line, style=style)
        self._log.update(text, layout=False)
