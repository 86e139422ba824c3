"""Reloading the scene with the configuration (issue 20): SIGHUP to the headless daemon and
the Arm panel's action read the ``--config`` file's ``[scene]`` again; an invalid file or a
running move order keeps the scene in force and says why; the console shows the scene's
state (its source, shapes and bodies, the last reload's outcome)."""

from __future__ import annotations

import signal
from pathlib import Path

import numpy as np

from rx90tui.config import load_config
from rx90tui.console.app import create_app
from rx90tui.console.panels.arm import ArmPicture
from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder
from tests import test_console
from tests.conftest import free_port
from tests.procs import Program, ports_config
from tests.test_console import NARROW, until

started = test_console.started
no_idle_wait = test_console.no_idle_wait

FIXTURE = '[[scene.box]]\nname = "fixture"\nsize_m = [0.2, 0.2, 0.2]\ncenter_m = [0.6, 0.5, 0.0]\n'
POST = '[[scene.cylinder]]\nname = "post"\nradius_m = 0.05\nlength_m = 0.6\ncenter_m = [-0.5, -0.5, 0.0]\n'
#: a box with a negative size: the parser names scene.box[0].size_m
BAD_SIZE = (
    '[[scene.box]]\nname = "fixture"\nsize_m = [0.2, -0.2, 0.2]\ncenter_m = [0.6, 0.5, 0.0]\n'
)
#: a box round the shoulder: it overlaps the arm at READY
AT_THE_SHOULDER = '[[scene.box]]\nname = "crate"\nsize_m = [0.3, 0.3, 0.3]\ncenter_m = [0, 0, 0]\n'


def test_sighup_reloads_the_scene_and_keeps_it_when_the_file_is_bad(tmp_path: Path) -> None:
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = tmp_path / "cell.toml"
    ports_config(cfg, ports)
    daemon = Program("daemon", "--config", str(cfg))
    try:
        daemon.wait_line("daemon running")
        ports_config(cfg, ports, FIXTURE + POST)
        daemon.signal(signal.SIGHUP)
        line = daemon.wait_line("scene reload")
        assert "scene reloaded: scene 2 shapes (fixture, post)" in line, line
        assert "was 1 shapes" in line and "signal SIGHUP" in line
        ports_config(cfg, ports, BAD_SIZE)
        daemon.signal(signal.SIGHUP)
        line = daemon.wait_line("scene reload")
        assert "refused (the scene in force stays)" in line
        assert "scene.box[0].size_m" in line and str(cfg) in line, line
        ports_config(cfg, ports, AT_THE_SHOULDER)
        daemon.signal(signal.SIGHUP)
        line = daemon.wait_line("scene reload")
        assert "refused" in line and "scene.box[0]" in line and "READY" in line, line
        cfg.write_text(cfg.read_text() + "[scene\n")
        daemon.signal(signal.SIGHUP)
        line = daemon.wait_line("scene reload")
        assert "refused" in line and "not valid TOML" in line, line
        # still running, on the scene it last loaded: a reload of that file is "unchanged"
        ports_config(cfg, ports, FIXTURE + POST)
        daemon.signal(signal.SIGHUP)
        assert "unchanged" in daemon.wait_line("scene reload")
    finally:
        daemon.stop()
        daemon.wait()
    assert "Traceback" not in daemon.text


def _console_config(tmp_path: Path, scene: str):
    ports = {name: free_port() for name in ("ihm", "dreams", "opto", "fob", "souris")}
    cfg = tmp_path / "cell.toml"
    ports_config(cfg, ports, f"[igrip]\nport = {free_port()}\n" + scene)
    return cfg, ports


def _scene_line(picture: ArmPicture) -> str:
    """The legend's last line, the scene's (with the rows it wraps onto)."""
    text = picture.text
    at = text.rfind("\nscene ")
    return "" if at < 0 else " ".join(text[at + 1 :].split())


async def test_the_arm_panel_reloads_the_scene_and_shows_what_is_in_force(
    started, tmp_path: Path
) -> None:
    cfg, ports = _console_config(tmp_path, FIXTURE)
    bridge = await started(load_config(cfg))
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("8")
        picture = app.query_one("#arm-picture", ArmPicture)
        await until(lambda: _scene_line(picture), what="the scene line")
        line = _scene_line(picture)
        assert "scene 1 shape (fixture) from cell.toml" in line
        bodies = len(bridge.daemon.collision.bodies)
        assert f"{bodies} bodies" in line and "loaded at start" in line

        cfg.write_text(cfg.read_text() + POST)
        await pilot.press("l")
        await until(lambda: "reloaded (by console)" in _scene_line(picture), what="reloaded")
        assert "scene 2 shapes (fixture, post)" in _scene_line(picture)
        assert [s.name for s in bridge.daemon.collision.scene.shapes] == ["fixture", "post"]
        # the picture measures against the new scene: the nearest pair is the daemon's
        q = bridge.daemon.motion.measured.q
        expected = bridge.daemon.collision.proximity(q)
        nearest = next(row for row in picture.text.splitlines() if "nearest" in row)
        assert f"{expected.distance_m * 1000:.0f} mm" in nearest

        ports_config(cfg, ports, f"[igrip]\nport = {free_port()}\n" + BAD_SIZE)
        await pilot.press("l")
        await until(lambda: "reload refused" in _scene_line(picture), what="refused")
        line = _scene_line(picture)
        assert "scene.box[0].size_m" in line and "scene 2 shapes (fixture, post)" in line
        assert [s.name for s in bridge.daemon.collision.scene.shapes] == ["fixture", "post"]


async def test_no_reload_while_a_move_order_runs(started, tmp_path: Path) -> None:
    cfg, _ = _console_config(tmp_path, FIXTURE)
    bridge = await started(load_config(cfg))
    daemon = bridge.daemon
    await until(lambda: bridge.set_param("SiteM", 3).result(5) is not None, what="SiteM 3")
    start = daemon.motion.commanded.q
    bridge.move(MoveOrder(MOVE_JOINTS, tuple((start + np.radians(20.0)).tolist()), 3.0)).result(5)
    await until(lambda: daemon.motion.mode.value == "move", what="the move running")
    cfg.write_text(cfg.read_text() + POST)
    status = bridge.reload_scene().result(5)
    assert status.last == "refused" and "a move order is running" in status.reason
    assert [s.name for s in daemon.collision.scene.shapes] == ["fixture"]
    await until(lambda: daemon.motion.mode.value == "hold", timeout=10, what="the move ended")
    status = bridge.reload_scene().result(5)
    assert status.last == "loaded" and status.generation == 2
    assert [s.name for s in daemon.collision.scene.shapes] == ["fixture", "post"]
    assert daemon.motion.collision is daemon.collision
    assert daemon.teleop._rules.collision is daemon.collision
