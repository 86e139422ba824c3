"""The motion controller's cycle on a thread of its own (issue 21): on the real clock the 4 ms
cycles run on ``rx90tui-control``, not on the event loop, while every subscriber is still
called on the loop's thread; orders and cycles never interleave; a streamer's decision made on
a state a cycle has since replaced is made again, never applied; stopping joins the thread."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import threading

import numpy as np
import pytest

from rx90tui.arm.model import ArmModel
from rx90tui.arm.motion import Mode, MotionController, MoveEnd
from rx90tui.arm.settings import ArmSettings
from rx90tui.clock import MonotonicClock, SimulatedClock
from rx90tui.config import parse_config
from rx90tui.errors import ConfigError
from rx90tui.robots.sim import SimulatedArm
from tests.test_teleop_pipeline import Rig, ramp, still

SETTINGS = ArmSettings()
MODEL = ArmModel(SETTINGS)
MARGIN = 0.1


async def _until(predicate, timeout: float = 10.0) -> None:
    """Wait (on the real clock) until ``predicate()``; fails after ``timeout`` seconds."""
    async with asyncio.timeout(timeout):
        while not predicate():
            await asyncio.sleep(0.005)


@contextlib.asynccontextmanager
async def on_the_real_clock():
    clock = MonotonicClock()
    arm = SimulatedArm(SETTINGS, clock)
    await arm.connect()
    ctrl = MotionController(SETTINGS, MODEL, arm, clock)
    task = asyncio.ensure_future(ctrl.run())
    try:
        yield ctrl
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)


async def test_cycles_run_on_the_control_thread_and_subscribers_on_the_loop() -> None:
    loop_thread = threading.get_ident()
    callers: set[int] = set()
    async with on_the_real_clock() as ctrl:
        ctrl.subscribe(lambda c, m: callers.add(threading.get_ident()))
        await _until(lambda: ctrl.thread is not None and ctrl.cycles >= 25)
        thread = ctrl.thread
        assert thread is not None and thread.name == "rx90tui-control" and thread.is_alive()
        assert thread.ident != loop_thread
        # the next cycle is due within a period (or is due, or running): never later
        assert ctrl.cycle_due_within(ctrl.period_s + 1e-9)
        await _until(lambda: bool(callers))
    assert callers == {loop_thread}
    # stopping joined the thread; no cycle is due any more
    assert not thread.is_alive() and ctrl.thread is None
    assert ctrl.next_cycle_at == float("inf") and not ctrl.cycle_due_within(1e9)


async def test_a_move_order_on_the_control_thread_ends_on_the_loop_within_the_limits() -> None:
    loop_thread = threading.get_ident()
    ends: list[tuple[MoveEnd, int]] = []
    speeds: list[float] = []
    async with on_the_real_clock() as ctrl:
        ctrl.subscribe_moves(lambda o, how: ends.append((how, threading.get_ident())))
        ctrl.subscribe(lambda c, m: speeds.append(float(np.max(np.abs(c.v) / ctrl.limits.vmax))))
        target = ctrl.commanded.q + np.radians([5.0, -3.0, 4.0, 6.0, -5.0, 8.0])
        ctrl.start_move(target, duration_s=0.3, cartesian=False)
        await _until(lambda: bool(ends))
        assert ends == [(MoveEnd.FINISHED, loop_thread)]
        assert ctrl.mode is Mode.HOLD
        np.testing.assert_allclose(ctrl.commanded.q, target, atol=1e-9)
        assert max(speeds) <= 1.0 + 1e-9


async def test_stopping_while_streaming_leaves_the_arm_holding() -> None:
    async with on_the_real_clock() as ctrl:
        ctrl.stream_target(ctrl.commanded.q + 0.2, margin_rad=MARGIN)
        await _until(lambda: np.any(ctrl.commanded.v != 0.0))
        assert ctrl.mode is Mode.STREAM
    assert ctrl.mode is Mode.HOLD
    assert not np.any(ctrl.commanded.v)


async def test_a_failing_cycle_on_the_thread_holds_and_the_cycles_go_on() -> None:
    async with on_the_real_clock() as ctrl:
        real = ctrl._next_setpoint
        failed = threading.Event()

        def fails_once(periods: int):
            if not failed.is_set():
                failed.set()
                raise RuntimeError("a bug in a cycle")
            return real(periods)

        ctrl._next_setpoint = fails_once  # type: ignore[method-assign]
        await _until(failed.is_set)
        after = ctrl.cycles
        await _until(lambda: ctrl.cycles >= after + 10)
        assert ctrl.safety_violations == 1
        assert "a bug in a cycle" in (ctrl.last_safety_violation or "")
        assert ctrl.thread is not None and ctrl.thread.is_alive()


async def test_a_stream_target_decided_before_a_cycle_is_refused_and_changes_nothing() -> None:
    clock = SimulatedClock()
    arm = SimulatedArm(SETTINGS, clock)
    await arm.connect()
    ctrl = MotionController(SETTINGS, MODEL, arm, clock)
    basis = ctrl.cycles
    ctrl.cycle(clock.now() + SETTINGS.control_period_s)
    assert ctrl.stream_target(ctrl.commanded.q + 0.1, margin_rad=MARGIN, basis=basis) is None
    assert ctrl.mode is Mode.HOLD and ctrl.stale_targets == 1
    # decided on the state as it is: applied
    bound = ctrl.stream_target(ctrl.commanded.q + 0.1, margin_rad=MARGIN, basis=ctrl.cycles)
    assert bound is not None and ctrl.mode is Mode.STREAM


async def test_a_follow_step_overtaken_by_a_cycle_is_decided_again_on_the_new_state() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        await rig.stream(ramp(1, 0.04, over_s=0.4), 0.2)  # following, the arm moving
        assert rig.teleop.engaged and rig.motion.mode is Mode.STREAM
        motion = rig.motion
        real_preview = motion.preview_stream
        starts: list[np.ndarray] = []
        overtaken = []

        def preview_then_a_cycle(q, *, margin_rad, state=None):
            path = real_preview(q, margin_rad=margin_rad, state=state)
            starts.append(path.start_rad.copy())
            if not overtaken:  # the control thread runs a cycle while the step is decided
                overtaken.append(motion.commanded)
                motion.cycle(rig.clock.now(), 1)
            return path

        motion.preview_stream = preview_then_a_cycle  # type: ignore[method-assign]
        streamed, redecided = rig.teleop.counters.streamed, rig.teleop.counters.redecided
        rig.send(ramp(1, 0.04, over_s=0.4)(0.21))
        assert rig.teleop.counters.redecided == redecided + 1
        assert rig.teleop.counters.streamed == streamed + 1
        # the first decision was about the state the cycle replaced, the one applied about
        # the state after it
        assert len(starts) >= 2
        assert not np.array_equal(starts[0], starts[-1])
        np.testing.assert_allclose(starts[-1], motion.commanded.q, atol=0)
        rig.check_limits()


async def test_a_follow_step_that_would_meet_the_next_cycle_holds_the_cycles_off_from_its_start() -> (
    None
):
    """A step decided while the control thread's next cycle is due (or running) would be
    overtaken and decided again: it is made with the cycle lock held instead, once; a step
    far from the next cycle is made without it."""
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        await rig.stream(ramp(1, 0.04, over_s=0.4), 0.2)  # following, the arm moving
        motion = rig.motion
        real_preview = motion.preview_stream
        cycle_kept_waiting: list[bool] = []

        def preview_while_a_cycle_tries_the_lock(q, *, margin_rad, state=None):
            got: list[bool] = []

            def control_thread() -> None:
                if motion.cycle_lock.acquire(timeout=0.05):
                    got.append(True)
                    motion.cycle_lock.release()
                else:
                    got.append(False)

            thread = threading.Thread(target=control_thread)
            thread.start()
            thread.join()
            cycle_kept_waiting.append(not got[0])
            return real_preview(q, margin_rad=margin_rad, state=state)

        motion.preview_stream = preview_while_a_cycle_tries_the_lock  # type: ignore[method-assign]
        counters = rig.teleop.counters
        streamed, redecided, held = counters.streamed, counters.redecided, counters.held_cycles
        motion.next_cycle_at = rig.clock.now() + 1e-4  # due within any step's time
        rig.send(ramp(1, 0.04, over_s=0.4)(0.21))
        assert cycle_kept_waiting == [True]
        assert (counters.streamed, counters.redecided, counters.held_cycles) == (
            streamed + 1,
            redecided,
            held + 1,
        )
        motion.next_cycle_at = rig.clock.now() - 1e-3  # a cycle late, or running: due
        rig.send(ramp(1, 0.04, over_s=0.4)(0.22))
        assert cycle_kept_waiting == [True, True] and counters.held_cycles == held + 2
        motion.next_cycle_at = rig.clock.now() + 1.0  # far off: no need to hold it
        rig.send(ramp(1, 0.04, over_s=0.4)(0.23))
        assert cycle_kept_waiting == [True, True, False] and counters.held_cycles == held + 2
        assert counters.streamed == streamed + 3
        rig.check_limits()


async def test_the_control_thread_takes_the_configured_real_time_priority_or_says_why_not(
    caplog,
) -> None:
    settings = ArmSettings(control_rt_priority=7)
    clock = MonotonicClock()
    arm = SimulatedArm(settings, clock)
    await arm.connect()
    ctrl = MotionController(settings, ArmModel(settings), arm, clock)
    caplog.set_level(logging.INFO, logger="rx90tui.arm.motion")
    task = asyncio.ensure_future(ctrl.run())
    try:
        await _until(lambda: ctrl.thread is not None and ctrl.cycles >= 5)
        assert ctrl.thread is not None
        policy = os.sched_getscheduler(ctrl.thread.native_id)
        said = " ".join(r.getMessage() for r in caplog.records)
        if policy == os.SCHED_FIFO:  # allowed here (root, CAP_SYS_NICE or an rtprio limit)
            assert os.sched_getparam(ctrl.thread.native_id).sched_priority == 7
            assert "real-time priority 7" in said
        else:  # refused: one warning naming the setting, normal scheduling, cycles running
            assert "arm.control_rt_priority = 7 refused" in said
    finally:
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
    # the loop's own thread was never touched
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_a_real_time_priority_out_of_range_is_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"control_rt_priority.*1\.\.99"):
        parse_config({"arm": {"control_rt_priority": 100}})


def test_two_threads_querying_one_collision_model_each_get_their_own_answers() -> None:
    """The control thread measures the nearest pair every cycle while the loop checks paths
    on the same model: Pinocchio's work areas are per thread, so neither reads the other's
    placements (shared ones gave distances of the wrong joints, seen as early holds)."""
    from rx90tui.arm.collision import CollisionModel
    from rx90tui.config import parse_config

    config = parse_config({})
    model = ArmModel(config.arm)
    shared = CollisionModel(model, config.scene)
    rng = np.random.default_rng(7)
    lo, hi = config.arm.q_min_rad, config.arm.q_max_rad
    poses = [lo + (hi - lo) * rng.random(6) for _ in range(40)]
    # the expected answers, each from a model of its own
    truth = CollisionModel(ArmModel(config.arm), config.scene)
    expected = [truth.pair_distances(q) for q in poses]
    flanges = [truth.model.flange_pose(q).position_m for q in poses]
    wrong: list[str] = []
    start = threading.Barrier(2)

    def ask(offset: int) -> None:
        start.wait()
        for round_ in range(30):
            for i in range(offset, len(poses), 2):
                # (Coal warm-starts from the previous query: equal within 10 µm at an overlap, not bit for bit)
                if not np.allclose(shared.pair_distances(poses[i]), expected[i], atol=1e-5):
                    wrong.append(f"distances of pose {i}, round {round_}")
                if not np.allclose(model.flange_pose(poses[i]).position_m, flanges[i], atol=1e-12):
                    wrong.append(f"flange of pose {i}, round {round_}")

    other = threading.Thread(target=ask, args=(1,))
    other.start()
    ask(0)
    other.join()
    assert wrong == []
