"""Parameters panel: the eleven ``IHM_Param`` parameters, each with who changed it last.

Toggles for the eight 0/1 parameters, a selector for ``SiteM`` and inputs for ``CoefDem`` and
``Retard``. Every value is validated here (``rx90tui.protocols.ihm_param.validate_param``) before it is
sent: a bad one is refused with a message and never reaches the daemon.
"""

from __future__ import annotations

import concurrent.futures
import logging
from collections.abc import Callable
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal
from textual.screen import ModalScreen
from textual.widgets import Checkbox, Input, Select, Static

from rx90tui.arm.model import ArmModel
from rx90tui.console.actions import REAL_PARAM_KEYS, TOGGLE_KEYS, bindings_for
from rx90tui.console.bridge import Snapshot
from rx90tui.console.format import clock_time, parse_number
from rx90tui.console.link import ConsoleBridge
from rx90tui.console.panels.base import Panel
from rx90tui.protocols.ihm_param import FIELD_BY_NAME, SITE_NAMES, ParamValueError


class Flag(Checkbox):
    """A checkbox whose mark is a plain ``X`` or blank: readable without colours."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.BUTTON_INNER = "X" if self.value else " "

    def watch_value(self) -> None:
        self.BUTTON_INNER = "X" if self.value else " "
        super().watch_value()


class SitePicker(ModalScreen[int | None]):
    """Choose ``SiteM`` by its digit (0 Optotrak … 3 IHM); Escape keeps the current site."""

    DEFAULT_CSS = """
    SitePicker { align: center middle; }
    SitePicker > Static { width: 44; height: auto; border: thick $accent; background: $surface; padding: 0 1; }
    """
    BINDINGS = [
        *(Binding(str(n), f"pick({n})", label, show=False) for n, label in SITE_NAMES.items()),
        Binding("escape", "pick(None)", "Keep the site"),
    ]

    def __init__(self, current: int | None) -> None:
        super().__init__()
        self.current = current

    def compose(self) -> ComposeResult:
        rows = [
            f"[b]{n}[/b] {label}{'  (current)' if n == self.current else ''}"
            for n, label in SITE_NAMES.items()
        ]
        yield Static(
            "Master site (SiteM): press its digit\n\n" + "\n".join(rows) + "\n\n[b]Esc[/b] keep it"
        )

    def action_pick(self, site: int | None) -> None:
        self.dismiss(site)


class ParametersPanel(Panel):
    """Fields 1-11. Keys (actions.py): the letter beside each toggle, next site, edit a real."""

    DEFAULT_CSS = """
    ParametersPanel Checkbox { width: 22; }
    ParametersPanel .param-label { width: 22; }
    ParametersPanel .real-input { width: 14; }
    ParametersPanel Select { width: 26; }
    /* who changed it, when, and what it is: wrapped on a second line, never cut (issue 18) */
    ParametersPanel .row { height: auto; }
    ParametersPanel .source { width: 1fr; height: auto; color: $text-muted; }
    ParametersPanel #param-message { margin-top: 1; }
    """

    BINDINGS = bindings_for("parameters")

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        super().__init__(bridge, model, **kwargs)
        self._pending: dict[str, concurrent.futures.Future[Any]] = {}

    def compose(self) -> ComposeResult:
        # Start from the daemon's values, so that no widget "changes" anything as it mounts.
        snap = self.bridge.snapshot()
        fields = snap.fields if snap is not None else {}
        for name, key in TOGGLE_KEYS.items():
            with Horizontal(classes="row"):
                yield Flag(
                    f"{key} {name}", bool(fields.get(name, 0)), compact=True, id=f"param-{name}"
                )
                yield Static("", classes="source", id=f"src-{name}")
        with Horizontal(classes="row"):
            yield Select(
                [(f"{n} {label}", n) for n, label in SITE_NAMES.items()],
                value=int(fields.get("SiteM", 3)),
                allow_blank=False,
                compact=True,
                id="param-SiteM",
            )
            yield Static("", classes="source", id="src-SiteM")
        for name, key in REAL_PARAM_KEYS.items():
            with Horizontal(classes="row"):
                yield Static(f"{key} {name}", classes="param-label")
                yield Input(
                    compact=True, classes="real-input", id=f"param-{name}", select_on_focus=True
                )
                yield Static("", classes="source", id=f"src-{name}")
        yield Static("", classes="message", id="param-message")

    # -- the operator's input ------------------------------------------------------------
    def on_checkbox_changed(self, event: Checkbox.Changed) -> None:
        name = (event.checkbox.id or "").removeprefix("param-")
        self._send(name, int(event.value))

    def on_select_changed(self, event: Select.Changed) -> None:
        if event.select.id != "param-SiteM" or not isinstance(event.value, int):
            return
        snap = self.bridge.snapshot()
        pending = self._pending.get("SiteM")
        if (
            snap is not None
            and snap.fields["SiteM"] == event.value
            and (pending is None or pending.done())
        ):
            return  # the selector caught up with the daemon (not an operator's choice)
        self._send("SiteM", event.value)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        name = (event.input.id or "").removeprefix("param-")
        if name not in REAL_PARAM_KEYS:
            return
        event.stop()
        self.focus()  # Enter submits and leaves the input: the next digit is a panel's
        try:
            value = parse_number(event.value, name)
        except ValueError as exc:
            self.refuse(str(exc))
            return
        self._send(name, value)

    def action_toggle_param(self, name: str) -> None:
        """Flip a 0/1 parameter in the daemon (the checkbox follows the daemon's value)."""
        self.tell(f"toggle {name} sent", style="")
        self.report(
            self.bridge.toggle(name),
            f"toggle {name}",
            on_result=self._applied(name),
            on_error=self.refuse,  # the outcome line must not keep saying "sent"
        )

    def action_choose_site(self) -> None:
        """Choose the master site directly (a picker: its digit), not by stepping through the
        others: stepping would connect FoB and the 3D mouse on the way to the IHM."""
        snap = self.bridge.snapshot()
        current = int(snap.fields["SiteM"]) if snap is not None else None

        def chosen(site: int | None) -> None:
            if site is None:
                self.tell("SiteM unchanged (picker closed)", style="")
            else:
                self._send("SiteM", site)

        self.app.push_screen(SitePicker(current), chosen)

    def action_edit(self, name: str) -> None:
        self.query_one(f"#param-{name}", Input).focus()

    def _send(self, name: str, value: int | float) -> None:
        try:
            future = self.bridge.set_param(name, value)
        except (ParamValueError, ValueError) as exc:
            self.refuse(str(exc))
            return
        self.tell(f"{name} = {value:g} sent", style="")  # neutral: the daemon may refuse it
        self.track_param(name, future)

    def track_param(self, name: str, future: concurrent.futures.Future[Any]) -> None:
        """Keep the widget as the operator set it until the daemon has applied the change."""
        self._pending[name] = future
        self.report(future, f"{name}", on_result=self._applied(name), on_error=self.refuse)

    def _applied(self, name: str) -> Callable[[Any], None]:
        """The outcome line once the daemon ran a change of ``name``: its changes (a dict of
        the fields it changed), or that nothing changed (the value was already so)."""

        def applied(changes: Any) -> None:
            if isinstance(changes, dict) and name in changes:
                value = changes[name]
                site = f" ({SITE_NAMES.get(int(value), '?')})" if name == "SiteM" else ""
                self.tell(f"{name} = {value:g}{site} applied")
            else:
                self.tell(f"{name} unchanged (already that value)", style="")

        return applied

    def refuse(self, why: str) -> None:
        """A refused value: shown, logged, never applied."""
        self.show("param-message", Text(f"refused: {why}", style="bold red"))
        self.bridge.note(f"console: refused {why}", logging.WARNING)
        self.notify(why, title="refused", severity="error")

    def tell(self, what: str, style: str = "green") -> None:
        """The one current outcome line: what the last action did (green: applied)."""
        self.show("param-message", Text(what, style=style))

    # -- redraw ----------------------------------------------------------------------------
    def update_view(self, snap: Snapshot) -> None:
        if snap.version == self.last_version:
            return
        self.last_version = snap.version
        for name in (*TOGGLE_KEYS, "SiteM", *REAL_PARAM_KEYS):
            change = snap.last_change.get(name)
            doc = FIELD_BY_NAME[name].doc
            # who and when first, then what it is (wrapped when the column is narrow)
            src = f"{change.source} {clock_time(change.wall)} · {doc}" if change else doc
            self.show(f"src-{name}", src)
            pending = self._pending.get(name)
            if pending is not None and not pending.done():
                continue  # the operator's change is on its way; don't flicker it back
            self._pending.pop(name, None)
            value = snap.fields[name]
            widget = self.query_one(f"#param-{name}")
            if isinstance(widget, Checkbox):
                if widget.value != bool(value):
                    with widget.prevent(Checkbox.Changed):
                        widget.value = bool(value)
            elif isinstance(widget, Select):
                if widget.value != value:
                    with widget.prevent(Select.Changed):
                        widget.value = int(value)
            elif isinstance(widget, Input) and not widget.has_focus:
                text = f"{value:g}"
                if widget.value != text:
                    widget.value = text
