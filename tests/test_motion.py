"""The motion controller driving the simulated arm on the simulated clock: move orders,
preemption, streaming, stops, RobotRX90 = 0, and the limits at every control cycle."""

from __future__ import annotations

import asyncio
import contextlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.motion import Mode, MotionController, MoveEnd
from rx90tui.arm.robot import RX90_STAT_FAULT, RX90_STAT_OFF, RX90_STAT_ON, JointState, Robot
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import JointLimits, MoveRejected, plan_joint_move
from rx90tui.clock import SimulatedClock
from rx90tui.robots.sim import SimulatedArm

SETTINGS = ArmSettings()
MODEL = ArmModel(SETTINGS)
LIMITS = JointLimits.from_settings(SETTINGS)
PERIOD = SETTINGS.control_period_s
TOL = 1e-9
#: Margin (rad) kept from each end of a joint range while streaming (MoveIt Servo's default).
MARGIN = 0.1


class Watch:
    """Checks every control cycle: commanded joints in range (exactly), |v| ≤ VMAX and
    |a| ≤ AMAX; the arm's measured joints never jump (mean speed over a period ≤ VMAX)."""

    def __init__(self) -> None:
        self.cycles = 0
        self.previous: JointState | None = None
        self.max_speed_ratio = 0.0

    def __call__(self, commanded: JointState, measured: JointState) -> None:
        q, v, a = commanded.q, commanded.v, commanded.a
        assert np.all(q >= LIMITS.q_min) and np.all(q <= LIMITS.q_max)
        assert np.all(np.abs(v) <= LIMITS.vmax * (1 + TOL))
        assert np.all(np.abs(a) <= LIMITS.amax * (1 + TOL))
        if self.previous is not None and measured.t > self.previous.t:
            dt = measured.t - self.previous.t
            step = np.abs(measured.q - self.previous.q)
            assert np.all(step <= LIMITS.vmax * dt * (1 + 1e-6) + 1e-12)
        self.max_speed_ratio = max(self.max_speed_ratio, float(np.max(np.abs(v) / LIMITS.vmax)))
        self.previous = measured
        self.cycles += 1


@contextlib.asynccontextmanager
async def running(lag_s: float = 0.0, connect: bool = True, arm_settings: ArmSettings = SETTINGS):
    clock = SimulatedClock()
    arm = SimulatedArm(arm_settings, clock, lag_s=lag_s)
    if connect:
        await arm.connect()
    controller = MotionController(arm_settings, MODEL, arm, clock)
    watch = Watch()
    controller.subscribe(watch)
    task = asyncio.create_task(controller.run())
    try:
        yield clock, arm, controller, watch
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def _joints_deg(*deg: float) -> np.ndarray:
    return np.radians(np.array(deg, dtype=float))


async def test_a_joint_move_order_moves_the_simulated_arm_there() -> None:
    async with running() as (clock, arm, ctrl, watch):
        target = _joints_deg(20, -50, 120, 30, 40, -60)
        ends: list[MoveEnd] = []
        ctrl.subscribe_moves(lambda outcome, how: ends.append(how))
        outcome = ctrl.start_move(q_target=target, duration_s=2.0, cartesian=False)
        assert outcome.duration_s == pytest.approx(2.0) and not outcome.slowed
        assert ctrl.mode == Mode.MOVE
        await clock.advance(1.0)
        assert ctrl.mode == Mode.MOVE and np.max(np.abs(arm.measured().q - target)) > 0.01
        await clock.advance(1.0 + PERIOD)
        assert ctrl.mode == Mode.HOLD and ends == [MoveEnd.FINISHED]
        assert np.max(np.abs(arm.measured().q - target)) <= 1e-6
        assert arm.status == RX90_STAT_ON and ctrl.safety_violations == 0
        assert watch.cycles == ctrl.cycles >= round(2.0 / PERIOD)


async def test_a_too_short_move_order_is_slowed_and_the_outcome_says_so() -> None:
    async with running() as (clock, arm, ctrl, watch):
        target = _joints_deg(120, -60, 100, 0, 60, 0)
        outcome = ctrl.start_move(q_target=target, duration_s=0.1, cartesian=False)
        assert outcome.slowed and outcome.duration_s > 0.1
        assert "0.100 s requested" in outcome.describe()
        assert await clock.run_until(lambda: ctrl.mode == Mode.HOLD, outcome.duration_s + 0.1, 0.05)
        assert watch.max_speed_ratio <= 1 + TOL
        np.testing.assert_allclose(arm.measured().q, target, atol=1e-6)


async def test_a_pose_move_order_in_joint_space_then_a_straight_line_back() -> None:
    async with running() as (clock, arm, ctrl, watch):
        start = MODEL.fk(arm.measured().q)
        target = Pose(start.position_m + [-0.05, 0.1, 0.0], start.rotation)
        for goal, cartesian in ((target, False), (start, True)):
            outcome = ctrl.start_move(pose_target=goal, duration_s=1.0, cartesian=cartesian)
            assert await clock.run_until(
                lambda: ctrl.mode == Mode.HOLD, outcome.duration_s + 0.1, 0.05
            )
            np.testing.assert_allclose(
                MODEL.fk(arm.measured().q).position_m, goal.position_m, atol=1e-6
            )


async def test_a_new_move_order_preempts_the_running_one_without_a_jump() -> None:
    async with running() as (clock, arm, ctrl, watch):
        first = ctrl.start_move(
            q_target=_joints_deg(60, -60, 135, 0, 60, 0), duration_s=2.0, cartesian=False
        )
        ends: list[tuple[int, MoveEnd]] = []
        ctrl.subscribe_moves(lambda outcome, how: ends.append((outcome.move_id, how)))
        await clock.advance(1.0)
        assert np.max(np.abs(ctrl.commanded.v)) > 0.1  # moving at full tilt
        target = _joints_deg(-30, -50, 120, 0, 50, 0)
        second = ctrl.start_move(q_target=target, duration_s=1.0, cartesian=False)
        assert second.preempted is first and "preempts move #1" in second.describe()
        assert ends == [(first.move_id, MoveEnd.PREEMPTED)]
        assert await clock.run_until(lambda: ctrl.mode == Mode.HOLD, second.duration_s + 0.1, 0.05)
        np.testing.assert_allclose(arm.measured().q, target, atol=1e-6)
        assert arm.status == RX90_STAT_ON and ctrl.safety_violations == 0


async def test_a_straight_line_ordered_while_moving_first_brings_the_arm_to_rest() -> None:
    async with running() as (clock, arm, ctrl, watch):
        ctrl.start_move(
            q_target=_joints_deg(30, -60, 130, 10, 60, 0), duration_s=2.0, cartesian=False
        )
        await clock.advance(0.5)
        here = MODEL.fk(ctrl.commanded.q)
        goal = Pose(here.position_m + [0.0, 0.0, -0.05], here.rotation)
        outcome = ctrl.start_move(pose_target=goal, duration_s=0.5, cartesian=True)
        assert outcome.brake_s > 0.0 and "to bring the arm to rest" in outcome.describe()
        assert await clock.run_until(lambda: ctrl.mode == Mode.HOLD, outcome.duration_s + 0.1, 0.05)
        assert np.linalg.norm(MODEL.fk(arm.measured().q).position_m - goal.position_m) < 1e-6
        assert ctrl.safety_violations == 0


@pytest.mark.parametrize(
    "order",
    [
        {
            "q_target": SETTINGS.start_pose_rad + [0, 0, 0, 0, 3.0, 0],
            "duration_s": 1.0,
            "cartesian": False,
        },
        {"q_target": np.radians([0, -60, 135, 0, 60, 0]), "duration_s": 0.0, "cartesian": False},
        {"q_target": np.radians([0, -60, 135, 0, 60, 0]), "duration_s": -2.0, "cartesian": False},
        {"q_target": np.array([0.0, math.nan, 0, 0, 0, 0]), "duration_s": 1.0, "cartesian": False},
        {
            "pose_target": Pose.from_xyz_rpy(2.0, 0, 0, 0, 0, 0),
            "duration_s": 1.0,
            "cartesian": False,
        },
        {
            "pose_target": Pose.from_xyz_rpy(2.0, 0, 0, 0, 0, 0),
            "duration_s": 1.0,
            "cartesian": True,
        },
        {"duration_s": 1.0, "cartesian": False},
    ],
)
async def test_a_bad_move_order_is_rejected_whole_and_the_running_move_goes_on(order) -> None:
    async with running() as (clock, arm, ctrl, watch):
        target = _joints_deg(40, -50, 120, 0, 60, 0)
        running_move = ctrl.start_move(q_target=target, duration_s=1.0, cartesian=False)
        await clock.advance(0.3)
        with pytest.raises(MoveRejected) as err:
            ctrl.start_move(**order)
        assert err.value.reason
        assert ctrl.mode == Mode.MOVE and ctrl.current_move is running_move
        assert await clock.run_until(lambda: ctrl.mode == Mode.HOLD, 1.0, 0.05)
        np.testing.assert_allclose(arm.measured().q, target, atol=1e-6)


async def test_a_move_order_longer_than_the_maximum_duration_is_refused_whole() -> None:
    async with running(arm_settings=ArmSettings(max_move_duration_s=1.0)) as (clock, _, ctrl, _):
        target = _joints_deg(40, -50, 120, 0, 60, 0)
        running_move = ctrl.start_move(q_target=target, duration_s=1.0, cartesian=False)
        with pytest.raises(MoveRejected) as err:
            ctrl.start_move(q_target=target, duration_s=1.5, cartesian=False)
        assert err.value.reason == "tps 1.5 s is longer than arm.max_move_duration_s = 1 s"
        # asked for 0.5 s, but 120° of J1 needs longer than the maximum within the limits
        far = _joints_deg(120, -60, 135, 0, 60, 0)
        for cartesian in (False, True):
            with pytest.raises(MoveRejected) as err:
                ctrl.start_move(q_target=far, duration_s=0.5, cartesian=cartesian)
            assert "s within the joint limits, longer than arm.max_move_duration_s = 1 s" in (
                err.value.reason
            )
        assert ctrl.mode == Mode.MOVE and ctrl.current_move is running_move
        assert await clock.run_until(lambda: ctrl.mode == Mode.HOLD, 1.1, 0.05)
        np.testing.assert_allclose(ctrl.commanded.q, target, atol=1e-6)


async def test_stop_decelerates_within_limits_and_holds() -> None:
    async with running() as (clock, arm, ctrl, watch):
        ends: list[MoveEnd] = []
        ctrl.subscribe_moves(lambda outcome, how: ends.append(how))
        ctrl.start_move(
            q_target=_joints_deg(100, -30, 90, 90, 30, 90), duration_s=1.0, cartesian=False
        )
        await clock.advance(0.6)
        ctrl.stop()
        assert ctrl.mode == Mode.STOPPING and ends == [MoveEnd.STOPPED]
        assert await clock.run_until(lambda: ctrl.mode == Mode.HOLD, 2.0, 0.02)
        held = arm.measured().q.copy()
        await clock.advance(0.5)
        np.testing.assert_array_equal(arm.measured().q, held)
        assert not np.any(ctrl.commanded.v)


async def test_streaming_follows_targets_and_clamps_at_the_margin() -> None:
    async with running() as (clock, arm, ctrl, watch):
        q = arm.measured().q.copy()
        goal = q + _joints_deg(10, 5, -5, 10, 10, 10)
        ctrl.stream_target(goal, margin_rad=MARGIN)
        assert ctrl.mode == Mode.STREAM
        assert await clock.run_until(
            lambda: np.allclose(arm.measured().q, goal, atol=1e-9), 2.0, 0.02
        )
        beyond = goal.copy()
        beyond[0] = LIMITS.q_max[0] + 1.0
        bound = ctrl.stream_target(beyond, margin_rad=MARGIN)
        assert bound[0] and not any(bound[1:])
        await clock.advance(3.0)
        assert arm.measured().q[0] == pytest.approx(LIMITS.q_max[0] - MARGIN, abs=1e-9)
        assert ctrl.joint_bound[0]
        ctrl.stream_target(goal, margin_rad=MARGIN)  # back away from the bound: the status clears
        assert not any(ctrl.joint_bound)
        with pytest.raises(ValueError):
            ctrl.stream_target(np.full(6, math.nan), margin_rad=MARGIN)


async def test_streaming_preempts_a_move_from_its_current_state() -> None:
    async with running() as (clock, arm, ctrl, watch):
        ends: list[MoveEnd] = []
        ctrl.subscribe_moves(lambda outcome, how: ends.append(how))
        ctrl.start_move(
            q_target=_joints_deg(60, -60, 135, 0, 60, 0), duration_s=1.0, cartesian=False
        )
        await clock.advance(0.5)
        ctrl.stream_target(_joints_deg(-20, -60, 135, 0, 60, 0), margin_rad=MARGIN)
        assert ends == [MoveEnd.PREEMPTED] and ctrl.mode == Mode.STREAM
        await clock.advance(3.0)
        np.testing.assert_allclose(
            arm.measured().q, _joints_deg(-20, -60, 135, 0, 60, 0), atol=1e-9
        )
        assert ctrl.safety_violations == 0


async def test_drive_disabled_computes_but_holds_the_arm_and_resyncs_without_a_jump() -> None:
    async with running() as (clock, arm, ctrl, watch):
        still = arm.measured().q.copy()
        taken = arm.commands_taken
        ctrl.drive_enabled = False
        ctrl.start_move(
            q_target=_joints_deg(30, -50, 120, 0, 60, 0), duration_s=1.0, cartesian=False
        )
        await clock.advance(0.5)
        assert np.max(np.abs(ctrl.commanded.q - still)) > 0.05  # computed…
        np.testing.assert_array_equal(arm.measured().q, still)  # …but not sent
        assert arm.commands_taken == taken
        ctrl.drive_enabled = True
        await clock.advance(0.5)
        np.testing.assert_array_equal(ctrl.commanded.q, still)
        np.testing.assert_array_equal(arm.measured().q, still)
        assert ctrl.mode == Mode.HOLD and arm.status == RX90_STAT_ON
        assert arm.commands_taken > taken


async def test_a_robot_switched_on_later_is_picked_up_where_it_stands() -> None:
    async with running(connect=False) as (clock, arm, ctrl, watch):
        await clock.advance(0.1)
        assert arm.status == RX90_STAT_OFF and arm.commands_ignored == 0
        ctrl.stream_target(arm.measured().q + 0.05, margin_rad=MARGIN)
        await clock.advance(0.5)  # the controller computes; the arm, off, stays
        np.testing.assert_array_equal(arm.measured().q, SETTINGS.start_pose_rad)
        await arm.connect()
        await clock.advance(2.0)
        np.testing.assert_allclose(arm.measured().q, SETTINGS.start_pose_rad + 0.05, atol=1e-9)
        assert arm.status == RX90_STAT_ON


async def test_the_loop_keeps_its_schedule_and_cancellation_leaves_the_arm_holding() -> None:
    clock = SimulatedClock()
    arm = SimulatedArm(SETTINGS, clock)
    await arm.connect()
    ctrl = MotionController(SETTINGS, MODEL, arm, clock)
    task = asyncio.create_task(ctrl.run())
    ctrl.start_move(q_target=_joints_deg(50, -60, 135, 0, 60, 0), duration_s=2.0, cartesian=False)
    await clock.advance(1.0)
    assert ctrl.cycles == 250 and len(ctrl.lateness_s) == 250 and max(ctrl.lateness_s) == 0.0
    task.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await task
    assert ctrl.mode == Mode.HOLD and not np.any(ctrl.commanded.v)
    held = arm.measured().q.copy()
    await clock.advance(1.0)
    np.testing.assert_array_equal(arm.measured().q, held)


async def test_a_late_wake_up_catches_up_in_trajectory_time() -> None:
    clock = SimulatedClock()
    arm = SimulatedArm(SETTINGS, clock)
    await arm.connect()
    ctrl = MotionController(SETTINGS, MODEL, arm, clock)
    outcome = ctrl.start_move(
        q_target=_joints_deg(10, -60, 135, 0, 60, 0), duration_s=1.0, cartesian=False
    )
    # Drive the cycles by hand, skipping two periods once (as a loop woken 8 ms late would).
    t = ctrl.commanded.t
    for _ in range(100):
        t += PERIOD
        ctrl.cycle(t)
    t += 3 * PERIOD
    ctrl.cycle(t, periods=3)
    zero = np.zeros(6)
    plan = plan_joint_move(SETTINGS.start_pose_rad, zero, zero, outcome.target_rad, 1.0, LIMITS)
    np.testing.assert_allclose(ctrl.commanded.q, plan.at(103 * PERIOD)[0], atol=1e-12)
    assert ctrl.cycles == 101


async def test_the_simulated_arm_lags_when_asked_and_converges() -> None:
    async with running(lag_s=0.05) as (clock, arm, ctrl, watch):
        target = _joints_deg(10, -55, 130, 5, 55, 5)
        ctrl.start_move(q_target=target, duration_s=0.5, cartesian=False)
        await clock.advance(0.3)
        gap = np.max(np.abs(arm.measured().q - ctrl.commanded.q))
        assert gap > 1e-4
        await clock.advance(1.5)
        np.testing.assert_allclose(arm.measured().q, target, atol=1e-6)


# --- the simulated arm's safety net --------------------------------------------------------


async def test_the_simulated_arm_faults_on_a_jump_and_keeps_its_position() -> None:
    clock = SimulatedClock()
    arm: Robot = SimulatedArm(SETTINGS, clock)
    await arm.connect()
    here = arm.measured().q.copy()
    jump = here.copy()
    jump[0] += 0.5  # 0.5 rad in 4 ms: 125 rad/s
    arm.command(JointState(clock.now() + PERIOD, jump, np.zeros(6), np.zeros(6)))
    assert arm.status == RX90_STAT_FAULT and "VMAX" in arm.fault
    np.testing.assert_array_equal(arm.measured().q, here)
    arm.command(JointState(clock.now() + 1.0, here + 0.001, np.zeros(6), np.zeros(6)))
    np.testing.assert_array_equal(arm.measured().q, here)  # ignored while in fault
    await arm.connect()
    assert arm.status == RX90_STAT_ON and arm.fault is None


@pytest.mark.parametrize(
    ("delta_q", "v", "needle"),
    [
        ([0, 0, 0.2, 0, 0, 0], [0] * 6, "range"),
        ([0] * 6, [0, 0, 0, 0, 50.0, 0], "VMAX"),
    ],
)
async def test_the_simulated_arm_refuses_unsafe_setpoints(delta_q, v, needle) -> None:
    clock = SimulatedClock()
    arm = SimulatedArm(SETTINGS, clock)
    await arm.connect()
    q = arm.measured().q.copy()
    if needle == "range":
        q[2] = LIMITS.q_max[2] + 0.001
    arm.command(JointState(clock.now() + 10.0, q, np.array(v, dtype=float), np.zeros(6)))
    assert arm.status == RX90_STAT_FAULT and needle in arm.fault


async def test_the_simulated_arm_names_the_joint_and_the_rule_a_setpoint_breaks() -> None:
    clock = SimulatedClock()
    arm = SimulatedArm(SETTINGS, clock)
    here = arm.measured().q.copy()
    vmax = SETTINGS.vmax_rad_s

    async def fault_of(t: float, q: np.ndarray, v: np.ndarray) -> str:
        await arm.connect()
        arm.command(JointState(t, q, v, np.zeros(6)))
        assert arm.status == RX90_STAT_FAULT and arm.fault is not None
        return arm.fault

    # two joints too fast: the one furthest over its own limit is named (J5 at 3×, J2 at 2×)
    fast = np.zeros(6)
    fast[1], fast[4] = 2.0 * vmax[1], 3.0 * vmax[4]
    why = await fault_of(clock.now() + 10.0, here, fast)
    assert why == f"setpoint speed above VMAX: J5 at {math.degrees(fast[4]):.1f}°/s"
    # 0.1 rad of J3 in one period: the implied speed
    jump = here.copy()
    jump[2] += 0.1
    why = await fault_of(clock.now() + PERIOD, jump, np.zeros(6))
    assert why == f"setpoint implies a speed above VMAX: J3 moves 5.730° in {PERIOD * 1e3:.1f} ms"
    # a move with no time for it, and a value that is not a number
    why = await fault_of(clock.now(), jump, np.zeros(6))
    assert why == "setpoint moves the arm in no time (time stamp not after the previous one)"
    broken = here.copy()
    broken[3] = math.nan
    assert await fault_of(clock.now() + 1.0, broken, np.zeros(6)) == (
        "setpoint with a value that is not finite"
    )
    low = here.copy()
    low[0] = SETTINGS.q_min_rad[0] - 0.01
    why = await fault_of(clock.now() + 10.0, low, np.zeros(6))
    assert why == f"setpoint outside the joint range: J1 = {math.degrees(low[0]):.3f}°"
    # within every limit: taken
    await arm.connect()
    arm.command(JointState(clock.now() + 10.0, here + 0.01, np.zeros(6), np.zeros(6)))
    assert arm.status == RX90_STAT_ON and arm.fault is None


async def test_the_simulated_arm_ignores_setpoints_while_off() -> None:
    clock = SimulatedClock()
    arm = SimulatedArm(SETTINGS, clock)
    q = arm.measured().q.copy()
    arm.command(JointState(clock.now() + 1.0, q + 0.01, np.zeros(6), np.zeros(6)))
    np.testing.assert_array_equal(arm.measured().q, q)
    assert arm.status == RX90_STAT_OFF and arm.commands_ignored == 1
    await arm.connect()
    await arm.disconnect()
    assert arm.status == RX90_STAT_OFF


# --- property: random orders, random streams, random stops ---------------------------------

in_range = st.tuples(*[st.floats(0.02, 0.98) for _ in range(6)]).map(
    lambda u: LIMITS.q_min + np.array(u) * (LIMITS.q_max - LIMITS.q_min)
)
action = st.one_of(
    st.tuples(st.just("move"), in_range, st.floats(0.02, 3.0), st.floats(0.0, 1.5)),
    st.tuples(st.just("stream"), in_range, st.floats(0.0, 0.5), st.integers(1, 30)),
    st.tuples(
        st.just("beyond"), st.lists(st.booleans(), min_size=6, max_size=6), st.floats(0.0, 1.0)
    ),
    st.tuples(st.just("stop"), st.floats(0.0, 1.0)),
)


@settings(max_examples=25, deadline=None)
@given(actions=st.lists(action, min_size=1, max_size=6), final=in_range)
def test_property_random_orders_never_exceed_a_limit_and_a_move_ends_on_target(
    actions, final
) -> None:
    async def scenario() -> None:
        async with running() as (clock, arm, ctrl, watch):
            for act in actions:
                kind = act[0]
                if kind == "move":
                    _, target, tps, wait = act
                    try:
                        ctrl.start_move(q_target=target, duration_s=tps, cartesian=False)
                    except MoveRejected as err:
                        assert "overshoot" in err.reason  # only a move from speed can be refused
                    await clock.advance(wait)
                elif kind == "stream":
                    _, target, spread, count = act
                    rng = np.random.default_rng(count)
                    for _ in range(count):
                        ctrl.stream_target(
                            target + rng.normal(scale=spread, size=6), margin_rad=MARGIN
                        )
                        await clock.advance(PERIOD * int(rng.integers(1, 6)))
                elif kind == "beyond":
                    _, high, wait = act
                    ctrl.stream_target(
                        np.where(high, LIMITS.q_max + 1.0, LIMITS.q_min - 1.0), margin_rad=MARGIN
                    )
                    await clock.advance(wait)
                else:
                    ctrl.stop()
                    await clock.advance(act[1])
            ctrl.stop()
            assert await clock.run_until(lambda: ctrl.mode == Mode.HOLD, 10.0, 0.05)
            outcome = ctrl.start_move(q_target=final, duration_s=0.5, cartesian=False)
            assert await clock.run_until(
                lambda: ctrl.mode == Mode.HOLD, outcome.duration_s + 0.1, 0.05
            )
            assert np.max(np.abs(arm.measured().q - final)) <= 1e-6
            assert ctrl.safety_violations == 0 and arm.status == RX90_STAT_ON

    asyncio.run(scenario())


async def test_a_failing_subscriber_does_not_stop_the_arm() -> None:
    async with running() as (clock, arm, ctrl, watch):

        def broken(commanded: JointState, measured: JointState) -> None:
            raise RuntimeError("display bug")

        ctrl.subscribe(broken)
        target = _joints_deg(10, -60, 135, 0, 60, 0)
        ctrl.start_move(q_target=target, duration_s=0.5, cartesian=False)
        await clock.advance(0.6)
        np.testing.assert_allclose(arm.measured().q, target, atol=1e-6)
        assert ctrl.callback_errors > 100


async def test_the_stream_and_stop_previews_are_the_setpoints_that_follow() -> None:
    async with running() as (clock, arm, ctrl, watch):
        seen: list[np.ndarray] = []
        ctrl.subscribe(lambda c, m: seen.append(c.q.copy()))
        q = arm.measured().q.copy()
        first = q + _joints_deg(10, 5, -5, 10, 10, 10)
        beyond = first.copy()
        beyond[0] = LIMITS.q_max[0] + 1.0  # clamped at the margin, as stream_target does
        # From HOLD (40 periods of it), then from the moving state (to the end).
        for goal, periods in ((first, 40), (beyond, None)):
            path = ctrl.preview_stream(goal, margin_rad=MARGIN)
            expected = path.setpoints()[:periods]
            seen.clear()
            ctrl.stream_target(goal, margin_rad=MARGIN)
            await clock.advance(PERIOD * len(expected) + 1e-9)
            assert len(seen) == len(expected)
            np.testing.assert_allclose(np.array(seen), expected, rtol=0.0, atol=1e-12)
        assert ctrl.mode == Mode.STREAM and np.max(np.abs(ctrl.commanded.v)) == 0.0
        ctrl.stream_target(first, margin_rad=MARGIN)
        await clock.advance(10 * PERIOD + 1e-9)
        stop = ctrl.preview_stop()
        assert stop is not None
        seen.clear()
        ctrl.stop()
        await clock.advance(PERIOD * len(stop.setpoints()) + 1e-9)
        np.testing.assert_allclose(np.array(seen), stop.setpoints(), rtol=0.0, atol=1e-12)
        assert ctrl.mode == Mode.HOLD and ctrl.preview_stop() is None


async def test_a_previewed_target_streams_as_one_never_previewed() -> None:
    """stream_target takes the braking clamp preview_stream made only for the same target, the
    same margin and the same state: a target streamed right after its preview, a cycle after
    it (the state has moved on), with another margin or after another target's preview
    reports the joint bounds, and leads to the setpoints, of the same targets streamed
    without a preview. J1 heads for a target just inside its band from several distances, so
    that its braking flag turns on and off from one cycle to the next."""

    async def script(preview: bool) -> tuple[list[tuple[bool, ...] | None], list[np.ndarray]]:
        async with running() as (clock, arm, ctrl, watch):
            seen: list[np.ndarray] = []
            bounds: list[tuple[bool, ...] | None] = []
            ctrl.subscribe(lambda c, m: seen.append(c.q.copy()))
            rest = arm.measured().q.copy()
            goal = rest.copy()
            goal[0] = LIMITS.q_max[0] - MARGIN - 1e-3  # inside the band of MARGIN
            beyond = goal.copy()
            beyond[0] = LIMITS.q_max[0] + 0.1  # beyond the range: bound whatever the state
            for distance in (1.0, 0.6, 0.3):
                rest[0] = LIMITS.q_max[0] - distance
                for cycle_between, margin in (
                    (False, MARGIN),
                    (False, 2 * MARGIN),
                    (True, MARGIN),
                    (True, 2 * MARGIN),
                ):
                    ctrl.stream_target(rest, margin_rad=MARGIN)
                    await clock.advance(1.0)  # at rest there (1 rad at VMAX: well under 1 s)
                    for k in range(60):
                        if preview:  # one time in three, of another target
                            previewed = beyond if k % 3 == 2 else goal
                            ctrl.preview_stream(previewed, margin_rad=MARGIN, state=ctrl.commanded)
                        if cycle_between:
                            await clock.advance(PERIOD + 1e-9)
                        bounds.append(ctrl.stream_target(goal, margin_rad=margin))
                        await clock.advance(PERIOD + 1e-9)
            assert watch.cycles > 0
            return bounds, seen

    (bounds_a, seen_a), (bounds_b, seen_b) = await script(True), await script(False)
    # the script reaches both sides of J1's braking band, so the comparison covers both
    j1_bound = {b[0] for b in bounds_b if b is not None}
    assert j1_bound == {True, False}, f"J1's braking flag only ever {j1_bound}"
    assert bounds_a == bounds_b
    assert len(seen_a) == len(seen_b) > 1000
    for a, b in zip(seen_a, seen_b, strict=True):
        assert np.array_equal(a, b)


def test_a_controllers_move_end_is_said_once_in_the_log_and_the_report() -> None:
    """The V+ backend's "stopped after 1.39 s at […]" is the whole note; the log read
    "move #1 stopped: stopped: stopped after 1.39 s …" before. A detail that does not say
    its kind keeps it in front."""
    from rx90tui.arm.motion import _result_note
    from rx90tui.arm.robot import MoveResult, MoveResultKind

    stopped = MoveResult(1, MoveResultKind.STOPPED, 1.39, "stopped after 1.39 s at [0, 0]°")
    assert _result_note(stopped) == "stopped after 1.39 s at [0, 0]°"
    refused = MoveResult(2, MoveResultKind.REFUSED, 0.1, "*Position out of range*")
    assert _result_note(refused) == "refused: *Position out of range*"
    assert _result_note(MoveResult(3, MoveResultKind.PREEMPTED, 0.5)) == "preempted"
