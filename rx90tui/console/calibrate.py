"""The console's "Calibrate a tracker from this recording" modal (issue 11, the console side of
``rx90tui calibrate``): the solve and the write run on a Textual worker thread, never on the
UI thread nor on the daemon's loop; the result (still instants used, residual per instant and
overall, or why it was refused) is shown, and writing it into the ``--config`` file (the
previous file kept as ``FILE.bak``) is offered only for a solution within the residual limit,
when the console was given a configuration file.

The written calibration applies to the running daemon only after a restart: the daemon reads
``[teleop]`` when it starts (its teleoperation pipeline is built from it then), and the
modal says so.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from rich.markup import escape
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static
from textual.worker import Worker, WorkerState

from rx90tui.arm.settings import ArmSettings
from rx90tui.calibration.config_file import CalibrationWriteError, write_calibration
from rx90tui.calibration.registration import TRACKER_SITES
from rx90tui.calibration.session import SessionCalibration, calibrate_session
from rx90tui.console.keybar import KeyBar
from rx90tui.console.link import ConsoleBridge

#: What the modal says about when the new calibration takes effect.
RESTART_NOTE = (
    "The daemon reads [teleop] when it starts: a calibration written now applies after "
    "the daemon is restarted with this configuration file."
)


def solve(session: str, site: str, arm: ArmSettings) -> SessionCalibration:
    """The console's solve: the hand-eye method (the sensor's offset on the tool unknown;
    for a known offset, ``rx90tui calibrate --offset``), the command's defaults otherwise."""
    return calibrate_session(session, site, arm)


def write(result: SessionCalibration, config_path: str) -> Path:
    """Write ``result`` into ``config_path`` with the command's writer; returns the backup."""
    assert result.registration is not None and result.writable
    xyz, rpy = result.registration.xyz_rpy()
    comment = result.comment(time.strftime("%Y-%m-%d %H:%M")) + " (from the console)"
    return write_calibration(config_path, result.site, xyz, rpy, comment)


class CalibrateModal(ModalScreen[None]):
    """Register the tracker ``site`` from the session file ``session`` (see the module doc).

    ``bridge``: for the log lines (each refusal is logged with its file) and ``read_only``;
    its ``config`` gives the arm model and the file to write (``config.source``, None when the
    console runs on the built-in defaults: no write is offered then).
    """

    DEFAULT_CSS = """
    CalibrateModal { align: center middle; }
    CalibrateModal > Vertical {
        width: 76; max-width: 100%; height: auto; max-height: 100%;
        border: thick $accent; background: $surface; padding: 0 1;
    }
    CalibrateModal #calibrate-title { text-style: bold; height: auto; }
    CalibrateModal VerticalScroll { height: auto; max-height: 16; }
    CalibrateModal #calibrate-body { height: auto; }
    CalibrateModal #calibrate-footer { height: auto; margin-top: 1; }
    """
    BINDINGS = [
        Binding("w", "write", "Write to config"),
        Binding("n", "next_site", "Next site"),
        Binding("escape", "close", "Close"),
    ]

    def __init__(self, bridge: ConsoleBridge, session: str, site: str) -> None:
        super().__init__()
        if site not in TRACKER_SITES:
            raise ValueError(f"{site!r} is not a tracker ({', '.join(TRACKER_SITES)})")
        self.bridge = bridge
        self.session = session
        self.site = site
        self.config_path: str | None = bridge.config.source
        #: The latest result shown (None while solving).
        self.result: SessionCalibration | None = None
        #: What the last write did (the backup's path), or why it failed.
        self.written: str | None = None
        self.busy = False

    def compose(self) -> ComposeResult:
        with Vertical():
            yield Static("", id="calibrate-title")
            with VerticalScroll():
                yield Static("", id="calibrate-body")
            yield Static("", id="calibrate-footer")
        yield KeyBar()

    def on_mount(self) -> None:
        self._start_solve()

    # -- the worker: the solve and the write, off the UI thread and the daemon's loop -------
    def _start_solve(self) -> None:
        self.result, self.written, self.busy = None, None, True
        self._redraw()
        arm = self.bridge.config.arm
        self.run_worker(
            lambda: solve(self.session, self.site, arm),
            name="calibrate-solve",
            group="calibrate",
            thread=True,
            exclusive=True,
        )

    def on_worker_state_changed(self, event: Worker.StateChanged) -> None:
        worker = event.worker
        if worker.group != "calibrate" or event.state not in (
            WorkerState.SUCCESS,
            WorkerState.ERROR,
        ):
            return
        self.busy = False
        if worker.name == "calibrate-solve":
            if event.state is WorkerState.SUCCESS:
                self.result = worker.result
                if self.result is not None and self.result.refusal is not None:
                    self.bridge.note(
                        f"console: calibrate {self.site} from {self.session}: "
                        f"{self.result.refusal}",
                        logging.WARNING,
                    )
            else:  # a bug, not bad input: say it, keep the console running
                self.written = f"the solve failed: {worker.error}"
                self.bridge.note(
                    f"console: calibrate {self.site} from {self.session} failed: {worker.error}",
                    logging.ERROR,
                )
        elif worker.name == "calibrate-write":
            if event.state is WorkerState.SUCCESS:
                self.written = (
                    f"written into {self.config_path} (previous file: {worker.result}). "
                    + RESTART_NOTE
                )
                self.bridge.note(
                    f"console: [teleop.calibration.{self.site}] from {self.session} written "
                    f"into {self.config_path} (previous file: {worker.result})"
                )
                self.notify(f"[teleop.calibration.{self.site}] written into {self.config_path}")
            else:
                error = worker.error
                why = str(error) if isinstance(error, CalibrationWriteError) else repr(error)
                self.written = f"not written: {why}"
                self.bridge.note(f"console: calibrate {self.site}: {why}", logging.WARNING)
                self.notify(why, title="not written", severity="error")
        self._redraw()
        self.refresh_bindings()

    # -- actions ---------------------------------------------------------------------------
    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        """``w`` exists only for a solution that may be written, to a given file, by a
        console allowed to act; nothing runs while the worker is busy."""
        if action == "write":
            return self.can_write
        if action == "next_site":
            return None if self.busy else True
        return True

    @property
    def can_write(self) -> bool:
        return (
            self.result is not None
            and self.result.writable
            and self.config_path is not None
            and not self.bridge.read_only
            and not self.busy
        )

    def action_write(self) -> None:
        if not self.can_write:
            return
        result, path = self.result, self.config_path
        assert result is not None and path is not None
        self.busy = True
        self.refresh_bindings()
        self.run_worker(
            lambda: write(result, path),
            name="calibrate-write",
            group="calibrate",
            thread=True,
            exclusive=True,
        )
        self._redraw()

    def action_next_site(self) -> None:
        """Solve for the next tracker (``opto`` → ``fob`` → ``souris``) from the same file."""
        if self.busy:
            return
        names = list(TRACKER_SITES)
        self.site = names[(names.index(self.site) + 1) % len(names)]
        self._start_solve()
        self.refresh_bindings()

    def action_close(self) -> None:
        self.dismiss(None)

    # -- the text --------------------------------------------------------------------------
    def _redraw(self) -> None:
        self.query_one("#calibrate-title", Static).update(
            f"Calibrate {self.site} from {escape(self.session)}"
        )
        self.query_one("#calibrate-body", Static).update(escape("\n".join(self.body_lines())))
        self.query_one("#calibrate-footer", Static).update(escape(self.footer_text()))

    def body_lines(self) -> list[str]:
        """The result as the operator reads it: the pairs used, the residuals or the refusal."""
        result = self.result
        if result is None:
            if self.busy:
                return [f"solving (hand-eye, the sensor's offset unknown) for {self.site}…"]
            return ["no result"]
        lines = [f"{len(result.pairs)} still instants with {self.site} samples used"]
        lines += [f"skipped: {reason}" for reason in result.skipped]
        if result.registration is None:
            lines.append(f"REFUSED: {result.refusal}")
            return lines
        lines += result.report_lines()
        if result.refusal is not None:
            lines.append(f"REFUSED: {result.refusal}")
        else:
            lines += result.table_lines()
        return lines

    def footer_text(self) -> str:
        """What can be done now, and why writing is not offered when it is not."""
        if self.written is not None:
            return self.written
        if self.busy:
            return "working…" if self.result is None else "writing…"
        result = self.result
        if result is None or not result.writable:
            return "nothing to write. n: solve for the next tracker"
        if self.config_path is None:
            return (
                "not written: the console runs on the built-in defaults (no --config); "
                "copy the table above into your configuration file. " + RESTART_NOTE
            )
        if self.bridge.read_only:
            return "not written: this console is read-only"
        return f"w: write to {self.config_path} (backup kept). " + RESTART_NOTE
