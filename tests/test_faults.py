"""A bug in the pipeline is a fault like any other: the arm holds, the daemon keeps running."""

from __future__ import annotations

import math

import numpy as np

from rx90tui.clock import SimulatedClock
from rx90tui.daemon import Daemon
from rx90tui.protocols.p1_site import PoseSample
from tests.conftest import make_config, stop_daemon


async def test_a_pipeline_error_holds_the_arm_and_teleoperation_recovers() -> None:
    clock = SimulatedClock()
    d = Daemon(make_config(params={"SiteM": 0, "RobotRX90": 1}), clock=clock)
    await d.start()
    try:
        await clock.advance(0.05)
        t = 0.0

        async def stream(seconds: float) -> None:
            nonlocal t
            for _ in range(round(seconds * 100)):
                t += 0.01
                d.handle_sample(0, PoseSample(t, -0.05 * math.sin(t), 0.0, 0.0, 0.0, 0.0, 0.0), "")
                await clock.advance(0.01)

        await stream(0.5)
        assert d.teleop.engaged and np.max(np.abs(d.motion.commanded.v)) > 1e-3  # following

        real_follow = d.teleop._take

        def broken(*args, **kwargs):
            raise RuntimeError("injected bug")

        d.teleop._take = broken
        await stream(0.3)
        assert d.teleop.errors > 0
        assert await clock.run_until(lambda: np.max(np.abs(d.motion.commanded.v)) < 1e-9, 2.0)
        held = d.motion.commanded.q.copy()
        await stream(0.2)
        np.testing.assert_allclose(d.motion.commanded.q, held, atol=1e-12)  # still held

        real_tick = d.teleop.tick
        d.teleop.tick = lambda now: (_ for _ in ()).throw(RuntimeError("tick bug"))
        await clock.advance(0.1)
        assert not d._tasks[1].done()  # the teleoperation loop is still alive
        d.teleop.tick = real_tick

        d.teleop._take = real_follow
        t_hand = t
        await stream(0.5)  # good samples again: it re-engages and follows the hand from here
        assert d.teleop.engaged and t > t_hand
        assert not np.allclose(d.motion.commanded.q, held, atol=1e-6)
        assert np.all(np.abs(d.motion.commanded.v) <= d.config.arm.vmax_rad_s * (1 + 1e-9))
    finally:
        await stop_daemon(d)
