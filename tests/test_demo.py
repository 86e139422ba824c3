"""The shipped demo (issue 18 point 11): its simulated hand stays well inside the arm's
workspace from the start pose, whatever phase of its motion the arm engages at.

The daemon runs on a :class:`SimulatedClock` and is fed the demo site's own motion
(:func:`rx90tui.demo.make_site_simulator`) at the demo's rate: the real pipeline, IK and
trajectory generator, 60 s of demo in a fraction of that.
"""

from __future__ import annotations

import numpy as np

from rx90tui.clock import SimulatedClock
from rx90tui.config import parse_config
from rx90tui.core.events import HoldChanged, SafetyActed, TeleopStatusChanged
from rx90tui.core.platforms import PLATFORM_KEYS
from rx90tui.daemon import Daemon
from rx90tui.demo import demo_config, make_site_simulator
from tests.conftest import stop_daemon


async def test_the_demo_runs_60_s_without_a_hold_engaged_at_any_phase() -> None:
    """Before: engaged half a cycle in (the site selected at any moment), the demo took the
    wrist to the reach limit (0.9001 m), then a singularity hold, every 8 s. Here the arm
    engages half a cycle in and is clutched and re-engaged at two other phases."""
    config = demo_config(
        parse_config({"platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}}, "params": {}})
    )
    motion = make_site_simulator(config).motion
    site = PLATFORM_KEYS[config.demo.site]
    clock = SimulatedClock()
    daemon = Daemon(config, clock=clock)
    await daemon.start()
    acted: list[object] = []
    # what the clutch itself says is fine; anything else (slowed, halted, holding) is not
    calm = {"engaged", "waiting", "suspended"}
    daemon.bus.subscribe(
        lambda e: (
            None
            if isinstance(e.payload, TeleopStatusChanged) and e.payload.status in calm
            else acted.append(e.payload)
        ),
        {HoldChanged, SafetyActed, TeleopStatusChanged},
    )
    try:
        daemon.state.set_params({"SiteM": site}, "test")
        period = 1.0 / config.demo.rate_hz
        start_t = motion.period_s / 2  # the phase that used to reach
        flange = []
        for i in range(round(60.0 / period)):
            t = i * period
            if round(t / period) in (round(20.0 / period), round(41.3 / period)):
                daemon.state.set_params({"Susp": 1}, "test")  # clutch...
            if round(t / period) in (round(20.5 / period), round(41.8 / period)):
                daemon.state.set_params({"Susp": 0}, "test")  # ...and engage at a new phase
            daemon.handle_sample(site, motion.at(start_t + t), "")
            await clock.advance(period)
            if i % 10 == 0:
                flange.append(
                    daemon.teleop.target_pose.position_m if daemon.teleop.target_pose else None
                )
        assert daemon.teleop.engaged and daemon.teleop.counters.engagements == 3
        assert acted == [], acted[:5]
        moved = np.array([p for p in flange if p is not None])
        assert np.ptp(moved[:, 1]) > 0.1  # the arm followed the hand sideways
    finally:
        await stop_daemon(daemon)


async def test_a_safety_event_is_logged_once(caplog) -> None:
    """Issue 18 point 11: each safety event was logged three times (by the pipeline, as a
    safety event, and as the hold it set). A jump of the hand is now one line."""
    import logging

    from rx90tui.protocols.p1_site import PoseSample

    config = parse_config(
        {"platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}}, "params": {"RobotRX90": 1}}
    )
    clock = SimulatedClock()
    daemon = Daemon(config, clock=clock)
    await daemon.start()
    try:
        daemon.state.set_params({"SiteM": 0}, "test")
        with caplog.at_level(logging.INFO):
            for i in range(50):
                x = 0.0 if i < 40 else 0.2  # the hand jumps 0.2 m at the 41st sample
                daemon.handle_sample(0, PoseSample(i * 0.01, x, 0, 0, 0, 0, 0), "")
                await clock.advance(0.01)
        jumped = [r.getMessage() for r in caplog.records if "200.0 mm" in r.getMessage()]
        said = [m for m in jumped if not m.startswith("cleared hold jump")]  # its end: news
        assert len(said) == 1 and said[0].startswith("safety jump: sample not followed"), jumped
    finally:
        await stop_daemon(daemon)


async def test_the_shutdown_hold_is_not_offered_to_be_cleared(caplog) -> None:
    """Issue 18 point 18: the shutdown hold's line said "clear it to resume", but that hold
    cannot be cleared."""
    import logging

    config = parse_config(
        {"platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}}, "params": {"SiteM": 0}}
    )
    clock = SimulatedClock()
    daemon = Daemon(config, clock=clock)
    await daemon.start()
    with caplog.at_level(logging.INFO):
        await stop_daemon(daemon)
    holding = [r.getMessage() for r in caplog.records if "teleoperation holding" in r.getMessage()]
    assert holding and all("the daemon is stopping" in m for m in holding), holding
    assert not any("clear it to resume" in m for m in holding)
