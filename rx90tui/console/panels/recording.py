"""Recording panel: whether the session is being recorded, to which file, how much, the
start/stop action (``r``, from every panel), and calibrating a tracker from the recording
(``k``, :mod:`rx90tui.console.calibrate`)."""

from __future__ import annotations

import logging

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Button, Input, Static

from rx90tui.calibration.registration import TRACKER_SITES
from rx90tui.console.actions import bindings_for, hint
from rx90tui.console.bridge import RecordingStatus, Snapshot
from rx90tui.console.calibrate import CalibrateModal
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
    BINDINGS = bindings_for("recording")

    def compose(self) -> ComposeResult:
        yield Static("", id="record-status", classes="message")
        with Horizontal(classes="row"):
            yield Static("file", classes="label")
            # empty: the file is named when the recording starts, not when the console did
            yield Input(
                placeholder="empty: session-YYYYmmdd-HHMMSS.jsonl",
                compact=True,
                id="record-path",
            )
            yield Button(f"Start/stop ({hint('record')})", compact=True, id="record-toggle")
        yield Static(
            "A file name left empty is named when the recording starts. "
            "Records what came in, what was decided and what the arm did (JSON Lines); "
            "a session file is never overwritten. Replay with `rx90tui replay FILE`. "
            f"{hint('calibrate')}: register a tracker to the robot from this recording.",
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

    def action_calibrate(self) -> None:
        """Open the calibration modal on the recording's file: the active recording is
        stopped first (its file is complete and closed once the recorder has stopped), else
        the last one; with none this session, the file named in the file field. The tracker
        is the selected master site (``SiteM``) if it is one, else ``opto`` (``n`` in the
        modal goes to the next)."""
        snap = self.bridge.snapshot()
        names = {number: name for name, number in TRACKER_SITES.items()}
        site = names.get(int(snap.fields["SiteM"]), "opto") if snap is not None else "opto"
        recording = snap.recording if snap is not None else None
        if recording is not None and recording.active:

            def stopped(path: str) -> None:
                self.new_name()
                self.notify(f"recording stopped: calibrating from the closed file {path}")
                self.app.push_screen(CalibrateModal(self.bridge, path, site))

            self.report(self.bridge.stop_recording(), "stop recording", on_result=stopped)
            return
        typed = self.path
        # a name typed is looked for where recordings go ([record] directory), as it was made
        typed = str(self.bridge.config.record.session_path(typed)) if typed else None
        path = recording.path if recording is not None else typed
        if not path:
            why = (
                "calibrate: no recording to calibrate from: record the calibration session "
                f"({hint('record')}) first, or type an earlier session's file name"
            )
            self.bridge.note(f"console: {why}", logging.WARNING)
            self.notify(why, title="refused", severity="error")
            return
        self.app.push_screen(CalibrateModal(self.bridge, path, site))

    def on_button_pressed(self, event: Button.Pressed) -> None:
        if event.button.id == "record-toggle":
            event.stop()
            self.toggle()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.focus()  # Enter submits and leaves the input: the next digit is a panel's
        self.toggle()

    def update_view(self, snap: Snapshot) -> None:
        self.show("record-status", recording_text(snap.recording))
