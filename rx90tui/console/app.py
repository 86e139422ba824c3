"""The operator console: a Textual app over a :class:`~rx90tui.console.bridge.DaemonBridge`.

The daemon runs on its own thread (see ``bridge.py`` for why); this app only reads the bridge's
buffers on a 10 Hz timer and sends actions with ``DaemonBridge.submit``. Keys are plain letters
and F-keys, which survive ssh and tmux; every action is in the key bar and the command palette
(``ctrl+p``), both made from the one registry, ``actions.py``. Animations are off. Losing the
terminal (SIGHUP) latches the ``terminal_lost`` hold and closes the session cleanly.

``create_app`` is the factory shared by the CLI (:func:`run_console`), the tests and the
screenshot script.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import enum
import functools
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from rich.text import Text
from textual import events
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.css.scalar import Scalar
from textual.screen import ModalScreen, Screen
from textual.widgets import Static, TabbedContent, TabPane

from rx90tui.arm.model import ArmModel
from rx90tui.config import Config
from rx90tui.console import strips
from rx90tui.console.actions import ACTIONS, GLOBAL, TABS, Action, bindings_for, hint, hints
from rx90tui.console.bridge import BridgeError, DaemonBridge, Snapshot
from rx90tui.console.format import human_bytes, site_silence
from rx90tui.console.keybar import KeyBar
from rx90tui.console.link import ConsoleBridge
from rx90tui.console.panels.arm import ArmPanel
from rx90tui.console.panels.base import ActionDone, Panel, report_outcome
from rx90tui.console.panels.log import LogPanel
from rx90tui.console.panels.move import MovePanel
from rx90tui.console.panels.overview import Overview, wants_overview
from rx90tui.console.panels.parameters import ParametersPanel
from rx90tui.console.panels.platforms import PlatformsPanel
from rx90tui.console.panels.recording import RecordingPanel
from rx90tui.console.panels.status import TELEOP_STYLES, StatusPanel
from rx90tui.console.panels.telemetry import TelemetryPanel
from rx90tui.core.holds import PERMANENT
from rx90tui.protocols.ihm_param import SITE_NAMES

log = logging.getLogger("rx90tui.console")

#: UI refresh period (s): the UI reads the bridge's buffers this often, never per sample.
REFRESH_PERIOD_S = 0.1
#: After a hang-up the session is closed at once; the process ends at most this long after
#: (s), even if the terminal library's shutdown blocks on the dead terminal.
HANGUP_EXIT_S = 5.0
#: How often a full garbage collection is attempted (s); it runs only while the arm is still.
#: Width from which the layout uses the extra room (more columns).
WIDE_COLUMNS = 110


@dataclass(frozen=True)
class PanelSpec:
    """One tab: its id, title, number key (from ``actions.TABS``) and widget class."""

    id: str
    title: str
    key: str
    widget: type[Panel]


_PANEL_WIDGETS: dict[str, type[Panel]] = {
    "parameters": ParametersPanel,
    "platforms": PlatformsPanel,
    "status": StatusPanel,
    "move": MovePanel,
    "telemetry": TelemetryPanel,
    "log": LogPanel,
    "recording": RecordingPanel,
    "arm": ArmPanel,
}
PANELS: tuple[PanelSpec, ...] = tuple(
    PanelSpec(t.id, t.title, t.key, _PANEL_WIDGETS[t.id]) for t in TABS
)


def repeated_holds(snap: Snapshot) -> tuple[int, str] | None:
    """Teleoperation holds that keep recurring (the jump rule at ``CoefDem`` = 100 trips on
    nearly every sample), as the daemon counts them (:attr:`TeleopStatus.repeats`): the
    (count, reason) the status line shows as one steady ``HELD ×N``, or None. The daemon
    ends the count at once when a latched hold is set or cleared."""
    t = snap.teleop
    return (t.repeats, t.repeat_reason) if snap.running and t.repeats > 1 else None


#: Status line parts dropped first when the line is too narrow (higher first); 0 is never
#: dropped: the arm's state (MOVING / teleoperation), a hold and how to clear it, REC.
#: ``_REASON`` (why HELD) is never dropped nor cut: a line still too long takes two rows.
_REASON, _KEEP, _CLUTCH, _SITE, _ROBOT = -1, 0, 1, 2, 3


def status_line(
    snap: Snapshot | None,
    width: int | None = None,
    repeated: tuple[int, str] | None = None,
    *,
    read_only: bool = False,
    gone: str | None = None,
) -> Text:
    """The one line shown above every panel: teleoperation, clutch, site, holds, recording.

    ``width`` (columns): when the whole line does not fit, the robot, site and clutch parts are
    dropped (in that order) so the arm's state, a hold with its clearing key and REC are never
    cut. While a move order executes the first part says MOVING, not the idle teleoperation.
    ``repeated`` (count, reason), from :func:`repeated_holds`: teleoperation holds that keep
    recurring, shown as one steady ``HELD ×N`` instead of the flickering status.
    ``read_only``: an observer's console; the line starts with ``READ-ONLY``, never dropped.
    ``gone``: an attached console's daemon went away (why); it waits to attach again.
    """
    if gone is not None:
        text = Text(" DAEMON GONE ", style="bold white on red")
        text.append(f" waiting to attach again ({hint('quit')} quits)", style="bold red")
        return text
    if snap is None:
        return Text("starting…")
    if not snap.running:
        return Text(" DAEMON STOPPED ", style="bold white on red")
    parts: list[tuple[int, Text]] = []
    if read_only:
        parts.append((_KEEP, Text(" READ-ONLY ", style="reverse bold magenta")))
    t = snap.teleop
    if snap.arm_mode == "move" and t.status != "engaged":
        parts.append((_KEEP, Text(" MOVING ", style="reverse bold cyan")))
        if snap.measure_note:  # the controller runs it: the joints shown are from before it
            parts.append((_CLUTCH, Text(" joints: before the move", style="cyan")))
    elif repeated is not None:
        count, reason = repeated
        parts.append((_KEEP, Text(f" HELD ×{count} ", style="reverse bold red")))
        parts.append((_REASON, Text(f" {reason}", style="bold red")))
    else:
        style = f"reverse {TELEOP_STYLES.get(t.status, '')}".strip()
        parts.append((_KEEP, Text(f" {t.status.upper()} ", style=style)))
    susp = snap.fields["Susp"] == 1
    clutch = Text("  clutch ")
    clutch.append("OPEN (Susp 1)" if susp else "closed", style="bold yellow" if susp else "green")
    # an open clutch is why the arm does not follow: kept like a hold
    parts.append((_KEEP if susp else _CLUTCH, clutch))
    site = int(snap.fields["SiteM"])
    silent = site_silence(snap)
    if silent is None:
        parts.append((_SITE, Text(f"  site {SITE_NAMES.get(site, '?')}")))
    else:  # an unplugged tracker: its age, rising, kept as long as the clutch
        parts.append((_CLUTCH, Text(f"  site {silent}", style="bold yellow")))
    robot_on = snap.fields["RobotRX90"] == 1
    robot = Text("  robot ")
    robot.append("on" if robot_on else "off", style="green" if robot_on else "dim")
    parts.append((_ROBOT, robot))
    latched = [h for h in snap.holds if h.kind == "latched"]
    transient = [h for h in snap.holds if h.kind != "latched"]
    if any(h.name in PERMANENT for h in latched):
        hold = Text("  ")
        hold.append(" STOPPING: the arm brakes to rest ", style="bold white on red")
        parts.append((_KEEP, hold))
    elif latched:
        hold = Text("  ")
        hold.append(
            f" HOLD {', '.join(h.name for h in latched)} ({hint('clear-holds')} clears) ",
            style="bold white on red",
        )
        parts.append((_KEEP, hold))
    elif transient:
        names = ", ".join(h.name for h in transient)
        parts.append((_KEEP, Text(f"  hold {names}", style="bold yellow")))
    rec = snap.recording
    if rec is not None and rec.active:
        parts.append((_KEEP, Text(f"  ● REC {human_bytes(rec.bytes_written)}", style="bold red")))
    if width is not None:
        for rank in (_ROBOT, _SITE, _CLUTCH):
            if sum(p.cell_len for _, p in parts) <= width:
                break
            parts = [(r, p) for r, p in parts if r != rank]
    text = Text()
    for _, part in parts:
        text.append_text(part)
    return text


class ConsoleEnd(enum.Enum):
    """How a console ended, when it ended by a decision (:attr:`ConsoleApp.exit_kind`); its
    words are :attr:`ConsoleApp.exit_reason`."""

    QUIT = "operator quit"
    TERMINATED = "terminated"  # SIGTERM: a clean close
    TERMINAL_LOST = "terminal lost"  # SIGHUP
    DAEMON_STOPPED = "the daemon stopped"  # the console of rx90tui, whose daemon ended


class ConfirmQuit(ModalScreen[bool]):
    """Quitting a hosting console stops the daemon: ask first (an accidental ``q`` must not
    stop the cell). An attached console's quit only detaches it: the dialog says so."""

    DEFAULT_CSS = """
    ConfirmQuit { align: center middle; }
    ConfirmQuit > Vertical { width: 60; height: auto; border: thick $error; background: $surface; padding: 1 2; }
    """
    BINDINGS = [
        Binding("y", "answer(True)", "Yes, quit"),
        Binding("n,escape", "answer(False)", "No"),
    ]

    def __init__(self, hosts_daemon: bool = True, gone: str | None = None) -> None:
        super().__init__()
        self.hosts_daemon = hosts_daemon
        self.gone = gone

    def compose(self) -> ComposeResult:
        if self.hosts_daemon:
            what = (
                "The daemon stops with it: the arm holds, IHM and DREAMS clients are "
                "disconnected, the recording is closed."
            )
        elif self.gone is not None:
            what = (
                f"The daemon is gone: {self.gone}. This console waits for it and attaches "
                "again by itself when its socket answers. Quit to stop waiting."
            )
        else:
            what = (
                "This console is attached: the daemon keeps running (the arm, IHM, DREAMS, "
                "the recording and the other consoles carry on). Attach again with "
                "[b]rx90tui attach[/b]."
            )
        with Vertical():
            yield Static(f"Quit the console?\n\n{what}\n\n[b]y[/b] quit   [b]n[/b] stay")
        yield KeyBar()

    def action_answer(self, yes: bool) -> None:
        self.dismiss(yes)


class ConsoleApp(App[int]):
    """The console. Build it with :func:`create_app`."""

    TITLE = "rx90tui"
    CSS_PATH = "console.tcss"
    ENABLE_COMMAND_PALETTE = True

    BINDINGS = bindings_for(GLOBAL)

    def __init__(self, bridge: ConsoleBridge, *, handle_signals: bool = True) -> None:
        strips.install()  # rendered lines freed when dropped, not by the collector
        super().__init__()
        self.bridge = bridge
        self._attached_title = ""
        if not bridge.hosts_daemon:
            self._attached_title = "attached, READ-ONLY" if bridge.read_only else "attached"
            self.sub_title = self._attached_title
        if bridge.read_only:
            self.title = "rx90tui READ-ONLY"  # the terminal's (and the browser tab's) title
        self.config: Config = bridge.config
        # The UI thread's own kinematic model: Pinocchio's work area is per thread.
        self.model = ArmModel(bridge.config.arm)
        self.handle_signals = handle_signals
        self.exit_reason: str | None = None
        #: how it ended, for the exit status (None: without a quit, the terminal gone)
        self.exit_kind: ConsoleEnd | None = None
        self.animation_level = "none"
        self._status_shown: str | None = None
        self._panels: dict[str, Panel] = {}
        self._drawable = False  # true once every panel's widgets are mounted
        self.exit_watchdog_s: float | None = None
        self._watchdog: threading.Timer | None = None
        self._status_widget: Static | None = None
        self._tabs: TabbedContent | None = None
        #: False: never show the overview (the console benchmark's phase without the arm).
        self.overview_enabled = True
        #: called once the console is first drawn (``attach`` lowers its priority then)
        self.after_first_draw: Callable[[], None] | None = None

    # -- layout ----------------------------------------------------------------------------
    def compose(self) -> ComposeResult:
        self._status_widget = Static(status_line(None), id="status-line")
        yield self._status_widget
        self._tabs = TabbedContent(initial=PANELS[0].id, id="panels")
        with Horizontal(id="body"):
            with self._tabs:
                for p in PANELS:
                    with TabPane(f"{p.key} {p.title}", id=p.id):
                        panel = p.widget(self.bridge, self.model, id=f"panel-{p.id}")
                        self._panels[p.id] = panel
                        yield panel
            # Beside the panels on a big terminal only (hidden below OVERVIEW_SIZE).
            self.overview = Overview(self.bridge, self.model, id="overview")
            yield self.overview
        # Not Textual's Footer: it rebuilds a widget per key on every focus change (keybar.py).
        yield KeyBar()

    def on_mount(self) -> None:
        self.set_interval(REFRESH_PERIOD_S, self.refresh_view)
        self.panel(PANELS[0].id).focus()
        self.call_after_refresh(self._first_draw)
        if self.handle_signals:
            loop = asyncio.get_running_loop()
            loop.add_signal_handler(signal.SIGHUP, self.terminal_lost, "SIGHUP")
            loop.add_signal_handler(signal.SIGTERM, self.close_session, "SIGTERM")

    def _first_draw(self) -> None:
        self._drawable = True
        self.refresh_view()
        if self.after_first_draw is not None:
            self.after_first_draw()

    def on_unmount(self) -> None:
        if self.handle_signals:
            loop = asyncio.get_running_loop()
            loop.remove_signal_handler(signal.SIGHUP)
            loop.remove_signal_handler(signal.SIGTERM)

    def on_resize(self, event: events.Resize) -> None:
        # The event's size: this handler runs before Textual's own stores it in ``self.size``
        # (reading that here chose the layout from the previous size, so an 80×24 start kept
        # its tabs at 120×40, issue 18).
        self._layout_for(event.size.width, event.size.height)

    def _layout_for(self, width: int, height: int) -> None:
        """The layout follows the terminal's size, both ways: more columns, the overview."""
        self.screen.set_class(width >= WIDE_COLUMNS, "-wide")
        self.screen.set_class(self.overview_enabled and wants_overview(width, height), "-overview")

    @property
    def overview_shown(self) -> bool:
        """Whether the overview is beside the panels (a terminal of OVERVIEW_SIZE or more)."""
        return self.overview_enabled and wants_overview(self.size.width, self.size.height)

    # -- refresh ---------------------------------------------------------------------------
    def panel(self, panel_id: str) -> Panel:
        return self._panels[panel_id]

    @property
    def active_panel_id(self) -> str:
        return self._tabs.active if self._tabs is not None else PANELS[0].id

    def refresh_view(self) -> None:
        """Read the bridge's buffers and redraw what changed: the status line, the shown panel."""
        snap = self.bridge.snapshot()
        gone = self.bridge.gone
        repeated = repeated_holds(snap) if snap is not None else None
        line = status_line(
            snap, self.size.width, repeated, read_only=self.bridge.read_only, gone=gone
        )
        if not self.bridge.hosts_daemon:  # the terminal's title says it too
            title = "DAEMON GONE, waiting to attach again" if gone else self._attached_title
            if self.sub_title != title:
                self.sub_title = title
        elif gone is not None and self.exit_reason is None:
            # the console process of ``rx90tui``: its daemon stopped, so does the console
            self.exit_reason = f"the daemon stopped: {gone}"
            self.exit_kind = ConsoleEnd.DAEMON_STOPPED
            self.exit(HOSTED_DAEMON_STOPPED)
        if not self._drawable or self._status_widget is None or not self._status_widget.is_attached:
            return  # not composed yet, or shutting down
        if line.markup != self._status_shown:
            self._status_shown = line.markup
            # One row; two when even the shortest form does not fit (a long HELD reason):
            # wrapped, never cut. Only a change of rows costs a layout pass.
            rows = 1 if line.cell_len <= self.size.width else 2
            relayout = self._status_widget.styles.height != Scalar.parse(str(rows))
            if relayout:
                self._status_widget.styles.height = rows
            self._status_widget.update(line, layout=relayout)
        try:
            self._panels["log"].poll()  # log lines accumulate even while another panel is shown
            if snap is not None:
                self.panel(self.active_panel_id).update_view(snap)
                if self.overview_shown and self.screen is self.overview.screen:
                    self.overview.update_view(snap)
        except Exception:  # a drawing bug must never stop the refresh (nor the daemon)
            log.exception("console: redraw of %s failed", self.active_panel_id)

    def on_tabbed_content_tab_activated(self, event: TabbedContent.TabActivated) -> None:
        # The shown panel takes the focus, so its keys work at once (and letters do not go
        # into one of its inputs until the operator tabs into it).
        if event.pane.id != self.active_panel_id:
            # A late message from an earlier switch (two panel keys in one burst, as typeahead
            # over SSH arrives): focusing its panel would show it again, and its own message
            # would then bring back the other one, back and forth for ever.
            return
        panel = self.panel(event.pane.id or "")
        panel.focus()
        panel.last_version = -1
        self.refresh_view()

    def on_action_done(self, _message: ActionDone) -> None:
        # The daemon ran an action of the console: show its effect now, not at the next tick.
        self.refresh_view()

    # -- actions reporting ------------------------------------------------------------------
    def track(
        self,
        future: concurrent.futures.Future[Any],
        what: str,
        *,
        on_result: Callable[[Any], None] | None = None,
    ) -> None:
        """Report a global action's outcome once the daemon ran it (it never waits on us)."""
        report_outcome(self, self.bridge, future, what, on_result=on_result)

    # -- actions -------------------------------------------------------------------------
    def action_show_panel(self, panel_id: str) -> None:
        if self._tabs is not None:
            self._tabs.active = panel_id
            self.panel(panel_id).focus()  # now: the next key is for this panel

    def action_clutch(self) -> None:
        """Suspend / resume teleoperation (``Susp``): the clutch."""
        self.track(self.bridge.toggle("Susp"), "clutch")

    def action_stop(self) -> None:
        """The stop: a latched hold until explicitly cleared (SPEC §2.3)."""

        def latched(_result: object) -> None:  # only once the daemon took it (a read-only
            # console's STOP is refused, and says so instead)
            self.notify(
                f"STOP: latched hold; the arm holds. {hints('clear-holds')} clears it.",
                severity="warning",
            )

        self.track(self.bridge.operator_stop(), "stop", on_result=latched)

    def action_clear_holds(self) -> None:
        def cleared(names: list[str]) -> None:
            self.notify(f"cleared: {', '.join(names)}" if names else "no latched hold to clear")

        self.track(self.bridge.clear_holds(), "clear holds", on_result=cleared)

    def action_toggle_recording(self) -> None:
        """Start / stop recording from any panel (the file name is the Recording panel's, or
        one from the time the recording starts)."""
        self.query_one(RecordingPanel).toggle()

    async def action_quit(self) -> None:
        def answered(yes: bool | None) -> None:
            if yes:
                self.exit_reason = "operator quit"
                self.exit_kind = ConsoleEnd.QUIT
                self.exit(0)

        if isinstance(self.screen, ConfirmQuit):
            return
        self.push_screen(ConfirmQuit(self.bridge.hosts_daemon, self.bridge.gone), answered)

    # -- losing the terminal ----------------------------------------------------------------
    def terminal_lost(self, why: str) -> None:
        """SIGHUP (the SSH session dropped): a latched hold at once, then a clean close —
        when this console hosts the daemon; an attached console only detaches (its bridge's
        ``terminal_lost`` records it and holds nothing).

        The session (recording, sockets, daemon) is closed here, before the app exits: with
        the terminal gone, Textual's own shutdown can block writing to it (seen under tmux),
        so nothing that matters may wait for it. If ``exit_watchdog_s`` is set (the CLI sets
        it), the process ends that many seconds later even if Textual's shutdown is stuck.
        """
        self.exit_reason = f"terminal lost ({why})"
        self.exit_kind = ConsoleEnd.TERMINAL_LOST
        self.bridge.terminal_lost(why)
        self.bridge.stop(self.exit_reason)
        if self.exit_watchdog_s is not None:
            self._watchdog = threading.Timer(self.exit_watchdog_s, os._exit, (1,))
            self._watchdog.daemon = True
            self._watchdog.start()
        self.exit(1)

    def close_session(self, why: str) -> None:
        """SIGTERM: close cleanly (the arm holds as the daemon stops)."""
        self.exit_reason = f"terminated ({why})"
        self.exit_kind = ConsoleEnd.TERMINATED
        self.exit(0)

    # -- command palette ----------------------------------------------------------------------
    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        """Textual's own commands, then every action of the registry with its keys."""
        for command in super().get_system_commands(screen):
            if command.callback != self.action_quit:  # ours below says what quitting does
                yield command
        for action in ACTIONS:
            yield SystemCommand(
                action.palette_title, action.help, functools.partial(self.run_palette, action)
            )

    async def run_palette(self, action: Action) -> None:
        """Run an action chosen in the palette: a panel's once its panel is shown (its keys,
        its focus and its widgets are then those the operator sees)."""
        if action.scope == GLOBAL:
            await self.run_action(action.action)
            return
        self.action_show_panel(action.scope)
        panel = self.panel(action.scope)
        self.call_after_refresh(self.run_action, action.action, panel)


def create_app(bridge: ConsoleBridge, *, handle_signals: bool = True) -> ConsoleApp:
    """The console over a started bridge (shared by the CLI, the tests and the screenshots)."""
    return ConsoleApp(bridge, handle_signals=handle_signals)


def run_console(
    config: Config,
    *,
    demo: bool,
    record: str | None,
    verbose: bool,
    same_process: bool = False,
    console_nice: int = 0,
) -> int:
    """``rx90tui [--demo] [--record FILE]``: the console hosting the daemon, until quit or hang-up.

    This process hosts the daemon; the console is drawn by a child process of its own
    (:func:`_run_console_process`, ``console_nice`` lower in CPU priority), unless
    ``same_process`` (``--same-process``) or the control socket is off (``[control] enabled
    = false``): then this process draws it too, as before. Either way one command, one
    terminal, and quitting or losing the terminal stops the cell.

    Returns the process exit status: 0 after a quit, 1 if the daemon could not start or the
    terminal was lost.
    """
    bridge = DaemonBridge(config, demo=demo, record=record)
    if not same_process and config.control.enabled:
        return _run_console_process(bridge, verbose, console_nice)

    def ended(reason: str | None, kind: ConsoleEnd | None) -> None:
        if reason is None:  # the app ended without a quit: the terminal went away under it
            bridge.terminal_lost("console ended")
            reason = "terminal lost (the console ended without a quit)"
        bridge.stop(reason)
        _print_log_tail(bridge, verbose)

    return _run_app(bridge, verbose, "rx90tui", ended)


#: The exit statuses of the console process of ``rx90tui`` (``attach --hosted-fd``), which
#: tell the process hosting the daemon how it ended: a quit is 0; anything else (the terminal
#: lost, a failure) is 1.
HOSTED_TERMINATED = 3  # SIGTERM: a clean close, as a quit
HOSTED_DAEMON_STOPPED = 4  # the daemon stopped first (a fatal error): nothing to hold
#: the console process's exit status for each way it ends (any other: 1)
HOSTED_STATUS = {
    ConsoleEnd.QUIT: 0,
    ConsoleEnd.TERMINATED: HOSTED_TERMINATED,
    ConsoleEnd.DAEMON_STOPPED: HOSTED_DAEMON_STOPPED,
}


class _Signalled(Exception):
    """A signal to the process hosting the daemon: stop waiting for the console process."""


def _run_console_process(bridge: DaemonBridge, verbose: bool, nice: int) -> int:
    """Host the daemon here and draw its console in a child process (``rx90tui attach
    --hosted-fd``), handed one end of a socket pair that the control server serves as a
    console connection (:meth:`~rx90tui.control.server.ControlServer.adopt`).

    Why a process: in one interpreter, the console's Python (Textual's layout and rendering,
    its garbage collections) shares the GIL with the daemon's threads, and the control cycle
    and each site sample waited for it (docs/architecture.md, "The console in a process of
    its own"). The child runs ``nice`` lower in CPU priority (``attach``'s); the daemon's
    tasks all stay here, in this process.

    How it ends: the child's quit (status 0) or SIGTERM stops the daemon cleanly; SIGHUP to
    this process (the terminal is gone) is the hosting console's hang-up: a latched hold at
    once, then the stop; a child that ends without a quit is the same as a lost terminal; a
    daemon that stops by itself ends the child.
    """
    if not _start(bridge, verbose, "rx90tui"):
        return 1
    session = bridge.session
    assert session is not None and session.control is not None  # [control] enabled
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    bridge.submit(session.control.adopt, ours)
    command = [sys.executable, "-m", "rx90tui", "attach", "--hosted-fd", str(theirs.fileno())]
    command += ["--nice", str(nice)]
    if bridge.config.source:
        command += ["--config", str(bridge.config.source)]
    if verbose:
        command.append("--verbose")
    reason: list[tuple[str, bool]] = []  # a signal's: why, and whether the close is clean
    try:
        child = subprocess.Popen(command, pass_fds=(theirs.fileno(),))
    except OSError as exc:
        theirs.close()
        bridge.stop(f"the console could not start: {exc}")
        print(f"rx90tui: the console could not start: {exc}", file=sys.stderr)
        return 1
    theirs.close()

    def hang_up(signum: int, _frame: object) -> None:
        if not reason:
            reason.append(("terminal lost (SIGHUP)", False))
            bridge.terminal_lost("SIGHUP")  # the latched hold, at once
        with contextlib.suppress(ProcessLookupError):
            child.send_signal(signal.SIGHUP)
        if child.returncode is None:  # only a wait for the console is interrupted
            raise _Signalled

    def terminate(signum: int, _frame: object) -> None:
        if not reason:
            reason.append((f"terminated ({signal.Signals(signum).name})", True))
        with contextlib.suppress(ProcessLookupError):
            child.send_signal(signal.SIGTERM)
        if child.returncode is None:
            raise _Signalled

    handlers = {signal.SIGHUP: hang_up, signal.SIGTERM: terminate, signal.SIGINT: terminate}
    previous = {sig: signal.signal(sig, handler) for sig, handler in handlers.items()}
    try:
        status = _wait_console(child, reason)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    # why the cell stops, and whether that is a clean close (a quit or a SIGTERM: status 0)
    if reason:
        why, clean = reason[0]
    elif status == 0:
        why, clean = "operator quit", True
    elif status == HOSTED_TERMINATED:
        why, clean = "terminated (the console's SIGTERM)", True
    elif status == HOSTED_DAEMON_STOPPED or not bridge.running:
        why, clean = bridge.stop_reason or "the daemon stopped", False
    else:
        bridge.terminal_lost("console ended")
        why, clean = "terminal lost (the console ended without a quit)", False
    bridge.stop(why)
    _print_log_tail(bridge, verbose)
    return 0 if clean else 1


def _wait_console(child: subprocess.Popen, reason: list[tuple[str, bool]]) -> int:
    """The console process's exit status; once a signal came (``reason``), at most
    :data:`HANGUP_EXIT_S` more, then it is killed (a console whose terminal is gone can
    block in Textual's shutdown)."""
    while True:
        try:
            if not reason:
                return child.wait()
            try:
                return child.wait(HANGUP_EXIT_S)
            except subprocess.TimeoutExpired:
                child.kill()
                return child.wait()
        except _Signalled:
            continue


def run_attached(
    config: Config,
    socket_path: str,
    *,
    read_only: bool,
    verbose: bool,
    name: str | None = None,
    hosted_fd: int | None = None,
    drawn: Callable[[], None] | None = None,
) -> int:
    """``rx90tui attach``: the console over a running daemon's control socket, until quit or
    hang-up; the daemon keeps running either way. When the daemon goes, the console waits for
    it and attaches again (``RemoteBridge``). Returns 0 after a quit, 1 if it could not
    attach, or the terminal went away.

    ``hosted_fd``: the console process of ``rx90tui`` (:func:`_run_console_process`), on a
    socket to its parent's daemon; its exit status says how it ended (0 a quit,
    :data:`HOSTED_TERMINATED`, :data:`HOSTED_DAEMON_STOPPED`, else 1), and the parent says
    the rest. ``drawn``: called once the console is first drawn."""
    from rx90tui.console.remote import RemoteBridge  # only this command needs it

    bridge = RemoteBridge(config, socket_path, read_only=read_only, name=name, fd=hosted_fd)
    how: list[ConsoleEnd | None] = []

    def ended(reason: str | None, kind: ConsoleEnd | None) -> None:
        how.append(kind)
        gone = bridge.gone  # before the stop, which ends the wait
        bridge.stop(reason or "the console ended")
        if hosted_fd is not None:
            return  # the process hosting the daemon says how it ended
        after = f"the daemon was gone ({gone})" if gone else "the daemon keeps running"
        with contextlib.suppress(OSError):  # the terminal is gone (hang-up)
            print(
                f"rx90tui attach: detached ({reason or 'the console ended'}); {after}",
                file=sys.stderr,
            )

    status = _run_app(bridge, verbose, "rx90tui attach", ended, drawn)
    if hosted_fd is None or not how or how[0] is None:
        return status
    return HOSTED_STATUS.get(how[0], 1)


def _run_app(
    bridge: ConsoleBridge,
    verbose: bool,
    prog: str,
    ended: Callable[[str | None, ConsoleEnd | None], None],
    drawn: Callable[[], None] | None = None,
) -> int:
    """Start ``bridge`` and run the console on it; ``ended(reason, kind)`` runs however the
    console ends (both None: without a quit — the terminal went away), even on an error. The
    exit status: 0 after a quit, 1 if the bridge could not start or there was no quit."""
    if not _start(bridge, verbose, prog):
        return 1
    app = create_app(bridge)
    app.exit_watchdog_s = HANGUP_EXIT_S
    app.after_first_draw = drawn
    status = 1
    try:
        status = app.run() or 0
        if app._watchdog is not None:
            app._watchdog.cancel()
    finally:
        ended(app.exit_reason, app.exit_kind)
    return status if app.exit_reason is not None else 1


def _start(bridge: ConsoleBridge, verbose: bool, prog: str) -> bool:
    """Start ``bridge`` (its log at DEBUG if ``verbose``); False, and why on stderr, if it
    could not."""
    if verbose:
        logging.getLogger("rx90tui").setLevel(logging.DEBUG)
    try:
        bridge.start()
    except BridgeError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return False
    return True


def _print_log_tail(bridge: DaemonBridge, verbose: bool) -> None:
    """After the console closed: its warnings (all lines if verbose) on stderr, if it is there."""
    level = logging.DEBUG if verbose else logging.WARNING
    try:
        for line in bridge.log_since(0):
            if line.level >= level:
                print(f"{line.level_name:<7} {line.logger}: {line.message}", file=sys.stderr)
        if bridge.stop_reason:
            print(f"rx90tui: console closed: {bridge.stop_reason}", file=sys.stderr)
    except OSError:  # the terminal is gone (hang-up): the recording holds the log
        pass
