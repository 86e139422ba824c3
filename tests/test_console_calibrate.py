"""Registering a tracker from the console (issue 11): the Recording panel's ``k`` opens the
calibration modal on the recording's file, at 80×24, against a real daemon on its bridge
thread; the solve runs on a worker thread; writing goes through the command's writer."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from textual.widgets import Input, Static

from rx90tui.arm.model import Pose
from rx90tui.arm.rotations import rotation_angle_between, rpy_to_matrix
from rx90tui.config import load_config
from rx90tui.console.app import create_app
from rx90tui.console.calibrate import CalibrateModal
from rx90tui.teleop.mapping import calibration_pose
from tests import test_console
from tests.test_calibration import SPREAD_DEG, write_session
from tests.test_console import NARROW, free_port, make_config, text_of, until

# The console tests' fixtures, here under the same names (pytest finds them by name):
# daemons on their bridge threads, stopped after each test, and Pilot's idle wait shortened.
started = test_console.started
no_idle_wait = test_console.no_idle_wait


def config_file(path: Path) -> Path:
    """A configuration file on ephemeral loopback ports (what ``--config`` would name)."""
    lines = ["# the cell", "[params]", "SiteM = 0", ""]
    for name in ("ihm", "dreams", "opto", "fob", "souris"):
        lines += [f"[platforms.{name}]", f"port = {free_port()}", ""]
    lines += ["[igrip]", f"port = {free_port()}", ""]
    path.write_text("\n".join(lines))
    return path


def modal_of(app) -> CalibrateModal | None:
    return app.screen if isinstance(app.screen, CalibrateModal) else None


def modal_text(modal: CalibrateModal) -> str:
    return "\n".join(
        str(modal.query_one(f"#calibrate-{part}", Static).render())
        for part in ("title", "body", "footer")
    )


async def test_the_modal_shows_the_residuals_and_writes_the_table_with_a_backup(
    started, tmp_path: Path
) -> None:
    truth = Pose(np.array([1.2, -0.4, 0.3]), rpy_to_matrix(0.1, -0.2, 2.5))
    offset = Pose(np.array([0.02, -0.01, 0.08]), rpy_to_matrix(0.3, 0.0, -0.4))
    session = write_session(tmp_path / "cal.jsonl", truth, offset, SPREAD_DEG)
    cfg = config_file(tmp_path / "cell.toml")
    before = cfg.read_text()
    bridge = await started(load_config(cfg))
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("7")
        # no recording in this console yet: the file field names an earlier session
        app.query_one("#record-path", Input).value = str(session)
        await until(lambda: app.focused is app.panel("recording"), what="recording focused")
        await pilot.press("k")
        modal = await until(lambda: modal_of(app), what="the calibration modal")
        await until(lambda: modal.result is not None, timeout=30, what="the solve")
        text = modal_text(modal)
        assert f"{len(SPREAD_DEG)} still instants with opto samples used" in text, text
        assert "method: hand-eye" in text and text.count(" mm  ") == len(SPREAD_DEG), text
        assert "overall:" in text and "[teleop.calibration.opto]" in text, text
        assert f"w: write to {cfg}" in text and "restarted" in text, text
        assert not (tmp_path / "cell.toml.bak").exists()  # nothing written before asked
        await pilot.press("w")
        await until(lambda: modal.written is not None, timeout=30, what="the write")
        assert "previous file" in modal_text(modal) and "restarted" in modal_text(modal)
        await pilot.press("escape")
        await until(lambda: modal_of(app) is None, what="the modal closed")
    assert (tmp_path / "cell.toml.bak").read_text() == before
    got = calibration_pose(load_config(cfg).teleop.calibration["opto"])
    assert rotation_angle_between(got.rotation, truth.rotation) < 0.005
    assert np.linalg.norm(got.position_m - truth.position_m) < 0.01
    assert cfg.read_text().startswith(before)  # the rest of the file as it was
    assert any("written into" in line.message for line in bridge.log_since(0))


async def test_a_degenerate_session_shows_the_reason_and_offers_no_write(
    started, tmp_path: Path
) -> None:
    truth = Pose(np.array([1.0, 0.0, 0.0]), np.eye(3))
    flat = [[a, -60, 135, 0, 60, 0] for a in (-40, -20, 0, 20, 40)]
    session = write_session(tmp_path / "flat.jsonl", truth, Pose(np.zeros(3), np.eye(3)), flat)
    cfg = config_file(tmp_path / "cell.toml")
    before = cfg.read_text()
    bridge = await started(load_config(cfg))
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("7")
        app.query_one("#record-path", Input).value = str(session)
        await until(lambda: app.focused is app.panel("recording"), what="recording focused")
        await pilot.press("k")
        modal = await until(lambda: modal_of(app), what="the calibration modal")
        await until(lambda: modal.result is not None, timeout=30, what="the solve")
        text = modal_text(modal)
        assert "REFUSED: degenerate set of 5 positions" in text and "coplanar" in text, text
        assert "w: write" not in text and "nothing to write" in text, text
        binding = modal.active_bindings.get("w")
        assert binding is None or not binding[2]  # no write key shown, none enabled
        await pilot.press("w")
        await pilot.pause()
        assert modal.written is None and not modal.busy
        # the refusal is in the log, with its file
        assert any(
            "coplanar" in line.message and str(session) in line.message
            for line in bridge.log_since(0)
        )
    assert cfg.read_text() == before and not (tmp_path / "cell.toml.bak").exists()


async def test_an_active_recording_is_stopped_first_and_its_closed_file_is_read(
    started, tmp_path: Path
) -> None:
    """The daemon's own recording (no tracker connected: no still instants with samples);
    the console runs on the built-in defaults, so no write could be offered anyway."""
    bridge = await started(make_config())
    app = create_app(bridge, handle_signals=False)
    path = tmp_path / "live.jsonl"
    async with app.run_test(size=NARROW) as pilot:
        await pilot.press("7")
        app.query_one("#record-path", Input).value = str(path)
        await pilot.press("r")
        await until(lambda: "● REC" in text_of(app, "#status-line"), what="recording")
        await until(lambda: app.focused is app.panel("recording"), what="recording focused")
        await pilot.press("k")
        modal = await until(lambda: modal_of(app), what="the calibration modal")
        assert not bridge.recorder.status().active  # stopped before the modal opened
        await until(lambda: modal.result is not None, timeout=30, what="the solve")
        assert modal.session == str(path) and modal.result.refusal_kind == "too-few"
        assert "0 still instants with opto samples" in modal_text(modal)
        assert "nothing to write" in modal_text(modal)
