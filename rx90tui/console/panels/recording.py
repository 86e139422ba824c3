"""Recording panel: whether the session is being recorded, to which file, how much, and the
start/stop action (``r``, from every panel)."""

from __future__ import annotations

import time

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Button, Input, Static

from rx90tui.console.actions import hint
from rx90tui.console.bridge import RecordingStatus, Snapshot
from rx90tui.console.format import human_bytes
from rx90tui.console.panels.base import Panel


def default_session_name() -> str:
    """A new file name in the working directory: ``session-YYYYmmdd-HHMMSS.jsonl``."""
    return time.strftime("session-%Y%m%d-%H%M%S.jsonl")


def recording_text(status: RecordingStatus | None) -> Text:
    if status is None:
        return Text("○ not recording", style="dim")
    if status.error:
        return Text(f"✖ recording failed: {status.error}", style="bold red")
    if not status.active:
        return Text(
            f"○ stopped — {status.path}, {human_bytes(status.bytes_written)}, {status.events_written} events"
        )
    text = Text("● REC ", style="bold red")
    text.append(
        f"{status.path}  {human_bytes(status.bytes_written)}  {status.events_written} events"
    )
    if status.events_dropped:
        text.append(f"  {status.events_dropped} high-rate events decimated", style="yellow")
    return text


class RecordingPanel(Panel):
    """The recording's state, its file name, and start/stop (a global key: every panel has it)."""

    DEFAULT_CSS = """
    RecordingPanel #record-path { width: 1fr; }
    RecordingPanel Button { margin-left: 1; }
    RecordingPanel .label { width: auto; padding: 0 1 0 0; }
    """

    def compose(self) -> ComposeResult:
        yield Static("", id="record-status", classes="message")
        with Horizontal(classes="row"):
            yield Static("file", classes="label")
            yield Input(default_session_name(), compact=True, id="record-path")
            yield Button(f"Start/stop ({hint('record')})", compact=True, id="record-toggle")
        yield Static(
            "Records what came in, what was decided and what the arm did (JSON Lines); "
            "a session file is never overwritten. Replay with `rx90tui replay FILE`.",
            classes="message",
        )

    @property
    def path(self) -> str:
        return self.query_one("#record-path", Input).value.strip()

    def new_name(self) -> None:
        self.query_one("#record-path", Input).value = default_session_name()

    def toggle(self) -> bool:
        """Stop the recording, or start one to the file typed here.

        Returns False (and says why) when there is no file name: the caller shows this panel
        so the operator can type one.
        """
        snap = self.bridge.snapshot()
        if snap is not None and snap.recording is not None and snap.recording.active:
            future = self.bridge.stop_recording()
            self.report(future, "stop recording", on_result=lambda _: self.new_name())
            return True
        path = self.path
        if not path:
            self.notify("type a file name on the Recording panel first", severity="error")
            return False
        self.report(self.bridge.start_recording(path), "start recording")
        return True

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "record-toggle":
            event.stop()
            self.toggle()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.toggle()

    def update_view(self, snap: Snapshot) -> None:
        self.show("record-status", recording_text(snap.recording))
