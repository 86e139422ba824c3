"""The cell's scene in the console (issue 20): the Arm panel and the overview draw the scene's
shapes and the nearest pair of bodies, and name that pair with its distance and the rule in
force (clear, slowed, held)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from rx90tui.arm.model import ArmModel
from rx90tui.config import parse_config
from rx90tui.console.app import create_app
from rx90tui.console.armview import DotCanvas, Layer, Scene, arm_points, draw_views, shape_edges
from rx90tui.console.panels.arm import ArmPicture
from tests import test_console
from tests.conftest import free_port
from tests.test_console import NARROW, WIDE, until

started = test_console.started
no_idle_wait = test_console.no_idle_wait

#: In front of the start pose's flange (0.72, 0, 0.45), 0.1 m below it.
BLOCK = {"name": "block", "size_m": [0.2, 0.2, 0.1], "center_m": [0.72, 0.0, 0.25]}


def scene_config():
    """The console tests' configuration (ephemeral ports) with a block in the scene."""
    ports = {name: {"port": free_port()} for name in ("ihm", "dreams", "opto", "fob", "souris")}
    return parse_config(
        {"platforms": ports, "igrip": {"port": free_port()}, "scene": {"box": [BLOCK]}}
    )


def _layers(canvas: DotCanvas) -> set[int]:
    return set(canvas._layer)


def test_a_box_is_twelve_edges_and_a_cylinder_two_rings_and_four_sides() -> None:
    box = shape_edges("box", (0.2, 0.4, 0.6), pin.SE3(np.eye(3), np.array([1.0, 0.0, 0.0])))
    assert len(box) == 12
    lengths = sorted(round(float(np.linalg.norm(np.subtract(a, b))), 6) for a, b in box)
    assert lengths == [0.2] * 4 + [0.4] * 4 + [0.6] * 4
    cylinder = shape_edges("cylinder", (0.1, 0.5), pin.SE3.Identity(), segments=16)
    assert len(cylinder) == 2 * 16 + 4
    assert all(abs(np.hypot(a[0], a[1]) - 0.1) < 1e-9 for a, _ in cylinder)


def test_the_views_draw_the_obstacles_and_the_nearest_pair() -> None:
    config = parse_config({})
    model = ArmModel(config.arm)
    fig = arm_points(model, config.arm.start_pose_rad, -0.35)
    edges = tuple(
        shape_edges("box", BLOCK["size_m"], pin.SE3(np.eye(3), np.array(BLOCK["center_m"])))
    )
    base = dict(measured=fig, commanded=None, links=(Layer.ARM,) * 5,
                box_min=(-0.95, -0.95, -0.3), box_max=(0.95, 0.95, 0.95), floor_z=-0.35)  # fmt: skip
    side, top = draw_views(Scene(**base), 60, 20)
    assert Layer.OBSTACLE not in _layers(side) | _layers(top)
    nearest = ((0.72, 0.0, 0.40), (0.72, 0.0, 0.30))
    side, top = draw_views(Scene(**base, obstacles=(edges,), nearest=nearest), 60, 20)
    assert Layer.OBSTACLE in _layers(side) and Layer.OBSTACLE in _layers(top)
    assert Layer.NEAREST in _layers(side)  # a vertical line: in the side view


async def test_the_arm_panel_names_the_nearest_pair_and_its_distance(started) -> None:
    bridge = await started(scene_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("8")
        picture = app.query_one("#arm-picture", ArmPicture)
        await until(lambda: "nearest" in picture.text, what="the nearest pair shown")
        line = next(row for row in picture.text.splitlines() if "nearest" in row)
        assert "block" in line and " mm (" in line
        collision = bridge.daemon.collision
        expected = collision.proximity(bridge.daemon.motion.measured.q)
        assert f"{expected.distance_m * 1000:.0f} mm" in line


async def test_the_overview_shows_the_minimum_distance(started) -> None:
    bridge = await started(scene_config())
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=WIDE):
        picture = app.query_one("#overview-arm", ArmPicture)
        await until(lambda: "nearest" in picture.text and "block" in picture.text, what="shown")
