"""What every panel shares: the bridge it was given, cheap text updates, action reporting.

A panel gets what it uses in its constructor (the bridge, the UI thread's arm model) and
never reaches up to the app: it works inside any Textual app, and ``console/app.py`` is the
only module that knows every panel. What a panel has to tell the app travels as a message
(:class:`ActionDone`) or as an action string of :mod:`rx90tui.console.actions`.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
from collections.abc import Callable
from typing import Any

from rich.text import Text
from textual.app import App
from textual.binding import Binding
from textual.containers import VerticalScroll
from textual.message import Message
from textual.widget import Widget
from textual.widgets import Static

from rx90tui.arm.model import ArmModel
from rx90tui.console.bridge import Snapshot
from rx90tui.console.link import ConsoleBridge


class ActionDone(Message):
    """The daemon has run an action from the console: the app redraws at once, not at the
    next refresh tick (so the operator sees the effect of a key within a frame)."""

    def __init__(self, what: str) -> None:
        super().__init__()
        self.what = what


def report_outcome(
    node: Widget | App[Any],
    bridge: ConsoleBridge,
    future: concurrent.futures.Future[Any],
    what: str,
    *,
    on_result: Callable[[Any], None] | None = None,
    on_error: Callable[[str], None] | None = None,
) -> None:
    """When the daemon has run an action: post :class:`ActionDone` from ``node`` and call
    ``on_result``; or call ``on_error``, by default a warning in the log and a notification.

    The UI never waits on the daemon: this returns at once, the outcome comes on the UI loop.
    """
    waited = asyncio.wrap_future(future)

    def done(f: asyncio.Future[Any]) -> None:
        exc = f.exception()
        if exc is not None:
            if on_error is not None:
                on_error(str(exc))
            else:
                why = f"{what}: {exc}"
                bridge.note(f"console: {why}", logging.WARNING)
                node.notify(why, title="refused", severity="error")
            return
        node.post_message(ActionDone(what))
        if on_result is not None:
            on_result(f.result())

    waited.add_done_callback(done)


class Panel(VerticalScroll):
    """A tab's content. :meth:`update_view` is called at the refresh rate while it is shown."""

    #: Escape from any input (or other widget) of the panel gives the keyboard back to the
    #: panel, so its letters and the panel digits act again instead of typing. Inherited by
    #: every panel (Textual merges base-class bindings); an open Select's own Escape, which
    #: closes its menu, comes first since the focused widget is asked first.
    BINDINGS = [Binding("escape", "leave_input", "Back to the panel", show=False)]

    DEFAULT_CSS = """
    Panel { padding: 0 1; }
    Panel .row { height: 1; width: 100%; }
    Panel .message { height: auto; width: 100%; }
    Panel .heading { text-style: bold; height: 1; margin-top: 1; }
    """

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        """``bridge``: the daemon this panel shows and acts on; ``model``: the UI thread's own
        kinematic model (Pinocchio's work area is per thread, so never the daemon's)."""
        super().__init__(**kwargs)
        self.bridge = bridge
        self.model = model
        self._shown: dict[str, object] = {}
        self._widgets: dict[str, Static] = {}
        self.last_version = -1

    def show(self, widget_id: str, content: str | Text) -> None:
        """Update a Static only when its content changed (rendering is what costs).

        A widget of fixed height keeps its size, so it is repainted without a layout pass over
        the whole screen (which costs tens of milliseconds at 120×40).
        """
        key = _key(content)
        if self._shown.get(widget_id) == key:
            return
        self._shown[widget_id] = key
        widget = self._widgets.get(widget_id)
        if widget is None:
            widget = self._widgets[widget_id] = self.query_one(f"#{widget_id}", Static)
        widget.update(content, layout=not fixed_height(widget))

    def update_view(self, snap: Snapshot) -> None:
        """Redraw from ``snap``; panels skip the work when ``snap.version`` did not change."""

    def action_leave_input(self) -> None:
        """Focus the panel itself (what a typed Input keeps: its text, not yet applied)."""
        self.focus()

    def report(
        self,
        future: concurrent.futures.Future[Any],
        what: str,
        on_result: Callable[[Any], None] | None = None,
        on_error: Callable[[str], None] | None = None,
    ) -> None:
        """When the daemon has run an action: call ``on_result``, or show why it failed."""
        report_outcome(self, self.bridge, future, what, on_result=on_result, on_error=on_error)


def fixed_height(widget: Static) -> bool:
    """Whether the widget's height is a fixed number of lines (its size cannot change)."""
    height = widget.styles.height
    return height is not None and height.is_cells


def _key(content: str | Text) -> object:
    """What identifies a rendering of ``content`` (cheaper than ``Text.markup``)."""
    if isinstance(content, str):
        return content
    return (
        content.plain,
        tuple((span.start, span.end, str(span.style)) for span in content.spans),
        str(content.style),
    )
