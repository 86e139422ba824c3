"""Move panel: a joint form and a Cartesian form, sent as a legacy ``10000`` move order would be.

Joints are typed in degrees, positions in millimetres, roll/pitch/yaw in degrees; the order
goes to the daemon in the protocol's units (rad, m, s). The panel shows why moves are refused
now, and the outcome of the last one (executed, slowed down to respect VMAX, rejected…).
"""

from __future__ import annotations

import logging
import math
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal
from textual.widgets import Button, Input, Static

from rx90tui.arm.model import ArmModel
from rx90tui.console.actions import app_action, bindings_for, hint
from rx90tui.console.bridge import MoveReport, Snapshot
from rx90tui.console.format import clock_time, display_deg, parse_number
from rx90tui.console.link import ConsoleBridge
from rx90tui.console.panels.base import Panel
from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.p3_ihm import MOVE_CARTESIAN, MOVE_JOINTS, MoveOrder

#: READY in the V+ joint convention (the arm straight up), degrees.
READY_DEG = (0.0, -90.0, 90.0, 0.0, 0.0, 0.0)
JOINT_FIELDS = tuple(f"J{j}" for j in range(1, 7))
CART_FIELDS = ("x", "y", "z", "roll", "pitch", "yaw")
CART_UNITS = ("mm", "mm", "mm", "°", "°", "°")


def joint_order(values_deg: list[float], duration_s: float) -> MoveOrder:
    """A type-0 move order from joint angles in degrees (raises BadLine if invalid)."""
    return MoveOrder(MOVE_JOINTS, tuple(math.radians(v) for v in values_deg), duration_s)


def cartesian_order(values_mm_deg: list[float], duration_s: float) -> MoveOrder:
    """A type-1 move order from x y z (mm) and roll pitch yaw (deg) (raises BadLine)."""
    x, y, z, roll, pitch, yaw = values_mm_deg
    values = (
        x / 1000.0,
        y / 1000.0,
        z / 1000.0,
        math.radians(roll),
        math.radians(pitch),
        math.radians(yaw),
    )
    return MoveOrder(MOVE_CARTESIAN, values, duration_s)


def describe_move(report: MoveReport, cartesian_order: bool | None = None) -> Text:
    """The last move event for the operator.

    ``cartesian_order``: whether the order was a Cartesian one (type 1), when the event does
    not carry the order (finished, preempted); with ``ArtCart`` = 0 such an order is planned
    as a joint move to its inverse kinematics solution, and the line says so rather than
    calling it a joint move.
    """
    if report.detail.order is not None:
        cartesian_order = report.detail.order.move_type == MOVE_CARTESIAN
    style = {"rejected": "bold red", "slowed": "bold yellow", "preempted": "yellow"}.get(
        report.outcome, "green"
    )
    text = Text(f"last move ({report.source} {clock_time(report.wall)}): ")
    text.append(report.outcome, style=style)
    if report.reason:
        text.append(f" — {report.reason}")
    move = report.detail
    if cartesian_order and move.cartesian is False:
        text.append(" — Cartesian order, joint interpolation (ArtCart 0)")
    if move.description:
        text.append(f" — {move.description}")
    elif move.duration_s is not None and report.outcome in ("executed", "slowed"):
        req = move.requested_duration_s
        text.append(f" — {move.duration_s:.2f} s")
        if report.outcome == "slowed" and req is not None:
            text.append(f" (slowed to respect VMAX: {req:.2f} s requested)")
    return text


class MovePanel(Panel):
    """The two forms and their Go keys, the READY and current-pose presets (keys: actions.py)."""

    DEFAULT_CSS = """
    MovePanel Input { width: 9; }
    MovePanel .label { width: auto; padding: 0 1 0 1; }
    /* the Cartesian row's six fields fit 80 columns with a -180.00 in each (issue 18) */
    MovePanel .fields .label { padding: 0 1 0 0; }
    MovePanel .form-title { width: 24; text-style: bold; }
    MovePanel Button { margin-right: 1; min-width: 0; width: auto; }
    MovePanel #move-buttons { height: 1; margin-top: 1; }
    """

    BINDINGS = bindings_for("move")

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        super().__init__(bridge, model, **kwargs)
        self._last_form = "joints"
        #: the move report last shown in the outcome line: a newer one replaces what is there
        self._report_shown: MoveReport | None = None
        #: move ids whose order was Cartesian (the finished event does not carry the order)
        self._cartesian_ids: set[int] = set()

    def compose(self) -> ComposeResult:
        yield Static("Joint move (degrees, V+ convention)", classes="heading")
        with Horizontal(classes="row fields"):
            for name in JOINT_FIELDS:
                yield Static(name, classes="label")
                yield Input(compact=True, id=f"move-{name}", select_on_focus=True)
        yield Static("Cartesian move (tool in World: mm, roll pitch yaw °)", classes="heading")
        with Horizontal(classes="row fields"):
            for name in CART_FIELDS:
                yield Static(name, classes="label")
                yield Input(compact=True, id=f"move-{name}", select_on_focus=True)
        with Horizontal(classes="row"):
            yield Static("duration s", classes="label")
            yield Input("2.0", compact=True, id="move-duration", select_on_focus=True)
        with Horizontal(id="move-buttons"):
            yield Button(f"Go joints ({hint('go-joints')})", compact=True, id="move-go-joints")
            yield Button(f"Go Cart. ({hint('go-cartesian')})", compact=True, id="move-go-cartesian")
            yield Button(f"READY ({hint('preset-ready')})", compact=True, id="move-ready")
            yield Button(f"Current ({hint('preset-current')})", compact=True, id="move-current")
            yield Button(
                f"STOP ({hint('stop')})",
                compact=True,
                variant="error",
                id="move-stop",
                action=app_action("stop"),  # the app's stop, exactly as its key
            )
        yield Static("", classes="message", id="move-refusal")
        # One current outcome line: the newest of "sent", a refusal, the daemon's report.
        yield Static("", classes="message", id="move-outcome")

    def on_mount(self) -> None:
        self.call_after_refresh(self.action_preset_current)

    # -- presets -----------------------------------------------------------------------------
    def _fill(self, names: tuple[str, ...], values: tuple[float, ...], fmt: str = "{:.2f}") -> None:
        for name, value in zip(names, values, strict=True):
            self.query_one(f"#move-{name}", Input).value = fmt.format(value)

    def action_preset_ready(self) -> None:
        self._fill(JOINT_FIELDS, READY_DEG)
        self._last_form = "joints"

    def action_preset_current(self) -> None:
        reading = self.bridge.latest_joints()
        if reading is None:
            return
        q_deg = tuple(math.degrees(v) for v in reading.measured_rad)
        self._fill(JOINT_FIELDS, q_deg)
        x, y, z, roll, pitch, yaw = self.model.fk(reading.measured_rad).to_xyz_rpy()
        self._fill(
            CART_FIELDS,
            (x * 1000, y * 1000, z * 1000, *(display_deg(a) for a in (roll, pitch, yaw))),
        )

    # -- go / stop --------------------------------------------------------------------------
    def _values(self, names: tuple[str, ...]) -> list[float]:
        return [parse_number(self.query_one(f"#move-{n}", Input).value, n) for n in names]

    def _go(self, form: str) -> None:
        self._last_form = form
        try:
            duration = parse_number(self.query_one("#move-duration", Input).value, "duration")
            if form == "joints":
                order = joint_order(self._values(JOINT_FIELDS), duration)
            else:
                order = cartesian_order(self._values(CART_FIELDS), duration)
        except (ValueError, BadLine) as exc:
            self.refuse(getattr(exc, "reason", None) or str(exc))
            return
        # neutral until the daemon reports: it may still reject the order
        self.show(
            "move-outcome", Text(f"{form} move sent ({duration:g} s), waiting for the daemon")
        )
        self.report(self.bridge.move(order), "move", on_error=self.refuse)

    def action_go_joints(self) -> None:
        self._go("joints")

    def action_go_cartesian(self) -> None:
        self._go("cartesian")

    def refuse(self, why: str) -> None:
        self.show("move-outcome", Text(f"refused: {why}", style="bold red"))
        self.bridge.note(f"console: move refused: {why}", logging.WARNING)

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        name = (event.input.id or "").removeprefix("move-")
        form = (
            "joints"
            if name in JOINT_FIELDS
            else "cartesian"
            if name in CART_FIELDS
            else self._last_form
        )
        self._go(form)
        self.focus()  # Enter submits and leaves the input: the next digit is a panel's

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        actions = {
            "move-go-joints": self.action_go_joints,
            "move-go-cartesian": self.action_go_cartesian,
            "move-ready": self.action_preset_ready,
            "move-current": self.action_preset_current,
        }
        action = actions.get(event.button.id or "")
        if action is not None:
            action()

    # -- redraw ----------------------------------------------------------------------------
    def update_view(self, snap: Snapshot) -> None:
        if snap.version == self.last_version:
            return
        self.last_version = snap.version
        if snap.move_refusal:
            self.show(
                "move-refusal", Text(f"moves are refused now: {snap.move_refusal}", style="red")
            )
        else:
            mode = "straight line" if snap.fields["ArtCart"] == 1 else "joint interpolation"
            self.show(
                "move-refusal",
                Text(f"moves accepted (Cartesian orders: {mode}, ArtCart)", style="green"),
            )
        report = snap.move
        if report is not None and report != self._report_shown:  # equal: no newer report
            self._report_shown = report
            move = report.detail
            order = move.order
            if order is not None and move.move_id is not None and order.move_type == MOVE_CARTESIAN:
                self._cartesian_ids.add(move.move_id)
            cartesian = move.move_id in self._cartesian_ids if move.move_id is not None else None
            self.show("move-outcome", describe_move(report, cartesian))
