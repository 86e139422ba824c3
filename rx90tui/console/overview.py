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
from rx90tui.console.panels.telemetry import NEAR_END_DEG

#: The smallest terminal (columns, rows) that shows the overview beside the panels.
OVERVIEW_SIZE = (120, 40)
#: Log lines the overview keeps (it shows as many of the newest as fit, wrapped).
LOG_TAIL = 12
_LEVEL_STYLES = {"WARNING": "yellow", "ERROR": "bold red", "CRITICAL": "bold red"}


def wants_overview(width: int, height: int) -> bool:
    """Whether a terminal of ``width`` × ``height`` cells shows the overview."""
    return width >= OVERVIEW_SIZE[0] and height >= OVERVIEW_SIZE[1]


class Overview(Vertical):
    """The arm, the joints, the log tail (see the module docstring)."""

    DEFAULT_CSS = """
    Overview { width: 1fr; height: 100%; border-left: vkey $panel; padding: 0 0 0 1; }
    Overview #overview-arm { height: 1fr; min-height: 14; }
    Overview #overview-joints { height: 6; }
    Overview #overview-log { height: 10; }
    """

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.bridge = bridge
        self.picture = ArmPicture(id="overview-arm")
        self.arm = ArmView(bridge, model, self.picture)
        self._joints = Static("", id="overview-joints")
        self._log = Static("", id="overview-log")
        self._tail: deque[str] = deque(maxlen=LOG_TAIL)
        self._tail_styles: deque[str] = deque(maxlen=LOG_TAIL)
        self._seq = 0
        self._log_shown = -1
        self._joints_shown: str | None = None

    def compose(self) -> ComposeResult:
        yield self.picture
        yield self._joints
        yield self._log

    def update_view(self, snap: Snapshot) -> None:
        """Redraw what changed (the app calls this at its refresh rate while shown)."""
        self.arm.update(snap)
        self._update_joints()
        self._update_log()

    def _update_joints(self) -> None:
        reading = self.bridge.latest_joints()
        if reading is None:
            return
        arm = self.bridge.config.arm
        bar_width = max(6, min(24, self.size.width // 2 - 14))
        text = Text()
        for j in range(6):
            q_deg = math.degrees(reading.measured_rad[j])
            lo, hi = arm.joint_min_deg[j], arm.joint_max_deg[j]
            near = min(q_deg - lo, hi - q_deg) < NEAR_END_DEG
            cell = Text(f"J{j + 1} {q_deg:+7.1f}° ")
            cell.append(range_bar(q_deg, lo, hi, bar_width), style="bold red" if near else "cyan")
            text.append_text(cell)
            text.append("\n" if j % 2 else "  ")
        text.rstrip()
        if text.plain != self._joints_shown:
            self._joints_shown = text.plain
            self._joints.update(text, layout=False)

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
