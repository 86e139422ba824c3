"""Platforms panel: the platform table (SPEC §2.2) and an editor for one entry.

Applying an edit has the same effect as a legacy ``100 N Port AddIP`` line: a connected master
site is reconnected at the new address; for Ihm and DREAMS the listening socket moves. The
values are validated here first (port 1..65535, host 1..29 characters).
"""

from __future__ import annotations

import logging
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Button, Input, Select, Static

from rx90tui.arm.model import ArmModel
from rx90tui.console.actions import bindings_for
from rx90tui.console.bridge import Snapshot, validate_platform
from rx90tui.console.format import sample_age
from rx90tui.console.link import ConsoleBridge
from rx90tui.console.panels.base import Panel
from rx90tui.core.platforms import IHM, PLATFORM_NAMES, SITE_STATE, Platform


class PlatformsPanel(Panel):
    """The five named platforms and an editor for one (keys: actions.py)."""

    DEFAULT_CSS = """
    PlatformsPanel #platform-table { height: auto; margin-bottom: 1; }
    PlatformsPanel Select { width: 14; }
    PlatformsPanel #platform-host { width: 24; }
    PlatformsPanel #platform-port { width: 9; }
    PlatformsPanel Button { margin-left: 1; }
    PlatformsPanel .label { width: auto; padding: 0 1; }
    """

    BINDINGS = bindings_for("platforms")

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        super().__init__(bridge, model, **kwargs)
        self._snap: Snapshot | None = None

    def compose(self) -> ComposeResult:
        yield Static("", id="platform-table")
        yield Static("Edit (same as a legacy 100 N Port AddIP line):", classes="row")
        with Horizontal(classes="row"):
            yield Select(
                [(f"{n} {name}", n) for n, name in PLATFORM_NAMES.items()],
                allow_blank=False,
                compact=True,
                id="platform-number",
            )
            yield Static("host", classes="label")
            yield Input(compact=True, id="platform-host", placeholder="IP or host name")
            yield Static("port", classes="label")
            yield Input(compact=True, id="platform-port", placeholder="1-65535", type="integer")
            yield Button("Apply", compact=True, id="platform-apply")
        yield Static("", classes="message", id="platform-message")

    def on_mount(self) -> None:
        self.call_after_refresh(self._prefill)

    # -- editing ---------------------------------------------------------------------------
    def _prefill(self) -> None:
        snap = self._snap or self.bridge.snapshot()
        if snap is None:
            return
        number = self.query_one("#platform-number", Select).value
        entry = next((p for p in snap.platforms if p.number == number), None)
        if entry is not None:
            self.query_one("#platform-host", Input).value = entry.host
            self.query_one("#platform-port", Input).value = str(entry.port)

    def on_select_changed(self, event: Select.Changed) -> None:
        if event.select.id == "platform-number":
            self._prefill()

    def action_edit_field(self, field: str) -> None:
        """Put the cursor in the editor's ``host`` or ``port`` field."""
        self.query_one(f"#platform-{field}", Input).focus()

    def action_next_platform(self) -> None:
        select = self.query_one("#platform-number", Select)
        numbers = sorted(PLATFORM_NAMES)
        current = select.value if isinstance(select.value, int) else numbers[-1]
        select.value = numbers[(numbers.index(current) + 1) % len(numbers)]

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.focus()  # Enter submits and leaves the input: the next digit is a panel's
        self.action_apply()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "platform-apply":
            event.stop()
            self.action_apply()

    def action_apply(self) -> None:
        number = self.query_one("#platform-number", Select).value
        host = self.query_one("#platform-host", Input).value.strip()
        port_text = self.query_one("#platform-port", Input).value.strip()
        if not isinstance(number, int):
            self.refuse("choose a platform")
            return
        try:
            port = int(port_text)
        except ValueError:
            self.refuse(f"port: {port_text!r} is not an integer")
            return
        try:
            validate_platform(number, host, port)
            future = self.bridge.set_platform(number, host, port)
        except ValueError as exc:
            self.refuse(str(exc))
            return
        name = PLATFORM_NAMES[number]

        def done(changed: Any) -> None:
            text = f"{name} → {host}:{port}" if changed else f"{name} already at {host}:{port}"
            self.show("platform-message", Text(text, style="green"))

        self.report(future, f"platform {name}", on_result=done, on_error=self.refuse)

    def refuse(self, why: str) -> None:
        self.show("platform-message", Text(f"refused: {why}", style="bold red"))
        self.bridge.note(f"console: platform edit refused: {why}", logging.WARNING)
        self.notify(why, title="refused", severity="error")

    # -- redraw ----------------------------------------------------------------------------
    def update_view(self, snap: Snapshot) -> None:
        # Rebuilt every refresh (five rows): the connected flags and the selected site's age
        # change without a state event; show() redraws only when the text differs.
        self._snap = snap
        self.show("platform-table", platform_table(snap, self.size.width or 80))


def platform_rows(snap: Snapshot) -> list[tuple[Platform, str, str, str]]:
    """Each platform with its state (and its style) and what it last said, in words."""
    rows = []
    for p in snap.platforms:
        if p.number in SITE_STATE:
            stat = snap.fields[SITE_STATE[p.number]]
            selected = snap.fields["SiteM"] == p.number
            if p.connected and stat == 0:  # connected, but silent past the site timeout
                state, style = "silent", "bold yellow"
            elif p.connected:
                state, style = "connected", "green"
            else:
                state, style = ("fault", "red") if stat == -1 else ("idle", "dim")
            if selected and not p.connected:
                state += "…"
            message = p.last_message or ("not connected yet" if selected else "not selected")
            age = sample_age(snap) if selected else None
            if age is not None:
                message = f"{message}; {age}"
        else:
            port = snap.ihm_port if p.number == IHM else snap.dreams_port
            role = "ihm" if p.number == IHM else "dreams"
            n = sum(1 for c in snap.clients if c.role == role)
            state, style = (f"listen:{port}", "green") if port else ("closed", "red")
            message = f"{n} client{'s' if n != 1 else ''}"
            if p.last_message:
                message = f"{message}; {p.last_message}"
        rows.append((p, state, style, message))
    return rows


def platform_table(snap: Snapshot, width: int) -> Text:
    """The table, its columns as wide as their contents; a last message too long for its
    row goes on the next line, indented, whole (it was cut at 80 columns, issue 18)."""
    rows = platform_rows(snap)
    address_w = max([7, *(len(p.address) for p, *_ in rows)])
    state_w = max([5, *(len(state) for _, state, _, _ in rows)])
    lead = 2 + 1 + 7 + 1 + address_w + 1 + state_w + 1
    table = Text()
    header = f"{'N':<2} {'name':<7} {'address':<{address_w}} {'state':<{state_w}} last message"
    table.append(header + "\n", style="bold")
    for p, state, style, message in rows:
        table.append(f"{p.number:<2} {p.name:<7} {p.address:<{address_w}} ")
        table.append(f"{state:<{state_w}}", style=style)
        if lead + len(message) <= width:
            table.append(f" {message}\n")
        else:
            table.append(f"\n    {message}\n")
    return table
