"""Recording panel: whether the session is being recorded, to which file, how much, and the
start/stop action (``r``, from every panel)."""

from __future__ import annotations

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Button, Input, Static

from rx90tui.console.actions import hint
from rx90tui.console.bridge import RecordingStatus, Snapshot
from rx90tui.console.format import human_bytes
from rx90tui.console.panels.base import Panel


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
            # empty: the file is named when the recording starts, not when the console did
            yield Input(
                placeholder="session-YYYYmmdd-HHMMSS.jsonl (named when recording starts)",
                compact=True,
                id="record-path",
            )
            yield Button(f"Start/stop ({hint('record')})", compact=True, id="record-toggle")
        yield Static(
            "Records what came in, what was decided and what the arm did (JSON Lines); "
            "a session file is never overwritten. Replay with `rx90tui replay FILE`.",
            classes="message",
        )

    @property
    def path(self) -> str | None:
        """The file name typed, or None: a name from the time the recording starts."""
        return self.query_one("#record-path", Input).value.strip() or None

    def new_name(self) -> None:
        """After a recording: the next one is named when it starts."""
        self.query_one("#record-path", Input).value = ""

    def toggle(self) -> None:
        """Stop the recording, or start one to the file typed here (none typed: a file named
        after the time the recording starts)."""
        snap = self.bridge.snapshot()
        if snap is not None and snap.recording is not None and snap.recording.active:
            future = self.bridge.stop_recording()
            self.report(future, "stop recording", on_result=lambda _: self.new_name())
            return
        self.report(self.bridge.start_recording(self.path), "start recording")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "record-toggle":
            event.stop()
            self.toggle()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.toggle()

    def update_view(self, snap: Snapshot) -> None:
        self.show("record-status", recording_text(snap.recording))
