"""The operator console (issue 5), driven with Textual's Pilot against a real daemon.

The daemon runs on its bridge thread as in production; the legacy side is real sockets on
127.0.0.1 (an IHM client on the legacy port, a DREAMS client, simulated master sites).
"""

from __future__ import annotations

import asyncio
import math
import os
import re
import signal
import socket
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from textual import events
from textual.actions import parse as parse_action
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.containers import ScrollableContainer
from textual.screen import Screen
from textual.widgets import Checkbox, Input, Log, Static, TabbedContent
from textual.widgets._toast import Toast

from rx90tui.arm.model import ArmModel
from rx90tui.config import parse_config
from rx90tui.console.actions import ACTIONS, GLOBAL, Action
from rx90tui.console.app import (
    PANELS,
    ConfirmQuit,
    ConsoleApp,
    ConsoleEnd,
    create_app,
    repeated_holds,
    status_line,
)
from rx90tui.console.bridge import DaemonBridge
from rx90tui.console.format import (
    clock_time,
    display_deg,
    human_bytes,
    parse_number,
    range_bar,
    strip_chart,
)
from rx90tui.console.keybar import KeyBar
from rx90tui.console.panels.log import LogPanel
from rx90tui.console.panels.parameters import ParametersPanel
from rx90tui.console.panels.status import teleop_text
from rx90tui.console.panels.telemetry import JointTable
from rx90tui.core.holds import OPERATOR_STOP, TERMINAL_LOST
from rx90tui.core.state import TeleopStatus
from rx90tui.sim.site_sim import SiteSimulator
from tests.conftest import free_port

NARROW = (80, 24)
WIDE = (120, 40)


def make_config(
    params: dict[str, Any] | None = None, opto_port: int | None = None, **sections: Any
):
    return parse_config(
        {
            **sections,
            "platforms": {
                "ihm": {"port": free_port()},
                "dreams": {"port": free_port()},
                "opto": {"port": opto_port or free_port()},
                "fob": {"port": free_port()},
                "souris": {"port": free_port()},
            },
            "igrip": {"port": free_port()},
            "params": params or {},
        }
    )


async def until(predicate: Callable[[], Any], timeout: float = 5.0, what: str = "condition") -> Any:
    """Wait for ``predicate()`` to be truthy (polling, with a timeout: no fixed sleeps)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if loop.time() > end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


class Legacy:
    """A line client of the daemon (the Java IHM, or DREAMS), reading in the background."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        self.lines: list[str] = []
        self._task = asyncio.ensure_future(self._read())

    @classmethod
    async def connect(cls, port: int) -> Legacy:
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        return cls(reader, writer)

    async def _read(self) -> None:
        while line := await self.reader.readline():
            self.lines.append(line.decode("ascii").rstrip("\n"))

    def send(self, line: str) -> None:
        self.writer.write(line.encode("ascii") + b"\n")

    @property
    def telemetry(self) -> list[str]:
        return [x for x in self.lines if x.startswith("TM ")]

    async def states(self) -> list[int]:
        """Ask ``1000`` and return the eight states of the reply."""
        before = len([x for x in self.lines if not x.startswith("TM ")])
        self.send("1000")
        replies = await until(
            lambda: [x for x in self.lines if not x.startswith("TM ")][before:], what="1000 reply"
        )
        return [int(v) for v in replies[0].split()]

    async def close(self) -> None:
        self.writer.close()
        self._task.cancel()
        await asyncio.gather(self._task, return_exceptions=True)


@pytest.fixture(autouse=True)
def no_idle_wait(monkeypatch: pytest.MonkeyPatch) -> None:
    """Pilot waits after each key until the *process* looks idle (CPU time below 5 % of wall
    time), for up to a second. The daemon's thread keeps the process busier than that, so every
    key press would cost a second or two; the tests wait on their own conditions instead."""

    async def yield_briefly(min_sleep: float = 0.0, max_sleep: float = 0.0) -> None:
        for _ in range(3):
            await asyncio.sleep(0.002)

    monkeypatch.setattr("textual.pilot.wait_for_idle", yield_briefly)
    monkeypatch.setattr("textual.app.wait_for_idle", yield_briefly)


@pytest.fixture
async def started() -> AsyncIterator[Callable[..., Any]]:
    """Start bridges (and stop them after the test)."""
    bridges: list[DaemonBridge] = []

    async def start(config, **kwargs: Any) -> DaemonBridge:
        bridge = DaemonBridge(config, **kwargs)
        await asyncio.to_thread(bridge.start)
        bridges.append(bridge)
        return bridge

    yield start
    for bridge in bridges:
        await asyncio.to_thread(bridge.stop, "test over")


def checkbox(app: ConsoleApp, name: str) -> bool:
    return app.query_one(f"#param-{name}", Checkbox).value


def text_of(app: ConsoleApp, selector: str) -> str:
    return str(app.query_one(selector, Static).render())


# -- tests ---------------------------------------------------------------------------------
async def test_each_toggle_changes_the_daemon_and_the_legacy_side_sees_it(started) -> None:
    """Parameters keys at 80×24: telemetry to DREAMS and IHM starts and stops, ``1000`` follows."""
    bridge = await started(make_config({"IHM_Telem": 0, "DREAMS_Telem": 0}))
    state = bridge.daemon.state
    dreams = await Legacy.connect(bridge.daemon.dreams_listener.port)
    ihm = await Legacy.connect(bridge.daemon.ihm_listener.port)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await until(lambda: state["DREAMS_Stat"] == 1, what="DREAMS client counted")
        assert (await ihm.states())[1] == 1  # DREAMS_Stat in the 1000 reply
        # DREAMS_Telem on: telemetry flows to the DREAMS client
        await pilot.press("d")
        await until(lambda: len(dreams.telemetry) >= 5, what="DREAMS telemetry")
        # (the checkbox follows the daemon's snapshots, not the key: a loaded machine may
        # deliver five telemetry lines before the console's next redraw)
        await until(lambda: checkbox(app, "DREAMS_Telem"), what="DREAMS_Telem shown")
        # ... and off: it stops (every line sent has arrived, then no more are sent)
        await pilot.press("d")
        await until(lambda: state["DREAMS_Telem"] == 0, what="DREAMS_Telem 0")
        sent = bridge.daemon.telemetry_lines
        t0 = bridge.latest_joints().t
        await until(lambda: bridge.latest_joints().t - t0 > 0.2, what="telemetry ticks")
        assert bridge.daemon.telemetry_lines == sent
        await until(lambda: len(dreams.telemetry) == sent, what="in-flight lines")
        # IHM_Telem: the IHM client gets telemetry, and IHM_Telem_Stat says so in 1000
        await pilot.press("t")
        await until(lambda: len(ihm.telemetry) >= 3, what="IHM telemetry")
        await until(lambda: state["IHM_Telem_Stat"] == 1, what="IHM_Telem_Stat")
        assert (await ihm.states())[2] == 1
        # the other toggles, one key each, each flips the daemon's parameter and back
        for key, name in (
            ("o", "RobotRX90"),
            ("g", "IGRIP"),
            ("p", "ABS_POS"),
            ("a", "ABS_ORI"),
            ("i", "ArtCart"),
            ("c", "Susp"),
        ):
            before = state[name]
            await pilot.press(key)
            await until(lambda n=name, b=before: state[n] == 1 - b, what=f"{name} flipped")
            await until(lambda n=name: checkbox(app, n) == bool(state[n]), what=f"{name} shown")
            await pilot.press(key)
            await until(lambda n=name, b=before: state[n] == b, what=f"{name} back")
        # RobotRX90 off then on again: RX90_Stat in the 1000 reply tracks the robot link
        assert (await ihm.states())[0] == state["RX90_Stat"]
    await dreams.close()
    await ihm.close()


async def test_selecting_a_site_connects_it_and_1000_shows_it(started) -> None:
    sim = SiteSimulator("127.0.0.1", free_port(), rate_hz=100.0)
    await sim.start()
    try:
        bridge = await started(make_config(opto_port=sim.bound_port))
        ihm = await Legacy.connect(bridge.daemon.ihm_listener.port)
        app = create_app(bridge, handle_signals=False)
        async with app.run_test(size=NARROW) as pilot:
            await pilot.press("m")  # the site picker ...
            await until(
                lambda: "press its digit" in str(app.screen.query_one(Static).render()),
                what="the site picker",
            )
            await pilot.press("0")  # ... Optotrak, directly: FoB and the mouse never connected
            await until(lambda: bridge.daemon.state["SiteM"] == 0, what="SiteM 0")
            await until(
                lambda: "SiteM = 0 (Optotrak) applied" in text_of(app, "#param-message"),
                what="the outcome line",
            )
            await until(lambda: bridge.daemon.state["Opto_Stat"] == 1, what="Optotrak connected")
            states = await ihm.states()
            assert states[4] == 1 and states[7] == 1  # Opto_Stat, SockListen_Stat
            await pilot.press("3")
            await until(
                lambda: "Opto_Stat       ● on" in text_of(app, "#status-states"),
                what="status shows it",
            )
        await ihm.close()
    finally:
        await sim.stop()


async def test_a_legacy_10_line_changes_the_console_and_does_not_undo_it(started) -> None:
    """At a wide size: the IHM's ``10`` line shows within a refresh, with its source (SPEC §2.3)."""
    bridge = await started(make_config())
    state = bridge.daemon.state
    ihm = await Legacy.connect(bridge.daemon.ihm_listener.port)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=WIDE) as pilot:
        ihm.send("10 1 1 3 1 0 1 0 0 0 2.5 0")
        await until(
            lambda: checkbox(app, "IHM_Telem") and checkbox(app, "ABS_POS"), what="toggles follow"
        )
        await until(
            lambda: app.query_one("#param-CoefDem", Input).value == "2.5", what="CoefDem shown"
        )
        assert "ihm 127.0.0.1:" in text_of(app, "#src-IHM_Telem")
        # the console turns IHM_Telem off; the IHM's next identical 10 line does not undo it
        await pilot.press("t")
        await until(lambda: state["IHM_Telem"] == 0, what="console change applied")
        ihm.send("10 1 1 3 1 0 1 0 1 0 2.5 0")  # this connection changes only Susp
        await until(lambda: state["Susp"] == 1, what="the IHM's own change")
        await until(lambda: checkbox(app, "Susp"), what="Susp shown")
        assert state["IHM_Telem"] == 0 and not checkbox(app, "IHM_Telem")
        assert "console" in text_of(app, "#src-IHM_Telem")
    await ihm.close()


async def test_a_bad_coefdem_is_refused_and_never_applied(started) -> None:
    bridge = await started(make_config())
    state = bridge.daemon.state
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        coefdem = app.query_one("#param-CoefDem", Input)
        for bad in ("0", "-1", "abc", "nan", "1e9"):
            await pilot.press("e")
            await until(lambda: app.focused is coefdem, what="CoefDem focused")
            app.panel("parameters").show("param-message", "")
            await pilot.press(*bad, "enter")
            await until(lambda: "refused" in text_of(app, "#param-message"), what=f"{bad} refused")
            assert state["CoefDem"] == 1.0
            app.panel("parameters").focus()
        await pilot.press("e")
        await until(lambda: app.focused is coefdem, what="CoefDem focused")
        await pilot.press("2", ".", "5", "enter")
        await until(lambda: state["CoefDem"] == 2.5, what="a good CoefDem applied")
        refusals = [x for x in bridge.log_since(0) if "refused" in x.message]
        assert len(refusals) >= 5  # every refusal is in the log too


async def test_a_move_from_the_form_moves_the_simulated_arm(started) -> None:
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("4")
        await until(
            lambda: app.query_one("#move-J1", Input).value != "", what="current pose preset"
        )
        app.query_one("#move-J1", Input).value = "20"
        app.query_one("#move-duration", Input).value = "0.5"
        await pilot.press("j")
        await until(
            lambda: abs(math.degrees(bridge.latest_joints().measured_rad[0]) - 20.0) < 0.01,
            what="J1 at 20°",
        )
        await until(lambda: "last move" in text_of(app, "#move-outcome"), what="outcome shown")
        # a Cartesian move to the current pose plus 30 mm in z
        await pilot.press("n")
        z_input = app.query_one("#move-z", Input)
        z0 = float(z_input.value)
        z_input.value = f"{z0 + 30:.2f}"
        await pilot.press("l")
        model = app.model

        def z_now() -> float:
            return model.fk(bridge.latest_joints().measured_rad).position_m[2] * 1000

        await until(lambda: abs(z_now() - (z0 + 30)) < 0.5, what="the tool 30 mm higher")
        # a move the daemon refuses (a latched hold): the form says why
        await pilot.press("f9")
        await until(lambda: bridge.daemon.state.holds.get(OPERATOR_STOP), what="stop latched")
        await pilot.press("j")
        await until(lambda: "rejected" in text_of(app, "#move-outcome"), what="refusal shown")
        assert "latched hold" in text_of(app, "#move-outcome")


async def test_stop_latches_until_cleared_whatever_the_legacy_side_sends(started) -> None:
    bridge = await started(make_config())
    state = bridge.daemon.state
    ihm = await Legacy.connect(bridge.daemon.ihm_listener.port)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("f9")
        await until(lambda: state.holds.get(OPERATOR_STOP), what="latched hold")
        await until(
            lambda: "HOLD operator_stop" in text_of(app, "#status-line"),
            what="shown on every panel",
        )
        ihm.send("10 0 1 3 1 0 0 0 1 0 1 0")  # Susp 1 ...
        await until(lambda: state["Susp"] == 1, what="the IHM's first 10 line applied")
        ihm.send("10 0 1 3 1 0 0 0 0 0 1 0")  # ... then Susp 0: it must not release the arm
        await until(lambda: state["Susp"] == 0, what="the IHM's second 10 line applied")
        assert state.holds.get(OPERATOR_STOP) is not None
        assert "latched hold" in (bridge.daemon.move_refusal() or "")
        await pilot.press("f10")
        await until(lambda: state.holds.get(OPERATOR_STOP) is None, what="cleared")
        await until(
            lambda: "HOLD operator_stop" not in text_of(app, "#status-line"),
            what="status line cleared",
        )
        # the clutch from any panel, even while typing in an input (F8)
        await pilot.press("4")
        j1 = app.query_one("#move-J1", Input)
        j1.focus()
        typed = j1.value
        await pilot.press("f8")
        await until(lambda: state["Susp"] == 1, what="clutch open")
        assert app.focused is j1 and j1.value == typed  # the key went to the clutch, not the input
        await until(lambda: "OPEN" in text_of(app, "#status-line"), what="clutch shown open")
    await ihm.close()


async def test_a_platform_edit_reconnects_the_site(started) -> None:
    first = SiteSimulator("127.0.0.1", free_port(), rate_hz=100.0)
    second = SiteSimulator("127.0.0.1", free_port(), rate_hz=100.0)
    await first.start()
    await second.start()
    try:
        bridge = await started(make_config({"SiteM": 0}, opto_port=first.bound_port))
        state = bridge.daemon.state
        await until(
            lambda: first.outbox.clients and state["Opto_Stat"] == 1, what="first site connected"
        )
        app = create_app(bridge, handle_signals=False)
        async with app.run_test(size=NARROW) as pilot:
            await pilot.press("2")
            await until(
                lambda: app.query_one("#platform-port", Input).value == str(first.bound_port),
                what="prefill",
            )
            # a bad port is refused, nothing changes
            app.query_one("#platform-port", Input).value = "70000"
            app.query_one("#platform-port", Input).focus()
            await pilot.press("enter")
            await until(
                lambda: "refused" in text_of(app, "#platform-message"), what="bad port refused"
            )
            assert state.platforms[0].port == first.bound_port
            app.query_one("#platform-port", Input).value = str(second.bound_port)
            await pilot.press("enter")
            await until(lambda: second.outbox.clients, what="reconnected to the new address")
            await until(lambda: not first.outbox.clients, what="the old connection closed")
            await until(
                lambda: f"127.0.0.1:{second.bound_port}" in text_of(app, "#platform-table"),
                what="table",
            )
            await until(
                lambda: "connected" in text_of(app, "#platform-table"), what="connected shown"
            )
            assert state.platforms[0].port == second.bound_port
    finally:
        await first.stop()
        await second.stop()


@pytest.mark.parametrize("size", [NARROW, WIDE], ids=["80x24", "120x40"])
async def test_every_panel_is_reachable_and_fits(started, size: tuple[int, int]) -> None:
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=size) as pilot:
        for spec in PANELS:
            await pilot.press(spec.key)
            await until(lambda s=spec: app.query_one(TabbedContent).active == s.id, what=spec.title)
            await until(lambda s=spec: app.focused is app.panel(s.id), what=f"{spec.title} focused")
            panel = app.panel(spec.id)
            # shown and laid out (the layout pass may follow the focus change by a frame)
            await until(
                lambda p=panel: p.display and p.region.width > 0 and p.region.height > 0,
                what=f"{spec.title} laid out",
            )
            assert panel.region.right <= size[0] and panel.region.bottom <= size[1]
        # (the F-keys, and every other key, are pressed in the action registry's test)


async def test_two_panel_keys_in_one_burst_show_the_last_panel(
    started, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Keys typed ahead arrive together (over SSH, one packet): the panel of the last key is
    shown and stays shown; the switches do not bounce between the two panels."""
    activations: list[str] = []
    handler = ConsoleApp.on_tabbed_content_tab_activated

    def counted(app: ConsoleApp, event: TabbedContent.TabActivated) -> None:
        activations.append(event.pane.id or "")
        handler(app, event)

    monkeypatch.setattr(ConsoleApp, "on_tabbed_content_tab_activated", counted)
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.pause()
        for key in ("4", "3"):  # queued together, as the terminal driver does with a burst
            app.post_message(events.Key(key, key))
        await until(lambda: app.focused is app.panel("status"), what="Status focused")
        await pilot.pause()  # every widget's queue drained: the switches' messages are in
        settled = len(activations)
        for _ in range(5):  # ... and nothing more comes of them
            await pilot.pause()
            assert app.active_panel_id == "status" and app.focused is app.panel("status")
        assert len(activations) == settled, activations[settled:]


def _keys_of(bindings: list[Any]) -> set[str]:
    """The keys of Textual bindings (``Binding`` or tuples, ``"a,b"`` meaning two keys)."""
    return {
        key.strip()
        for b in bindings
        for key in (b.key if isinstance(b, Binding) else b[0]).split(",")
    }


def test_no_key_is_bound_twice_and_safety_keys_do_not_type() -> None:
    """The registry itself: on every panel each key means one thing, and the priority keys
    (which act even inside an input) are F-keys, never keys that type."""
    assert len({a.id for a in ACTIONS}) == len(ACTIONS)
    scopes = {GLOBAL, *(spec.id for spec in PANELS)}
    assert {a.scope for a in ACTIONS} <= scopes
    global_keys = [k for a in ACTIONS if a.scope == GLOBAL for k in a.keys]
    assert len(global_keys) == len(set(global_keys)), global_keys
    # Textual's own keys stay Textual's (ctrl+q, ctrl+c, the palette, focus moves, scrolling).
    textual_keys = _keys_of([*App.BINDINGS, *Screen.BINDINGS, *ScrollableContainer.BINDINGS])
    textual_keys.add(ConsoleApp.COMMAND_PALETTE_BINDING)
    assert not set(global_keys) & textual_keys
    for spec in PANELS:
        keys = [k for a in ACTIONS if a.scope == spec.id for k in a.keys]
        assert len(keys) == len(set(keys)), (spec.id, keys)
        assert not set(keys) & set(global_keys), spec.id  # a panel key would hide a global one
        assert not set(keys) & textual_keys, spec.id
        own = _keys_of(vars(spec.widget).get("BINDINGS", []))
        assert own == set(keys), spec.id  # a panel's own keys are the registry's
    assert _keys_of(ConsoleApp.BINDINGS) == set(global_keys)
    panel_classes = {spec.id: spec.widget for spec in PANELS}
    for action in ACTIONS:
        if action.priority:
            assert action.keys[0][0] == "f" and action.keys[0][1:].isdigit(), action.id
        target = ConsoleApp if action.scope == GLOBAL else panel_classes[action.scope]
        assert callable(getattr(target, f"action_{parse_action(action.action)[1]}", None)), (
            action.id
        )


async def test_every_action_answers_its_keys_on_its_panels_and_the_palette(started) -> None:
    """Through Textual's own key dispatch, each key of each action runs that action (a
    panel's on its panel; a global one resolves to the app on all seven panels, and is
    pressed on one of them); each action is among the command palette's commands, titled
    with its keys, and that command runs it (a panel's once its panel is shown).

    The action methods are replaced by recorders, so that STOP, quit or a move only say they
    were asked for (what they then do is tested on its own above)."""
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        show = app.action_show_panel  # the real one, to move between panels
        await pilot.pause()
        calls: list[tuple[str, str, tuple[Any, ...]]] = []  # (scope, method, arguments)

        def recorder(scope: str, name: str) -> Callable[..., None]:
            def record(*args: Any) -> None:
                calls.append((scope, name, args))
                if name == "show_panel":
                    show(*args)  # and show it: the palette shows a panel before its action

            return record

        for action in ACTIONS:
            node = app if action.scope == GLOBAL else app.panel(action.scope)
            name = parse_action(action.action)[1]
            setattr(node, f"action_{name}", recorder(action.scope, name))

        async def ran(action: Action, how: str, *, shown_first: bool = False) -> None:
            _, name, args = parse_action(action.action)
            expected = [(action.scope, name, args)]
            if shown_first:
                expected.insert(0, (GLOBAL, "show_panel", (action.scope,)))
            await until(lambda: len(calls) >= len(expected), what=f"{action.id} by {how}")
            assert calls == expected, how
            calls.clear()

        async def go_to(panel_id: str) -> None:
            # A switch ends in messages (the tabs', the focus's): drain every widget's queue
            # before and after, so that none lands after the next switch.
            await pilot.pause()
            show(panel_id)
            await pilot.pause()
            await until(lambda: app.focused is app.panel(panel_id), what=f"{panel_id} focused")
            assert app.active_panel_id == panel_id

        globals_ = [a for a in ACTIONS if a.scope == GLOBAL]
        for i, spec in enumerate(PANELS):
            await go_to(spec.id)
            # Every global key resolves to its action on every panel (as Textual will look it
            # up: the focused panel first, then the app) ...
            active = app.screen.active_bindings
            for action in globals_:
                for key in action.keys:
                    node, binding, enabled, _ = active[key]
                    assert node is app and binding.action == action.action and enabled, key
            # ... and pressing them runs them: the panel's own keys here, and the global
            # actions spread over the seven panels (those that show a panel last).
            mine = [a for a in ACTIONS if a.scope == spec.id] + sorted(
                globals_[i :: len(PANELS)], key=lambda a: a.id.startswith("panel-")
            )
            for action in mine:
                for key in action.keys:
                    await pilot.press(key)
                    await ran(action, f"{key} on {app.active_panel_id}")

        commands = {c.title: c for c in app.get_system_commands(app.screen)}
        for action in ACTIONS:
            assert f"({action.keys_label})" in action.palette_title
            command = commands[action.palette_title]
            assert command.help == action.help
            before = app.active_panel_id
            await command.callback()
            await ran(action, "palette", shown_first=action.scope != GLOBAL)
            if app.active_panel_id != before:
                await pilot.pause()  # the switch's messages all in, before the next switch
            if action.scope != GLOBAL:
                assert app.active_panel_id == action.scope


class BareApp(App[None]):
    """A bare Textual app with one Parameters panel. At module level, given its bridge: a class
    made in a test and closing over the bridge was kept by Textual's class caches for the rest
    of the run, with the bridge's daemon and its Ruckig generator, which nanobind then
    reported as leaked at exit (issue 18)."""

    def __init__(self, bridge: DaemonBridge) -> None:
        super().__init__()
        self.bridge = bridge

    def compose(self) -> ComposeResult:
        yield ParametersPanel(self.bridge, ArmModel(self.bridge.config.arm), id="panel")


async def test_a_panel_works_in_any_app_given_its_bridge(started) -> None:
    """A panel needs only what it is given (the bridge, an arm model), not the console app:
    the Parameters panel in a bare Textual app toggles the daemon's parameters and shows them."""
    bridge = await started(make_config({"IHM_Telem": 0}))
    state = bridge.daemon.state
    app = BareApp(bridge)
    async with app.run_test(size=NARROW) as pilot:
        panel = app.query_one(ParametersPanel)
        panel.focus()
        await pilot.press("t")
        await until(lambda: state["IHM_Telem"] == 1, what="IHM_Telem toggled")
        await until(lambda: bridge.snapshot().fields["IHM_Telem"] == 1, what="snapshot")
        panel.update_view(bridge.snapshot())
        assert checkbox(app, "IHM_Telem")
        await pilot.press("m", "0")  # the site picker, in any app: SiteM 3 -> 0
        await until(lambda: state["SiteM"] == 0, what="SiteM 0")


async def test_the_log_shows_rejected_lines_with_their_reason_and_filters(started) -> None:
    bridge = await started(make_config())
    ihm = await Legacy.connect(bridge.daemon.ihm_listener.port)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        ihm.send("10 0 1 7 1 0 0 0 0 0 1 0")  # SiteM 7: out of range
        await until(lambda: bridge.daemon.state.rejected["ihm"] == 1, what="rejected")
        await pilot.press("6")
        await until(lambda: app.active_panel_id == "log", what="log panel shown")
        await pilot.press("f")
        await until(
            lambda: app.focused is app.query_one("#log-filter", Input), what="filter focused"
        )
        await pilot.press(*"rejected")
        await until(
            lambda: app.query_one("#log-filter", Input).value == "rejected", what="filter typed"
        )
        panel = app.query_one(LogPanel)
        await until(lambda: panel.visible_lines(), what="filtered lines")
        lines = panel.visible_lines()
        assert all("rejected" in x.lower() for x in lines)
        assert any("SiteM" in x and "ihm 127.0.0.1" in x for x in lines)
    await ihm.close()


async def test_quit_asks_first(started) -> None:
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("q")
        await until(lambda: isinstance(app.screen, ConfirmQuit), what="confirmation")
        await pilot.press("n")
        await until(lambda: not isinstance(app.screen, ConfirmQuit), what="stayed")
        assert app.is_running
        await pilot.press("q", "y")
        await until(lambda: not app.is_running, what="quit")
    assert app.exit_reason == "operator quit" and app.exit_kind is ConsoleEnd.QUIT


async def test_recording_starts_and_stops_from_the_console(started, tmp_path: Path) -> None:
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    path = tmp_path / "session.jsonl"
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("7")
        app.query_one("#record-path", Input).value = str(path)
        await pilot.press("r")
        await until(lambda: "● REC" in text_of(app, "#status-line"), what="recording indicator")
        await until(lambda: str(path) in text_of(app, "#record-status"), what="file name shown")
        await pilot.press("r")
        await until(lambda: "stopped" in text_of(app, "#record-status"), what="stopped")
    assert path.stat().st_size > 0
    assert bridge.recorder.status().active is False


async def test_a_recording_is_named_after_the_time_it_starts_not_the_console(
    started, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 9: the default file name carried the console's start time. Issue 18: it went
    into the daemon's working directory; it goes into ``[record] directory``."""
    monkeypatch.chdir(tmp_path)  # not where the file goes
    sessions = tmp_path / "sessions"
    bridge = await started(make_config(record={"directory": str(sessions)}))
    app = create_app(bridge, handle_signals=False)

    def name_at(wall: float) -> str:
        return time.strftime("session-%Y%m%d-%H%M%S.jsonl", time.localtime(wall))

    async with app.run_test(size=NARROW) as pilot:
        opened = name_at(time.time())
        await pilot.press("7")
        # the clock must have moved on to another second since the console opened
        await until(lambda: name_at(time.time()) != opened, what="the next second")
        before = name_at(time.time())
        await pilot.press("r")
        await until(lambda: "● REC" in text_of(app, "#status-line"), what="recording indicator")
        after = name_at(time.time())
        await pilot.press("r")
        await until(lambda: "stopped" in text_of(app, "#record-status"), what="stopped")
    assert not list(tmp_path.glob("session-*.jsonl"))
    files = sorted(p.name for p in sessions.glob("session-*.jsonl"))
    assert len(files) == 1 and before <= files[0] <= after, (files, opened, before, after)
    assert bridge.recorder.status().path == str(sessions / files[0])


async def test_a_hangup_latches_a_hold_and_closes_the_session(started, tmp_path: Path) -> None:
    """SIGHUP (the SSH session dropped): terminal_lost latched, sockets and recording closed."""
    record = tmp_path / "hup.jsonl"
    bridge = await started(make_config(), record=str(record))
    ihm_port = bridge.daemon.ihm_listener.port
    app = create_app(bridge, handle_signals=True)
    async with app.run_test(size=NARROW):
        os.kill(os.getpid(), signal.SIGHUP)
        await until(lambda: not app.is_running, what="the console closed")
    await asyncio.to_thread(bridge.stop, app.exit_reason)
    hold = bridge.daemon.state.holds.get(TERMINAL_LOST)
    assert hold is not None and hold.kind == "latched" and "SIGHUP" in hold.reason
    assert app.exit_reason == "terminal lost (SIGHUP)"
    assert app.exit_kind is ConsoleEnd.TERMINAL_LOST
    assert any("terminal lost" in x.message for x in bridge.log_since(0))
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", ihm_port), timeout=1).close()
    assert not bridge.recorder.status().active
    text = record.read_text()
    assert TERMINAL_LOST in text and "console terminal lost (SIGHUP)" in text


async def test_status_line_before_start_and_when_stopped(started) -> None:
    assert str(status_line(None)) == "starting…"
    bridge = await started(make_config())
    await asyncio.to_thread(bridge.stop, "test")
    assert "DAEMON STOPPED" in str(status_line(bridge.snapshot()))
    assert bridge.submit(print).exception() is not None  # actions after stop are refused


# -- pure helpers ----------------------------------------------------------------------------
async def test_the_key_bar_shows_the_keys_of_the_panel_and_a_click_presses_one(started) -> None:
    bridge = await started(make_config())
    state = bridge.daemon.state
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=WIDE) as pilot:
        bar = app.query_one(KeyBar)
        await until(lambda: "Toggle" in str(bar.render()), what="the Parameters keys")
        assert "f9/s STOP" in str(bar.render()) and "▏^p" in str(bar.render())
        await pilot.press("4")
        await until(lambda: "Go joints" in str(bar.render()), what="the Move keys")
        assert "Toggle" not in str(bar.render())
        # mouse works too: a click on the STOP key latches the operator's stop
        column = str(bar.render()).index("f9/s STOP")
        assert bar.key_at(column) == "f9"
        await pilot.click(KeyBar, offset=(column, 0))
        await until(lambda: state.holds.get(OPERATOR_STOP), what="the click's latched hold")


async def test_the_telemetry_table_shows_the_joints_the_flange_and_the_plot(started) -> None:
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=WIDE) as pilot:
        await pilot.press("5")
        table = app.query_one("#telemetry-table", JointTable)  # (the overview has one too)
        await until(lambda: "flange xyz" in table.text, what="the table drawn")
        await until(lambda: len(bridge.joint_history(1.0)) > 5, what="a few readings")
        await until(lambda: any(c in table.text for c in "▁▂▃▄▅▆▇█"), what="the plot")
        rows = table.text.splitlines()
        assert "last 10 s" in rows[0]
        reading = bridge.latest_joints()
        for j in range(6):  # the arm is at rest: the values shown are the latest reading's
            name, value = rows[1 + j].split()[:2]
            assert name == f"J{j + 1}"
            assert float(value) == pytest.approx(math.degrees(reading.measured_rad[j]), abs=0.01)
        # the rendered screen holds what the table holds (the lines reach the terminal)
        screen = [strip.text for strip in app.screen._compositor.render_strips()]
        assert any(rows[1].split("├")[0] in line for line in screen)


def test_range_bar_places_the_value() -> None:
    assert range_bar(-160, -160, 160, 12) == "├●─────────┤"
    assert range_bar(160, -160, 160, 12) == "├─────────●┤"
    assert range_bar(0, -160, 160, 12).index("●") in (5, 6)
    assert range_bar(500, -160, 160, 12) == range_bar(160, -160, 160, 12)  # clamped


def test_strip_chart_scale_and_width() -> None:
    assert strip_chart([], 5, 1.0) == "     "
    flat = strip_chart([10.0] * 50, 10, 2.0)
    assert len(flat) == 10 and len(set(flat)) == 1  # at rest: a flat line, not noise
    ramp = strip_chart([float(i) for i in range(100)], 10, 2.0)
    assert ramp[0] == "▁" and ramp[-1] == "█" and list(ramp) == sorted(ramp)
    assert strip_chart([1.0, 2.0], 6, 0.1).startswith("    ")


def test_parse_number_uses_the_protocol_grammar() -> None:
    assert parse_number(" 2.5 ", "CoefDem") == 2.5
    for bad in ("nan", "inf", "0x10", "1_0", ""):
        with pytest.raises(ValueError, match="CoefDem"):
            parse_number(bad, "CoefDem")


def test_human_bytes() -> None:
    assert human_bytes(812) == "812 B"
    assert human_bytes(12_345) == "12.3 kB"
    assert human_bytes(4_560_000) == "4.56 MB"


async def test_safety_is_always_visible_at_80x24(started, tmp_path: Path) -> None:
    """At 80×24 every panel's key bar shows the clutch, STOP and clear-holds keys with their
    letter alternatives; the status line keeps HOLD with its clearing key and REC whole; a
    toast covers neither the status line nor the key bar."""
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW, notifications=True) as pilot:
        bar = app.query_one(KeyBar)
        for p in PANELS:
            await pilot.press(p.key)
            await until(lambda p=p: app.active_panel_id == p.id, what=f"panel {p.id}")
            await pilot.pause()
            shown = str(bar.render())
            assert len(shown) <= NARROW[0], shown
            for needed in ("f8/c", "f9/s STOP", "f10/x"):
                assert needed in shown, (p.id, shown)
            assert bar.key_at(shown.index("f9/s STOP")) == "f9"
        app.query_one("#record-path", Input).value = str(tmp_path / "session.jsonl")
        await pilot.press("f9")
        await pilot.press("r")
        await until(lambda: "● REC" in text_of(app, "#status-line"), what="recording shown")
        line = text_of(app, "#status-line")
        assert "HOLD operator_stop (F10 clears)" in line and "● REC" in line, line
        assert len(line) <= NARROW[0]
        app.notify("a toast")
        await until(lambda: app.screen.query(Toast), what="toast")
        await pilot.pause()
        for toast in app.screen.query(Toast):
            assert toast.region.y >= 1 and toast.region.bottom <= NARROW[1] - 1, toast.region
        await pilot.press("r")


async def test_a_move_shows_moving_and_one_truthful_outcome_line(started) -> None:
    """While a move order executes the status line says MOVING; a Cartesian order with
    ArtCart = 0 is reported as one; a rejection replaces the "sent" line (one outcome line);
    every Parameters action writes its outcome."""
    bridge = await started(make_config({"ArtCart": 0}))
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("4")
        await until(lambda: app.query_one("#move-z", Input).value != "", what="current pose")
        z_input = app.query_one("#move-z", Input)
        z_input.value = f"{float(z_input.value) - 40:.2f}"
        app.query_one("#move-duration", Input).value = "3"
        await pilot.press("l")
        await until(lambda: "MOVING" in text_of(app, "#status-line"), what="MOVING shown")
        assert "IDLE" not in text_of(app, "#status-line")
        await until(
            lambda: (
                "Cartesian order, joint interpolation (ArtCart 0)" in text_of(app, "#move-outcome")
            ),
            what="the Cartesian order reported as one",
        )
        await pilot.press("f9")
        await until(lambda: bridge.daemon.state.holds.get(OPERATOR_STOP), what="stop latched")
        await pilot.press("j")
        await until(lambda: "rejected" in text_of(app, "#move-outcome"), what="rejection")
        assert not app.query(".message").filter("#move-message")  # no second, stale line
        assert "sent" not in text_of(app, "#move-outcome")
        await pilot.press("f10")
        await pilot.press("1")
        await pilot.press("e")
        await pilot.press(*"0.5", "enter")
        await until(lambda: "CoefDem = 0.5 applied" in text_of(app, "#param-message"), what="e")
        app.panel("parameters").focus()
        await pilot.press("t")
        await until(lambda: "IHM_Telem = " in text_of(app, "#param-message"), what="toggle outcome")
        await until(lambda: "applied" in text_of(app, "#param-message"), what="toggle applied")


async def test_the_site_picker_chooses_the_site_directly(started) -> None:
    """``m`` then ``3`` goes from Optotrak straight to the IHM: FoB and the 3D mouse are never
    selected on the way (they would be connected); Escape closes the picker, nothing changes."""
    bridge = await started(make_config({"SiteM": 0}))
    state = bridge.daemon.state
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("m")
        await until(lambda: app.screen is not app.screen_stack[0], what="the site picker")
        await pilot.press("escape")
        await until(lambda: "picker closed" in text_of(app, "#param-message"), what="kept")
        assert state["SiteM"] == 0
        await pilot.press("m")
        await until(lambda: app.screen is not app.screen_stack[0], what="the site picker")
        await pilot.press("3")
        await until(lambda: state["SiteM"] == 3, what="SiteM 3")
        assert app.active_panel_id == "parameters"  # the digit picked, it showed no panel
        site_lines = [x.message for x in bridge.log_since(0) if "SiteM" in x.message]
        assert site_lines and not any(("-> 1" in x or "-> 2" in x) for x in site_lines), site_lines


async def test_escape_leaves_an_input_and_the_platform_fields_have_keys(started) -> None:
    """After typing in an input, Escape gives the keyboard back to the panel: a digit then
    switches panels instead of typing. On Platforms, ``h`` and ``p`` reach host and port."""
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("e", *"2")
        coef = app.query_one("#param-CoefDem", Input)
        assert app.focused is coef
        await pilot.press("escape")
        await until(lambda: app.focused is app.panel("parameters"), what="panel focused")
        typed = coef.value
        await pilot.press("2")
        await until(lambda: app.active_panel_id == "platforms", what="the digit switched panels")
        assert coef.value == typed
        for key, field in (("h", "#platform-host"), ("p", "#platform-port")):
            await until(lambda: app.focused is app.panel("platforms"), what="platforms focused")
            await pilot.press(key)
            await until(lambda f=field: app.focused is app.query_one(f, Input), what=field)
            await pilot.press("escape")
        await until(lambda: app.focused is app.panel("platforms"), what="back to the panel")
        await pilot.press("4")  # on Move too (every panel): into J1 and out again
        app.query_one("#move-J1", Input).focus()
        await pilot.press("escape", "5")
        await until(lambda: app.active_panel_id == "telemetry", what="escape on Move")


async def test_log_lines_wrap_so_a_rejection_reads_whole(started) -> None:
    """At 80 columns a rejected line's whole reason is on screen: the Log panel wraps long
    lines (continuations indented), and wraps them again when the terminal is resized."""
    bridge = await started(make_config())
    ihm = await Legacy.connect(bridge.daemon.ihm_listener.port)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        ihm.send("10 0 1 7 1 0 0 0 0 0 1 0")  # SiteM 7: out of range
        await until(lambda: bridge.daemon.state.rejected["ihm"] == 1, what="rejected")
        await pilot.press("6")
        await until(lambda: app.active_panel_id == "log", what="log panel shown")
        panel = app.query_one(LogPanel)
        view = app.query_one("#log-view", Log)
        whole = next(x for x in panel.visible_lines() if "SiteM" in x and "rejected" in x.lower())
        assert len(whole) > NARROW[0]  # the case that was cut

        def on_screen() -> str:
            return " ".join(line.strip() for line in view.lines)

        await until(lambda: " ".join(whole.split()) in " ".join(on_screen().split()), what="wrap")
        assert max(len(line) for line in view.lines) <= view.size.width
        await pilot.resize_terminal(100, 30)
        await until(lambda: view.size.width > NARROW[0], what="resized")
        await until(lambda: max(len(x) for x in view.lines) > NARROW[0] - 2, what="rewrapped")
        assert " ".join(whole.split()) in " ".join(on_screen().split())
    await ihm.close()


def test_a_half_turn_displays_as_180_not_minus_180() -> None:
    assert display_deg(-math.pi) == 180.0
    assert display_deg(math.pi) == 180.0
    assert display_deg(math.radians(-179.999)) == 180.0  # rounds onto the wrap
    assert display_deg(math.radians(-90.0)) == -90.0
    assert f"{display_deg(-1e-9):.2f}" == "0.00"


async def test_who_changed_a_parameter_and_when_fit_at_80x24(started) -> None:
    """At 80×24 each Parameters row shows who changed it and when, whole, in its column."""
    bridge = await started(make_config({"IHM_Telem": 1, "SiteM": 0}))
    ihm = await Legacy.connect(bridge.daemon.ihm_listener.port)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        ihm.send("10 0 1 3 1 0 0 0 0 0 2.5 0")  # the IHM's first line: every field, CoefDem 2.5
        await until(lambda: bridge.daemon.state["CoefDem"] == 2.5, what="applied")
        for name in ("IHM_Telem", "SiteM", "CoefDem"):
            widget = app.query_one(f"#src-{name}", Static)
            await until(lambda w=widget: "ihm 127.0.0.1:" in str(w.render()), what=name)
            await pilot.pause()
            change = bridge.snapshot().last_change[name]
            who_when = f"{change.source} {clock_time(change.wall)}"
            shown = str(widget.render())
            assert shown.startswith(who_when), shown
            assert widget.region.right <= NARROW[0] and widget.size.width >= len(who_when)
    await ihm.close()


async def test_repeated_holds_show_once_with_a_count_and_refusals_say_what_to_do(started) -> None:
    """Holds flickering with engaged (the jump rule at CoefDem 100) show as one steady
    ``HELD ×N`` with the reason, as long as the daemon counts them; a refused engagement says
    what to do."""
    bridge = await started(make_config())
    base = bridge.snapshot()
    jump = "jump of 0.4 m between samples"
    for status in ("holding", "engaged"):  # the daemon's count, whatever the status now
        snap = replace(base, teleop=TeleopStatus(status, "x", repeats=5, repeat_reason=jump))
        shown = str(status_line(snap, NARROW[0], repeated_holds(snap)))
        assert "HELD ×5" in shown and jump in shown and "ENGAGED" not in shown
    later = replace(base, teleop=TeleopStatus("engaged", "following"))  # the count ended
    assert repeated_holds(later) is None
    assert "ENGAGED" in str(status_line(later, NARROW[0], repeated_holds(later)))
    refused = TeleopStatus("holding", "engagement refused: wrist singular (J5 near 0)")
    text = str(teleop_text(replace(base, teleop=refused)))
    assert "what to do: select the IHM (m then 3), move away from the singularity" in text


async def test_enter_submits_and_leaves_the_input_so_a_digit_is_a_panels_again(started) -> None:
    """Issue 18 point 10: after Enter the focus stayed in the input: J1 ``30`` + Enter sent
    the move, then ``5`` (Telemetry) made J1 ``305``; port ``25011`` + Enter, then ``1``,
    gave ``250111``. Enter submits and leaves the input."""
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("4")
        j1 = app.query_one("#move-J1", Input)
        j1.focus()
        j1.value = ""
        await pilot.press("3", "0", "enter")
        await until(lambda: not j1.has_focus, what="J1 left")
        await pilot.press("5")
        await until(lambda: app.active_panel_id == "telemetry", what="the Telemetry panel")
        assert j1.value == "30"
        await pilot.press("2")
        await until(lambda: app.active_panel_id == "platforms", what="the Platforms panel")
        port = app.query_one("#platform-port", Input)
        port.focus()
        port.value = ""
        await pilot.press(*"25011", "enter")
        await until(lambda: not port.has_focus, what="the port left")
        await pilot.press("1")
        await until(lambda: app.active_panel_id == "parameters", what="the Parameters panel")
        assert port.value == "25011"


def screen_text(app: ConsoleApp) -> str:
    """What the terminal shows now, as plain text: the compositor's full frame, rendered as
    ``export_screenshot`` does, one line per row (cut text is cut here too)."""
    import io

    from rich.console import Console

    width, height = app.size
    console = Console(
        width=width, height=height, file=io.StringIO(), force_terminal=True, record=True
    )
    frame = app.screen._compositor.render_update(full=True, screen_stack=app._background_screens)
    console.print(frame)
    return console.export_text(styles=False)


def flowing(text: str) -> str:
    """``text`` with its line breaks and runs of spaces as single spaces: a string wrapped
    onto the next line reads whole."""
    return " ".join(text.split())


async def test_nothing_is_cut_at_80x24(started) -> None:
    """Issue 18 point 18: at 80×24 the Parameters key bar read ``tdogpai Toggl``, the SiteM
    row's description and the Cartesian row (``yaw -150.0``) were cut, the Recording
    placeholder read "(named when recording", the HELD reason "operator_stop: st…", and
    Platforms gave a site's last message as just ``site``. Each reads whole on the screen."""
    from rx90tui.protocols.ihm_param import FIELD_BY_NAME

    # (a loaded machine's demo samples can come over 100 ms apart: the watchdog's holds would
    # then head the run of holds below, with a shorter reason than the jump rule's)
    bridge = await started(make_config(teleop={"watchdog_s": 5.0}), demo=True)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await until(lambda: "ENGAGED" in text_of(app, "#status-line"), timeout=20, what="demo")
        # Parameters: the key bar's words whole; SiteM's description whole (wrapped)
        doc = FIELD_BY_NAME["SiteM"].doc
        await until(lambda: "▼ demo " in screen_text(app), what="who set SiteM")
        await until(lambda: doc in flowing(screen_text(app)), what=f"{doc!r} whole")
        screen = screen_text(app)
        assert "tdogpai Toggle " in screen and "Toggl " not in screen, screen
        # Move: six Cartesian values of seven characters each, every digit shown
        await pilot.press("4")
        await until(lambda: app.active_panel_id == "move", what="the Move panel")
        values = {"x": "-900.00", "y": "-900.00", "z": "-300.00"}
        values |= {"roll": "-180.00", "pitch": "-150.00", "yaw": "-150.00"}
        for name, value in values.items():
            app.query_one(f"#move-{name}", Input).value = value
        shown = " ".join(f"{name} {value}" for name, value in values.items())
        await until(lambda: shown in flowing(screen_text(app)), what=f"{shown!r}")
        # Recording: the placeholder and the naming rule whole
        await pilot.press("7")
        await until(lambda: app.active_panel_id == "recording", what="the Recording panel")
        for whole in (
            "file empty: session-YYYYmmdd-HHMMSS.jsonl",
            "A file name left empty is named when the recording starts.",
        ):
            await until(lambda w=whole: w in flowing(screen_text(app)), what=f"{whole!r}")
        # Platforms: a site's state in words, the selected one's last sample's age
        await pilot.press("2")
        await until(lambda: app.active_panel_id == "platforms", what="the Platforms panel")
        await until(lambda: "last sample" in screen_text(app), what="the age")
        rows = {line.split()[1]: line for line in screen_text(app).splitlines()[3:8]}
        assert "connected; last sample" in rows["Opto"], rows
        assert rows["FoB"].rstrip().endswith("not selected"), rows
        assert rows["Ihm"].rstrip().endswith("0 clients"), rows
        # recurring holds (the jump rule at CoefDem 100): HELD ×N with its whole reason
        await asyncio.to_thread(lambda: bridge.set_param("CoefDem", 100).result(5))
        await until(lambda: "HELD ×" in text_of(app, "#status-line"), timeout=15, what="HELD")
        reason = bridge.snapshot().teleop.repeat_reason
        assert reason and "tool jump" in reason and len(reason) > 32  # longer than the former cut
        top = lambda: flowing("\n".join(screen_text(app).splitlines()[:2]))  # noqa: E731
        await until(lambda: reason in top(), what=f"{reason!r} whole: {top()!r}")
        assert app.query_one("#status-line").region.height == 2  # wrapped, not cut
        assert "1 Parameters" in screen_text(app).splitlines()[2]  # the tabs below it


async def test_an_unplugged_tracker_is_shown_silent_with_its_age_rising(started) -> None:
    """Issue 18 point 14, through a real site client: a FoB site on loopback streams a pose
    that does not change (as a 3D mouse streams its held pose, unplugged or not): Platforms
    says how long the pose has not changed. The site then goes silent, its connection kept
    (the Bird unplugged behind its driver): the last sample's age rises on Platforms and in
    the status line, and ``FoB_Stat`` goes off after the site timeout. The site then closes:
    the age keeps rising, the site shows its fault."""
    from rx90tui.protocols.p1_site import PoseSample, format_pose_line
    from tests.conftest import SiteServer

    site = await SiteServer().start()
    ports = {name: {"port": free_port()} for name in ("ihm", "dreams", "opto", "souris")}
    config = parse_config(
        {
            "platforms": {**ports, "fob": {"port": site.port}},
            "igrip": {"port": free_port()},
            "params": {"SiteM": 1},
        }
    )
    bridge = await started(config)
    stop = asyncio.Event()

    async def stream() -> None:
        t = 0.0
        while not stop.is_set():
            t += 0.01
            site.send(format_pose_line(PoseSample(t, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0)))
            await asyncio.sleep(0.01)

    streaming = asyncio.ensure_future(stream())
    app = create_app(bridge, handle_signals=False)
    try:
        async with app.run_test(size=NARROW) as pilot:
            await pilot.press("2")
            await until(lambda: app.active_panel_id == "platforms", what="Platforms")

            def fob_row() -> str:  # its line, and the next one if its message went there
                lines = text_of(app, "#platform-table").splitlines() + [""]
                i = next(i for i, line in enumerate(lines) if " FoB " in line)
                more = lines[i + 1] if lines[i + 1].startswith("    ") else ""
                return flowing(lines[i] + " " + more)

            unchanged = r"last sample \d+ ms ago, pose unchanged \d+\.\d s"
            await until(lambda: re.search(unchanged, fob_row()), timeout=10, what="unchanged")
            assert "connected" in fob_row() and bridge.snapshot().fields["FoB_Stat"] == 1
            stop.set()
            await streaming
            await until(lambda: "silent" in fob_row(), timeout=10, what=f"silent: {fob_row()}")
            assert bridge.snapshot().fields["FoB_Stat"] == 0
            first = bridge.snapshot().site_age_s
            assert first > bridge.config.teleop.site_timeout_s
            await until(lambda: bridge.snapshot().site_age_s > first + 0.3, what="rising")
            line = lambda: text_of(app, "#status-line")  # noqa: E731
            await until(lambda: "site Flock of Birds: no sample" in line(), what=line())
            assert "HELD" not in line()  # one long silence: its live age, not a count
            await pilot.press("3")
            await until(lambda: app.active_panel_id == "status", what="Status")
            await until(
                lambda: re.search(r"FoB_Stat\s+○ off", text_of(app, "#status-states")),
                what="FoB_Stat off",
            )
            # the site closes: its age keeps rising, the state says the fault
            await site.stop()
            await pilot.press("2")
            await until(lambda: "fault" in fob_row(), timeout=10, what=f"fault: {fob_row()}")
            age = bridge.snapshot().site_age_s
            await until(lambda: bridge.snapshot().site_age_s > age + 0.3, what="still rising")
            assert "last sample" in fob_row()
    finally:
        stop.set()
        await asyncio.gather(streaming, return_exceptions=True)
        await site.stop()
