"""Teleoperation near the scene, through the real program (issue 20): ``site-sim opto`` drives
the simulated arm towards a box; the arm slows, holds at the stop distance with a
``collision`` hold naming the bodies, and backs out when the hand moves away — no clearing,
and no recorded setpoint closer than the stop distance."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from rx90tui.arm.collision import CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.config import load_config
from rx90tui.core.events import HoldChanged, JointsSampled, TeleopStatusChanged
from rx90tui.core.holds import COLLISION
from rx90tui.record.format import read_session
from tests.conftest import free_port
from tests.procs import Program, ports_config

#: How far (m) the box starts from the arm: inside the slowdown distance (0.10 m), beyond the
#: stop distance (0.02 m). site-sim's hand goes 0.08 m to +y, so the arm would go through.
START_GAP_M = 0.045


def _scene_toml(y_centre_m: float) -> str:
    return (
        "[params]\nSiteM = 0\nRobotRX90 = 1\n"
        "[[scene.box]]\nname = 'table'\nsize_m = [1.6, 1.6, 0.05]\ncenter_m = [0, 0, -0.375]\n"
        "[[scene.box]]\nname = 'rack'\nsize_m = [0.2, 0.1, 0.8]\n"
        f"center_m = [0.72, {y_centre_m:.6f}, 0.45]\n"
    )


def _rack_gap(cfg_path: Path) -> float:
    config = load_config(cfg_path)
    collision = CollisionModel(ArmModel(config.arm), config.scene)
    q = config.arm.start_pose_rad
    return min(d for a, b, d in collision.distances(q) if "rack" in (a.name, b.name))


def _events(record: Path) -> list:
    return read_session(record).events if record.exists() else []


def test_teleoperation_slows_holds_at_the_stop_distance_and_backs_out(tmp_path: Path) -> None:
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = tmp_path / "cell.toml"
    # Place the rack START_GAP_M to the +y side of the arm at its start pose (the gap is
    # linear in the rack's y while the same face is nearest).
    ports_config(cfg, ports, _scene_toml(0.5))
    y_centre = 0.5 - (_rack_gap(cfg) - START_GAP_M)
    ports_config(cfg, ports, _scene_toml(y_centre))
    assert abs(_rack_gap(cfg) - START_GAP_M) < 1e-6
    config = load_config(cfg)
    collision = CollisionModel(ArmModel(config.arm), config.scene)

    record = tmp_path / "s.jsonl"
    site = Program("site-sim", "opto", "--port", str(ports["opto"]))
    daemon = Program("daemon", "--config", str(cfg), "--record", str(record))
    try:
        site.wait_line("simulated master site")
        daemon.wait_line("teleoperation engaged")
        daemon.wait_line("teleoperation collision: holding at the stop distance", timeout=30)

        def backed_out() -> bool:
            joints = [e.payload for e in _events(record) if isinstance(e.payload, JointsSampled)]
            cleared = any(
                isinstance(e.payload, HoldChanged)
                and e.payload.name == COLLISION
                and not e.payload.active
                for e in _events(record)
            )
            return (
                bool(joints)
                and cleared
                and (collision.proximity(np.array(joints[-1].commanded_rad)).distance_m > 0.06)
            )

        deadline = time.monotonic() + 30
        while not backed_out():
            assert time.monotonic() < deadline, "the arm never backed out"
            time.sleep(0.1)
    finally:
        daemon.stop()
        site.stop()
    assert "Traceback" not in daemon.text

    events = _events(record)
    holds = [e.payload for e in events if isinstance(e.payload, HoldChanged)]
    set_on = [h for h in holds if h.name == COLLISION and h.active]
    assert set_on, "no collision hold was recorded"
    assert "rack" in set_on[0].reason and "mm" in set_on[0].reason
    statuses = [e.payload for e in events if isinstance(e.payload, TeleopStatusChanged)]
    assert any(s.status == "slowed" and "near an obstacle" in s.detail for s in statuses)
    # never closer than the stop distance, at every recorded setpoint
    distances = [
        collision.proximity(np.array(e.payload.commanded_rad)).distance_m
        for e in events
        if isinstance(e.payload, JointsSampled)
    ]
    assert min(distances) >= config.scene.proximity_stop_m
    # it came close (held within a few mm of the stop distance), then went away
    assert min(distances) < config.scene.proximity_stop_m + 0.005
    assert distances[-1] > 0.06
