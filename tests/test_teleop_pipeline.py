"""The teleoperation pipeline on the simulated clock: real model, real Ruckig, simulated arm.

Samples are handed over as the daemon does (``on_sample(site, sample, now)``); the clock
is advanced explicitly, so timing assertions (``Retard``, the watchdog) are exact.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import numpy as np
import pytest

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.motion import Mode, MotionController
from rx90tui.arm.robot import JointState
from rx90tui.arm.settings import ArmSettings
from rx90tui.robots.sim import SimulatedArm
from rx90tui.clock import SimulatedClock
from rx90tui.core.events import Event, EventBus, SafetyActed, TeleopStatusChanged
from rx90tui.core.holds import JUMP, OPERATOR_STOP, SINGULARITY, WATCHDOG, WORKSPACE
from rx90tui.core.state import DaemonState
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.teleop.pipeline import WORKSPACE_PATH, Teleoperation
from rx90tui.teleop.settings import TeleopSettings

# A well-conditioned pose with room in every direction (the default start pose sits 7.5°
# from J3's range, see the report): condition number < 12 within ±15 cm.
START_DEG = (0.0, 0.0, 0.0, 0.0, 90.0, 0.0)
RATE_HZ = 100.0

Hand = Callable[[float], tuple[float, float, float, float, float, float]]


class Rig:
    """State + motion controller + simulated arm + teleoperation, on a simulated clock."""

    def __init__(self, teleop: TeleopSettings | None = None, **params: float) -> None:
        self.clock = SimulatedClock()
        self.bus = EventBus(self.clock)
        self.state = DaemonState(self.bus)
        self.arm = ArmSettings(start_pose_deg=START_DEG)
        self.model = ArmModel(self.arm)
        self.robot = SimulatedArm(self.arm, self.clock)
        self.motion = MotionController(self.arm, self.model, self.robot, self.clock)
        self.teleop = Teleoperation(
            state=self.state,
            motion=self.motion,
            model=self.model,
            settings=teleop or TeleopSettings(stack_size=10_000),
            clock=self.clock,
        )
        self.events: list[Event] = []
        self.bus.subscribe(self.events.append)
        self.cycles: list[tuple[JointState, JointState]] = []
        self.motion.subscribe(lambda c, m: self.cycles.append((c, m)))
        self.state.set_params({"SiteM": 0, **params}, "test")
        self.site_t = 0.0
        self._tasks: list[asyncio.Task] = []

    async def __aenter__(self) -> Rig:
        await self.robot.connect()
        self._tasks = [
            asyncio.ensure_future(self.motion.run()),
            asyncio.ensure_future(self.teleop.run()),
        ]
        self.teleop.on_connection(0, True)
        return self

    async def __aexit__(self, *exc: object) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    def send(self, pose: tuple[float, ...], site: int = 0) -> None:
        self.site_t += 1.0 / RATE_HZ
        self.teleop.on_sample(site, PoseSample(self.site_t, *pose), self.clock.now())

    async def stream(self, hand: Hand, duration_s: float, site: int = 0) -> None:
        """Send ``hand(t)`` at RATE_HZ for ``duration_s`` (t from 0), advancing the clock."""
        for i in range(round(duration_s * RATE_HZ)):
            await self.clock.advance(1.0 / RATE_HZ)
            self.send(hand(i / RATE_HZ), site)

    def tool(self) -> Pose:
        return self.model.fk(self.motion.commanded.q)

    def holds(self) -> set[str]:
        return {h.name for h in self.state.holds.active}

    def safety(self) -> list[str]:
        return [e.payload.name for e in self.events if isinstance(e.payload, SafetyActed)]

    def check_limits(self) -> None:
        """Every cycle so far: joints within range, |q̇| ≤ VMAX, |q̈| ≤ AMAX (1e-9 relative)."""
        for commanded, _ in self.cycles:
            assert np.all(commanded.q >= self.arm.q_min_rad - 1e-9)
            assert np.all(commanded.q <= self.arm.q_max_rad + 1e-9)
            assert np.all(np.abs(commanded.v) <= self.arm.vmax_rad_s * (1 + 1e-9))
            assert np.all(np.abs(commanded.a) <= self.arm.amax_rad_s2 * (1 + 1e-9))


def still(pose: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)) -> Hand:
    return lambda t: pose


def ramp(axis: int, distance: float, over_s: float = 0.5) -> Hand:
    """The hand moves ``distance`` (m or rad) along one of x y z phi theta psi, then stays."""

    def hand(t: float) -> tuple[float, ...]:
        pose = [0.0] * 6
        pose[axis] = distance * min(1.0, t / over_s)
        return tuple(pose)

    return hand


async def test_relative_mode_moves_the_tool_by_the_hand_displacement() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        assert rig.state.teleop.status == "engaged"
        start = rig.tool()
        await rig.stream(ramp(1, 0.06), 1.5)
        moved = rig.tool().position_m - start.position_m
        np.testing.assert_allclose(moved, [0.0, 0.06, 0.0], atol=1e-6)
        # orientation kept
        assert np.allclose(rig.tool().rotation, start.rotation, atol=1e-6)
        rig.check_limits()


async def test_coefdem_half_moves_the_tool_half_the_hand_distance() -> None:
    async with Rig(CoefDem=0.5) as rig:
        await rig.stream(still(), 0.1)
        start = rig.tool()
        await rig.stream(ramp(2, -0.08), 1.5)
        moved = rig.tool().position_m - start.position_m
        np.testing.assert_allclose(moved, [0.0, 0.0, -0.04], atol=1e-6)


async def test_relative_orientation_turns_the_tool_as_the_hand() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        start = rig.tool()
        await rig.stream(ramp(5, 0.3), 1.5)  # psi: 0.3 rad about the site's z
        turned = rig.tool().rotation @ start.rotation.T
        expected = np.array(
            [[math.cos(0.3), -math.sin(0.3), 0], [math.sin(0.3), math.cos(0.3), 0], [0, 0, 1]]
        )
        np.testing.assert_allclose(turned, expected, atol=1e-6)
        np.testing.assert_allclose(rig.tool().position_m, start.position_m, atol=1e-6)


async def test_absolute_mode_follows_the_absolute_pose_when_engaged_near_the_tool() -> None:
    async with Rig(ABS_POS=1, ABS_ORI=1) as rig:
        tool0 = rig.tool().to_xyz_rpy()
        near = (tool0[0] + 0.01, *tool0[1:])
        await rig.stream(still(near), 0.05)
        assert rig.state.teleop.status == "engaged"
        goal = (tool0[0] - 0.05, tool0[1] + 0.05, *tool0[2:])
        await rig.stream(
            lambda t: tuple(n + (g - n) * min(1, t / 0.5) for n, g in zip(near, goal, strict=True)),
            1.5,
        )
        np.testing.assert_allclose(rig.tool().position_m, goal[:3], atol=1e-6)
        rig.check_limits()


async def test_absolute_engagement_far_from_the_tool_is_refused() -> None:
    async with Rig(ABS_POS=1, ABS_ORI=1) as rig:
        q0 = rig.motion.commanded.q.copy()
        tool0 = rig.tool().to_xyz_rpy()
        far = (tool0[0] - 0.2, *tool0[1:])
        await rig.stream(still(far), 0.5)
        assert not rig.teleop.engaged
        assert rig.state.teleop.status == "holding"
        assert "bring the tracker to the tool" in rig.state.teleop.detail
        assert JUMP in rig.holds()
        np.testing.assert_array_equal(rig.motion.commanded.q, q0)
        # the operator brings the tracker to the tool: engagement, the hold clears
        await rig.stream(still((tool0[0] + 0.01, *tool0[1:])), 0.1)
        assert rig.teleop.engaged and JUMP not in rig.holds()


async def test_susp_holds_the_arm_and_resuming_never_jumps() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        await rig.stream(ramp(0, -0.05, over_s=0.3), 0.2)  # mid-motion
        rig.state.set_params({"Susp": 1}, "test")
        assert rig.state.teleop.status == "suspended"
        await rig.stream(ramp(0, -0.15, over_s=0.3), 1.0)  # hand keeps moving: ignored
        assert rig.motion.mode == Mode.HOLD
        rest = rig.tool()
        rig.state.set_params({"Susp": 0}, "test")
        n = len(rig.cycles)
        await rig.stream(still((-0.15, 0, 0, 0, 0, 0)), 0.3)  # hand still, at its new place
        assert rig.teleop.engaged
        np.testing.assert_allclose(rig.tool().position_m, rest.position_m, atol=1e-9)
        assert all(np.all(c.v == 0.0) for c, _ in rig.cycles[n:])
        # and it follows the displacement since re-engagement
        await rig.stream(lambda t: (-0.15, 0.04 * min(1, t / 0.3), 0, 0, 0, 0), 1.0)
        np.testing.assert_allclose(rig.tool().position_m - rest.position_m, [0, 0.04, 0], atol=1e-6)
        rig.check_limits()


@pytest.mark.parametrize("retard", [0.5])
async def test_retard_delays_motion_by_retard_within_one_control_period(retard: float) -> None:
    async with Rig(Retard=retard) as rig:
        await rig.stream(still(), retard + 0.2)
        assert rig.teleop.engaged
        q_rest = rig.motion.commanded.q.copy()
        t_step = rig.clock.now() + 2.0 / RATE_HZ  # arrival of the first moving sample (t > 0)
        await rig.stream(ramp(1, 0.03, over_s=0.2), retard + 0.1)
        # the console's two poses: the live one is ahead of the delayed one
        assert rig.teleop.live_pose.position_m[1] == pytest.approx(0.03)
        assert rig.teleop.delayed_pose.position_m[1] < 0.03 - 0.005
        await rig.stream(still((0, 0.03, 0, 0, 0, 0)), 0.2)
        moving = [c.t for c, _ in rig.cycles if np.max(np.abs(c.q - q_rest)) > 1e-12]
        delay = moving[0] - t_step
        period = rig.arm.control_period_s
        assert retard - 1e-9 <= delay <= retard + period + 1e-9


async def test_changing_retard_while_following_never_jumps_or_bursts() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        hand = lambda t: (0.0, 0.05 * math.sin(t * 2.0), 0.0, 0.0, 0.0, 0.0)  # noqa: E731
        await rig.stream(hand, 0.5)
        rig.state.set_params({"Retard": 0.3}, "test")
        await rig.stream(lambda t: hand(t + 0.5), 0.8)
        rig.state.set_params({"Retard": 0.0}, "test")  # 0.3 s of samples pending at once
        before = rig.tool().position_m
        n = len(rig.cycles)
        await rig.stream(lambda t: hand(t + 1.3), 0.05)
        assert rig.teleop.engaged
        step = max(np.linalg.norm(rig.model.fk(c.q).position_m - before) for c, _ in rig.cycles[n:])
        assert step < 0.01  # the tool carries on from where it was
        assert rig.teleop.counters.jumps == 0
        rig.check_limits()


async def test_watchdog_holds_when_samples_stop_and_reengages_without_a_jump() -> None:
    settings = TeleopSettings(watchdog_s=0.1)
    async with Rig(settings) as rig:
        await rig.stream(still(), 0.1)
        await rig.stream(ramp(1, 0.05, over_s=0.3), 0.2)
        t_last = rig.clock.now()
        assert await rig.clock.run_until(lambda: WATCHDOG in rig.holds(), timeout=0.5)
        assert rig.clock.now() - t_last <= 0.1 + rig.arm.control_period_s + 1e-9
        assert rig.state.teleop.status == "holding"
        assert "watchdog" in rig.safety()
        assert await rig.clock.run_until(lambda: rig.motion.mode == Mode.HOLD, timeout=1.0)
        rest = rig.tool()
        await rig.stream(still((0, 0.2, 0, 0, 0, 0)), 0.2)  # samples return, hand elsewhere
        assert rig.teleop.engaged and WATCHDOG not in rig.holds()
        np.testing.assert_allclose(rig.tool().position_m, rest.position_m, atol=1e-9)
        rig.check_limits()


async def test_a_spike_sample_is_rejected_and_the_arm_reengages() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        start = rig.tool()
        rig.send((0.0, 0.3, 0.0, 0.0, 0.0, 0.0))  # a 30 cm spike (limit 5 cm)
        assert rig.teleop.counters.jumps == 1
        assert JUMP in rig.holds() and "jump" in rig.safety()
        await rig.stream(still(), 0.5)
        assert rig.teleop.engaged and JUMP not in rig.holds()
        worst = max(
            np.linalg.norm(rig.model.fk(c.q).position_m - start.position_m) for c, _ in rig.cycles
        )
        assert worst < 1e-9  # the arm never went towards the spike


async def test_a_target_outside_the_workspace_stops_the_flange_at_its_edge() -> None:
    arm = ArmSettings(start_pose_deg=START_DEG)
    x0 = ArmModel(arm).flange_pose(arm.start_pose_rad).position_m[0]
    settings = TeleopSettings(workspace_max_m=(x0 + 0.03, 0.95, 0.95), workspace_guard_m=0.005)
    async with Rig(settings) as rig:
        await rig.stream(still(), 0.1)
        await rig.stream(ramp(0, 0.12, over_s=0.6), 1.5)
        xs = [rig.model.flange_pose(c.q).position_m[0] for c, _ in rig.cycles]
        assert max(xs) <= x0 + 0.03
        # it comes to the guarded edge (braking-distance aware: it may creep the last mm)
        assert x0 + 0.025 - 0.002 <= xs[-1] <= x0 + 0.025 + 1e-9
        assert WORKSPACE in rig.holds()
        assert "x max" in rig.state.holds.get(WORKSPACE).reason
        await rig.stream(
            lambda t: (0.12 * max(0.0, 1 - t / 0.6), 0, 0, 0, 0, 0), 0.8
        )  # back inside
        assert WORKSPACE not in rig.holds()


async def test_turning_through_the_wrist_singularity_slows_then_halts_within_vmax() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        statuses: list[str] = []
        rig.bus.subscribe(lambda e: statuses.append(e.payload.status), {TeleopStatusChanged})
        # turn the hand about the site's y axis by -120°: J5 (at 90°) would pass through 0
        await rig.stream(ramp(4, math.radians(-120), over_s=1.5), 2.5)
        assert "slowed" in statuses and "halted" in statuses
        assert SINGULARITY in rig.holds() and "singularity" in rig.safety()
        j5 = [abs(math.degrees(rig.model.to_model(c.q)[4])) for c, _ in rig.cycles]
        assert min(j5) > rig.arm.wrist_singular_deg
        assert (
            max(rig.model.condition_number(c.q) for c, _ in rig.cycles) < rig.arm.singular_halt_cond
        )
        rig.check_limits()
        j5_halted = j5[-1]
        # turning back leaves the singularity: the hold clears, the arm follows again
        back = math.radians(-120)
        await rig.stream(lambda t: (0, 0, 0, 0, back * max(0.0, 1 - t), 0), 1.5)
        assert SINGULARITY not in rig.holds()
        assert math.degrees(rig.model.to_model(rig.motion.commanded.q)[4]) > j5_halted + 20.0
        rig.check_limits()


async def test_engagement_is_refused_at_a_singular_pose() -> None:
    rig = Rig()
    rig.arm = ArmSettings(start_pose_deg=(0.0, 0.0, 0.0, 0.0, 0.5, 0.0))  # J5 = 0.5°
    rig.model = ArmModel(rig.arm)
    rig.robot = SimulatedArm(rig.arm, rig.clock)
    rig.motion = MotionController(rig.arm, rig.model, rig.robot, rig.clock)
    rig.teleop = Teleoperation(
        state=rig.state,
        motion=rig.motion,
        model=rig.model,
        settings=TeleopSettings(),
        clock=rig.clock,
    )
    async with rig:
        await rig.stream(still(), 0.3)
        assert not rig.teleop.engaged
        assert SINGULARITY in rig.holds()
        assert "wrist singular" in rig.state.teleop.detail


async def test_site_switch_reengages_on_the_new_site_only() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        rig.state.set_params({"SiteM": 1}, "test")
        assert not rig.teleop.engaged and rig.state.teleop.status == "waiting"
        await rig.stream(ramp(1, 0.2), 0.3, site=0)  # the old site is ignored
        assert not rig.teleop.engaged
        rest = rig.tool()
        rig.teleop.on_connection(1, True)
        await rig.stream(still((0.5, 0.5, 0.5, 0, 0, 0)), 0.3, site=1)
        assert rig.teleop.engaged
        np.testing.assert_allclose(rig.tool().position_m, rest.position_m, atol=1e-9)
        rig.state.set_params({"SiteM": 3}, "test")
        assert rig.state.teleop.status == "idle"


async def test_robot_off_the_pipeline_computes_but_the_arm_holds() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        rig.state.set_params({"RobotRX90": 0}, "test")
        rig.motion.drive_enabled = False  # what the daemon's reconcile does
        q_measured = rig.motion.measured.q.copy()
        await rig.stream(ramp(1, 0.05), 1.0)
        assert np.max(np.abs(rig.motion.commanded.q - q_measured)) > 0.01  # commanded follows
        np.testing.assert_array_equal(rig.motion.measured.q, q_measured)  # the arm holds
        # RobotRX90 back to 1: engage again from the measured joints, no catch-up move
        rig.state.set_params({"RobotRX90": 1}, "test")
        rig.motion.drive_enabled = True
        await rig.stream(still((0, 0.05, 0, 0, 0, 0)), 0.5)
        assert rig.teleop.engaged
        np.testing.assert_allclose(rig.motion.commanded.q, q_measured, atol=1e-9)


async def test_a_latched_hold_stops_teleoperation_until_cleared() -> None:
    async with Rig() as rig:
        await rig.stream(still(), 0.1)
        rig.state.add_hold(OPERATOR_STOP, "latched", "stop from the console")
        await rig.stream(ramp(1, 0.05), 0.5)
        assert not rig.teleop.engaged and rig.state.teleop.status == "holding"
        rest = rig.tool()
        rig.state.set_params({"Susp": 1}, "test")
        rig.state.set_params({"Susp": 0}, "test")  # a 10 line cannot move the arm
        await rig.stream(ramp(1, 0.1), 0.3)
        np.testing.assert_allclose(rig.tool().position_m, rest.position_m, atol=1e-9)
        rig.state.clear_latched("test")
        await rig.stream(still((0, 0.1, 0, 0, 0, 0)), 0.3)
        assert rig.teleop.engaged


async def test_engaging_brings_a_running_move_order_to_a_stop_first() -> None:
    async with Rig(SiteM=3) as rig:
        q_goal = rig.motion.commanded.q + np.radians([20, 0, 0, 0, 0, 0])
        rig.motion.start_move(q_target=q_goal, duration_s=2.0, cartesian=False)
        await rig.clock.advance(0.5)
        rig.state.set_params({"SiteM": 0}, "test")
        rig.teleop.on_connection(0, True)
        rig.send((0, 0, 0, 0, 0, 0))
        assert rig.motion.mode == Mode.STOPPING
        await rig.stream(still(), 1.0)
        assert rig.teleop.engaged
        assert np.max(np.abs(rig.motion.commanded.q - q_goal)) > 0.05  # the move did not finish
        rig.check_limits()


def test_a_joint_margin_that_leaves_no_joint_range_is_refused_at_construction() -> None:
    arm = ArmSettings(
        joint_min_deg=(-40.0, -227.5, -52.5, -270.0, -105.0, -270.0),
        joint_max_deg=(40.0, 47.5, 232.5, 270.0, 120.0, 270.0),
        start_pose_deg=START_DEG,
    )
    clock = SimulatedClock()
    model = ArmModel(arm)
    motion = MotionController(arm, model, SimulatedArm(arm, clock), clock)
    with pytest.raises(ValueError, match="leaves no joint range"):
        Teleoperation(
            state=DaemonState(EventBus(clock)),
            motion=motion,
            model=model,
            settings=TeleopSettings(joint_margin_deg=45.0),
            clock=clock,
        )


#: A small box around the start pose's flange (0.535, 0, 0.45) m, as in the property test.
SMALL_BOX = TeleopSettings(
    workspace_min_m=(0.48, -0.06, 0.38), workspace_max_m=(0.59, 0.06, 0.51), floor_z_m=0.40
)


async def test_a_target_behind_an_arm_rushing_at_a_face_never_takes_the_flange_past_it() -> None:
    # The property test's counterexample, step by step (CoefDem 2, one sample every 10 ms):
    # the hand moves the tool 39 mm towards the x-min face (the target stops at its guard),
    # the arm accelerates for it; the hand then comes back up and the clamp, with the
    # stopping distance of the speeding arm, puts the next targets behind the arm. Its
    # joints brake, overshoot and return, and the flange path bulged 1.7 mm past the face
    # — every *target* inside — before the watchdog held the silent hand.
    xs = [0.0] * 4 + [-0.0078125, -0.015625, -0.01953125] + [-0.01953125] * 13
    zs = [0.0] * 5 + [-0.0078125] * 13 + [0.0, 0.01171875]
    hand = [(x, 0.0, z, 0.0, 0.0, 0.0) for x, z in zip(xs, zs, strict=True)]
    async with Rig(SMALL_BOX, CoefDem=2.0) as rig:
        for pose in hand:
            await rig.clock.advance(1.0 / RATE_HZ)
            rig.send(pose)
        assert await rig.clock.run_until(lambda: WATCHDOG in rig.holds(), timeout=0.5)
        assert await rig.clock.run_until(lambda: not rig.motion.commanded.v.any(), timeout=2.0)
        box = rig.teleop.workspace
        outside = [
            rig.model.flange_pose(c.q).position_m
            for c, _ in rig.cycles
            if not box.contains(rig.model.flange_pose(c.q).position_m, tol_m=1e-9)
        ]
        assert not outside, f"{len(outside)} cycles outside, first at {outside[0]}"
        # The refused target was said so: a safety event and the status, naming the face.
        notes = [e.payload for e in rig.events if isinstance(e.payload, SafetyActed)]
        assert any(n.name == WORKSPACE_PATH and "(x min)" in n.detail for n in notes)
        statuses = [
            e.payload.detail for e in rig.events if isinstance(e.payload, TeleopStatusChanged)
        ]
        assert any("x min" in d and "would cross" in d for d in statuses), statuses
        assert rig.teleop.counters.kept_inside >= 1
        rig.check_limits()
