"""The arm, drawn (issue 13): the Arm panel and its picture, against a real daemon.

The daemon runs on its bridge thread as in production (``tests/test_console.py`` shows how);
in demo mode the simulated Optotrak streams on loopback and the arm follows it.
"""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from rx90tui.arm.model import ArmModel
from rx90tui.config import parse_config
from rx90tui.console.app import create_app
from rx90tui.console.armview import (
    DotCanvas,
    Layer,
    Scene,
    arm_points,
    draw_views,
    link_layers,
)
from rx90tui.console.panels.arm import ArmPicture
from rx90tui.console.panels.telemetry import JointTable
from rx90tui.core.holds import OPERATOR_STOP
from rx90tui.protocols.p3_ihm import MoveOrder
from tests import test_console
from tests.test_attach import counting_refreshes
from tests.test_console import NARROW, WIDE, make_config, until

# The console tests' fixtures, here under the same names (pytest finds them by name).
started = test_console.started
no_idle_wait = test_console.no_idle_wait


def braille_cells(text: str) -> int:
    return sum(1 for ch in text if 0x2801 <= ord(ch) <= 0x28FF)


# -- the geometry ------------------------------------------------------------------------------
def test_the_figure_is_the_models_forward_kinematics() -> None:
    """The stick figure's tool point is the model's FK, the shoulder at World's origin, the
    links as long as the model's (0.45 m upper arm and forearm), at any joints."""
    config = parse_config({})
    model = ArmModel(config.arm)
    for q in ([0, 0, 0, 0, 0, 0], [0.3, -0.7, 1.9, 0.4, -0.5, 1.0], [-2.0, 0.2, 0.1, 0, 1.5, 0]):
        fig = arm_points(model, q, -0.35)
        base, shoulder, elbow, wrist, _flange, tool = (np.array(p) for p in fig.points)
        assert np.allclose(tool, model.fk(q).position_m)
        assert np.allclose(shoulder, 0.0) and base[2] == -0.35
        assert math.isclose(np.linalg.norm(elbow - shoulder), model.upper_arm_m, abs_tol=1e-9)
        assert math.isclose(np.linalg.norm(wrist - elbow), model.forearm_m, abs_tol=1e-9)
        # the side view's plane turns with J1
        assert math.isclose(math.atan2(fig.forward[1], fig.forward[0]), q[0], abs_tol=1e-9)


def test_links_are_coloured_as_their_joint_nears_an_end_of_its_range() -> None:
    lo = (-160.0, -227.5, -52.5, -270.0, -105.0, -270.0)
    hi = (160.0, 47.5, 232.5, 270.0, 120.0, 270.0)
    q = [0.0, 0.0, math.radians(229.0), 0.0, math.radians(110.0), 0.0]
    layers, near = link_layers(q, lo, hi)
    assert layers == [Layer.ARM, Layer.ARM, Layer.ARM_ALERT, Layer.ARM_WARN, Layer.ARM]
    assert [j for j, _ in near] == [3, 5]
    assert math.isclose(dict(near)[3], 3.5)


def test_the_views_put_each_point_where_it_is() -> None:
    """The live hand's marker lands on the cells of its position, in both views; a point
    behind the arm is drawn left of the base in the side view."""
    model = ArmModel(parse_config({}).arm)
    fig = arm_points(model, [0.0] * 6, -0.35)
    scene = Scene(
        measured=fig,
        commanded=None,
        links=(Layer.ARM,) * 5,
        box_min=(-0.95, -0.95, -0.3),
        box_max=(0.95, 0.95, 0.95),
        floor_z=-0.35,
        live=(-0.5, 0.5, 0.5),
    )
    side, top = draw_views(scene, 40, 16)
    styles = {int(layer): layer.name for layer in Layer}

    def cells_of(canvas: DotCanvas, name: str) -> list[tuple[int, int]]:
        out = []
        for row in range(canvas.rows):
            col = 0
            for seg in canvas.row_segments(row, styles):  # type: ignore[arg-type]
                if seg.style == name:
                    out += [(col + i, row) for i in range(len(seg.text))]
                col += len(seg.text)
        return out

    side_live, top_live = cells_of(side, "LIVE"), cells_of(top, "LIVE")
    assert side_live and top_live
    # side: behind the arm (h = -0.5 m, left of the centre column), above the shoulder
    assert max(c for c, _ in side_live) < side.cols // 2
    shoulder_row = min(r for _, r in cells_of(side, "ARM"))
    assert max(r for _, r in side_live) <= shoulder_row + 2
    # top: x -0.5 (left), y +0.5 (up)
    assert max(c for c, _ in top_live) < top.cols // 2
    assert max(r for _, r in top_live) < top.rows // 2


# -- the panel, through the real console ---------------------------------------------------------
@pytest.mark.parametrize("size", [NARROW, WIDE], ids=["80x24", "120x40"])
async def test_the_arm_panel_draws_the_arm_the_hand_and_the_holds(started, size) -> None:
    """Demo site streaming with ``Retard`` 0.5 s: the panel draws the arm in braille, marks
    the live and the delayed hand with the delay in numbers; a STOP turns it into a hold."""
    bridge = await started(make_config({"Retard": 0.5}), demo=True)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=size) as pilot:
        await pilot.press("8")
        picture = app.query_one("#arm-picture", ArmPicture)
        await until(lambda: braille_cells(picture.text) > 40, what="the arm drawn")
        await until(lambda: "Retard 0.50 s" in picture.text, timeout=10, what="the delay shown")
        assert "live hand" in picture.text and "delayed hand" in picture.text
        assert picture.region.right <= size[0] and picture.region.bottom <= size[1]
        assert len(picture.text.splitlines()) <= picture.size.height
        await pilot.press("f9")
        await until(lambda: bridge.daemon.state.holds.get(OPERATOR_STOP), what="stop latched")
        await until(lambda: "HOLD operator_stop" in picture.text, what="the hold drawn")


async def test_the_picture_follows_a_move_order(started) -> None:
    """A joint move (J1 to 90°): the top view turns; the picture is redrawn from the joints."""
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    refreshes = counting_refreshes(app)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("8")
        picture = app.query_one("#arm-picture", ArmPicture)
        await until(lambda: braille_cells(picture.text) > 20, what="the arm drawn")
        before = picture.text
        q = list(bridge.latest_joints().measured_rad)
        q[0] = math.radians(90.0)
        await asyncio.to_thread(lambda: bridge.move(MoveOrder(0, tuple(q), 0.5)).result(5))
        await until(
            lambda: abs(math.degrees(bridge.latest_joints().measured_rad[0]) - 90.0) < 0.01,
            what="J1 at 90°",
        )
        await until(lambda: picture.text != before, what="redrawn")
        # the move over (not only within 0.01° of its end: the nearest-pair line to the scene
        # still moves with the last hundredths), a picture drawn from the last reading is
        # drawn the same again
        await until(lambda: bridge.daemon.motion.mode.value == "hold", what="the move ended")

        def readings_after(t: float) -> bool:  # the console refreshes at 10 Hz from these
            return bridge.latest_joints().t > t + 0.25

        async def redrawn_after_readings(t: float) -> None:
            await until(lambda: readings_after(t), what="readings")
            seen = refreshes()  # (two: the second one began after those readings)
            await until(lambda: refreshes() >= seen + 2, what="a redraw from them")

        await redrawn_after_readings(bridge.latest_joints().t)
        settled, now = picture.text, bridge.latest_joints().t
        await redrawn_after_readings(now)
        assert picture.text == settled


# -- the overview ----------------------------------------------------------------------------------
async def test_a_big_terminal_shows_the_overview_beside_the_panels(started) -> None:
    """120×40: the status line, the Parameters panel (toggling in place), the arm, the joint
    bars and the last log lines (wrapped, whole) are on the first screen at once."""
    bridge = await started(make_config({"Retard": 0.5, "IHM_Telem": 0}), demo=True)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=WIDE) as pilot:
        overview = app.query_one("#overview")
        await until(lambda: overview.display and overview.region.width >= 38, what="overview")
        params = app.panel("parameters")
        assert app.active_panel_id == "parameters" and params.region.width >= 80
        assert overview.region.x >= params.region.right  # side by side
        assert overview.region.right <= WIDE[0] and overview.region.bottom <= WIDE[1]
        picture = app.query_one("#overview-arm", ArmPicture)
        await until(lambda: braille_cells(picture.text) > 20, what="the arm in the overview")
        await until(lambda: "Retard 0.50 s" in picture.text, timeout=10, what="the delay")
        joints = app.query_one("#overview-joints", JointTable)
        await until(lambda: "J6" in joints.text, what="joint bars")
        # a parameter toggles in place; the overview's log shows the change, whole
        await pilot.press("t")
        await until(lambda: bridge.daemon.state["IHM_Telem"] == 1, what="IHM_Telem on")
        log = app.query_one("#overview-log")
        await until(lambda: "IHM_Telem" in str(log.render()), what="the change in the log")
        # a rejected line's reason reads whole (wrapped, not cut)
        reader, writer = await asyncio.open_connection("127.0.0.1", bridge.daemon.ihm_listener.port)
        writer.write(b"10 1 2 3 this-is-not-a-parameter-line-and-says-why\n")
        await until(lambda: "rejected" in str(log.render()).lower(), what="the rejection shown")
        rendered = str(log.render())
        line = next(m for m in (x.message for x in bridge.log_since(0)) if "rejected" in m.lower())
        assert line.split()[-1] in rendered.replace("\n", "")
        writer.close()
        reader.feed_eof()


async def test_an_80x24_terminal_keeps_the_tabbed_panels(started) -> None:
    """80×24: no overview, every tab label (the eighth, Arm, included) fits on the tab bar."""
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.pause()
        assert not app.query_one("#overview").display
        assert app.panel("parameters").region.width == NARROW[0]
        from textual.widgets import Tab

        tabs = list(app.query(Tab))
        assert len(tabs) == 8 and all(t.region.right <= NARROW[0] for t in tabs)
        assert all(t.region.width > len(str(t.label)) for t in tabs)


async def test_the_overview_follows_the_terminal_size_both_ways(started) -> None:
    """Issue 18 point 13: the overview was chosen at start-up only (80×24 → 120×40 kept the
    tabs). It follows the size: shown once the terminal is big enough, hidden again at 80×24,
    and drawn (the arm picture) when it comes back."""
    bridge = await started(make_config(), demo=True)
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        overview = app.query_one("#overview")
        params = app.panel("parameters")
        await until(lambda: params.region.width == NARROW[0], what="the tabs at 80×24")
        assert not overview.display
        await pilot.resize_terminal(*WIDE)
        await until(lambda: overview.display and overview.region.width >= 38, what="overview")
        assert overview.region.x >= params.region.right
        picture = app.query_one("#overview-arm", ArmPicture)
        await until(lambda: braille_cells(picture.text) > 20, what="the arm in the overview")
        # its legend reads whole in its 40 columns (issue 18: "the arm follows the live")
        follows = "Retard 0 s: the arm follows the live hand"
        await until(lambda: follows in " ".join(picture.text.split()), what=follows)
        assert all(len(line) <= picture.size.width for line in picture.text.splitlines())
        await pilot.resize_terminal(*NARROW)
        await until(lambda: not overview.display, what="the overview hidden again")
        await until(lambda: params.region.width == NARROW[0], what="the panels' full width")
