"""Log panel: the daemon's log (connections, parameter changes with their source, rejected
lines with their reason, holds, moves), filterable by text and by level."""

from __future__ import annotations

import logging
import textwrap
from typing import Any

from textual import events
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Input, Log, Static

from rx90tui.arm.model import ArmModel
from rx90tui.console.actions import bindings_for
from rx90tui.console.bridge import LOG_LINES_KEPT, LogLine, Snapshot
from rx90tui.console.format import clock_time
from rx90tui.console.link import ConsoleBridge
from rx90tui.console.panels.base import Panel

LEVELS = (
    ("all", logging.DEBUG),
    ("info", logging.INFO),
    ("warning", logging.WARNING),
    ("error", logging.ERROR),
)


def format_line(line: LogLine) -> str:
    """``HH:MM:SS LEVEL   logger: message`` (the logger without its ``rx90tui.`` prefix)."""
    name = line.logger.removeprefix("rx90tui.")
    where = "" if name == "events" else f"{name}: "  # event lines start with their source
    return f"{clock_time(line.wall)} {line.level_name:<7} {where}{line.message}"


#: Columns kept free at the right of the log for its vertical scrollbar (Textual's default
#: ``scrollbar-size-vertical``), so a wrapped line is never cut under it.
SCROLLBAR_COLUMNS = 2
#: A wrapped line's continuation starts under the level (after ``HH:MM:SS ``).
CONTINUATION = " " * 9


def wrap_line(text: str, width: int) -> list[str]:
    """``text`` as lines of at most ``width`` columns, continuations indented; ``width`` 0 or
    less (not laid out yet) leaves it whole."""
    if width <= len(CONTINUATION) + 10 or len(text) <= width:
        return [text]
    return textwrap.wrap(
        text,
        width=width,
        subsequent_indent=CONTINUATION,
        break_on_hyphens=False,
        drop_whitespace=True,
    ) or [text]


def matches(line: LogLine, text: str, min_level: int) -> bool:
    """Whether a line passes the filter (case-insensitive substring, minimum level)."""
    if line.level < min_level:
        return False
    return not text or text.lower() in format_line(line).lower()


class LogPanel(Panel):
    """The log with a text filter and a minimum level (keys: actions.py)."""

    DEFAULT_CSS = """
    LogPanel { overflow-y: hidden; }
    LogPanel .label { width: auto; padding: 0 1 0 0; }
    LogPanel #log-filter { width: 1fr; }
    LogPanel #log-level { width: auto; padding: 0 1; }
    LogPanel Log { height: 1fr; min-height: 5; }
    """

    BINDINGS = bindings_for("log")

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        super().__init__(bridge, model, **kwargs)
        self._lines: list[LogLine] = []
        self._seq = 0
        self._level_index = 0
        self._filter = ""
        #: the width (columns) the shown lines are wrapped to; 0 until laid out
        self._wrap_width = 0

    def compose(self) -> ComposeResult:
        with Horizontal(classes="row"):
            yield Static("filter", classes="label")
            yield Input(
                compact=True,
                id="log-filter",
                placeholder="text to match (e.g. rejected, ihm, SiteM)",
            )
            yield Static("level all", id="log-level")
        yield Log(max_lines=LOG_LINES_KEPT, id="log-view")

    @property
    def min_level(self) -> int:
        return LEVELS[self._level_index][1]

    def action_edit_filter(self) -> None:
        self.query_one("#log-filter", Input).focus()

    def action_cycle_level(self) -> None:
        self._level_index = (self._level_index + 1) % len(LEVELS)
        self.show("log-level", f"level {LEVELS[self._level_index][0]}")
        self._rewrite()

    def on_input_changed(self, event: Input.Changed) -> None:
        if event.input.id == "log-filter":
            self._filter = event.value.strip()
            self._rewrite()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if event.input.id == "log-filter":
            event.stop()
            self.query_one("#log-view", Log).focus()

    def _wrapped(self, lines: list[LogLine]) -> list[str]:
        """The lines that pass the filter, wrapped to the view's width: a rejection's reason
        is read whole, not cut at the right edge."""
        return [
            part
            for x in lines
            if matches(x, self._filter, self.min_level)
            for part in wrap_line(format_line(x), self._wrap_width)
        ]

    def _rewrite(self) -> None:
        view = self.query_one("#log-view", Log)
        view.clear()
        view.write_lines(self._wrapped(self._lines))

    def on_resize(self, _event: events.Resize) -> None:
        # Shown, or the terminal resized: wrap every line again to the new width.
        width = self.query_one("#log-view", Log).size.width - SCROLLBAR_COLUMNS
        if width != self._wrap_width:
            self._wrap_width = width
            self._rewrite()

    def visible_lines(self) -> list[str]:
        """The lines the filter lets through (what the Log widget shows)."""
        return [format_line(x) for x in self._lines if matches(x, self._filter, self.min_level)]

    def poll(self) -> None:
        """Fetch the new log lines (cheap when there are none); called even while hidden."""
        new = self.bridge.log_since(self._seq)
        if not new:
            return
        self._seq = new[-1].seq
        self._lines.extend(new)
        if len(self._lines) > LOG_LINES_KEPT:
            del self._lines[: len(self._lines) - LOG_LINES_KEPT]
        shown = self._wrapped(new)
        if shown:
            self.query_one("#log-view", Log).write_lines(shown)

    def update_view(self, snap: Snapshot) -> None:
        self.poll()
