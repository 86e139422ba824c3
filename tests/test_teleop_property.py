"""Property: whatever the tracker does and whatever the operator switches, at every control
cycle the joints are within range, |q̇| ≤ VMAX, |q̈| ≤ AMAX and the flange is inside the
workspace. Real model, real Ruckig, simulated arm and clock."""

from __future__ import annotations

import asyncio

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import ArmModel
from rx90tui.arm.motion import MotionController
from rx90tui.arm.settings import ArmSettings
from rx90tui.robots.sim import SimulatedArm
from rx90tui.clock import SimulatedClock
from rx90tui.core.events import EventBus
from rx90tui.core.state import DaemonState
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.teleop.pipeline import Teleoperation
from rx90tui.teleop.safety import Workspace
from rx90tui.teleop.settings import TeleopSettings

ARM = ArmSettings(start_pose_deg=(0.0, 0.0, 0.0, 0.0, 90.0, 0.0))
MODEL = ArmModel(ARM)
# A box around the start pose's flange (0.535, 0, 0.45) m, small enough for the streams to
# press against its faces and its floor.
TELEOP = TeleopSettings(
    workspace_min_m=(0.48, -0.06, 0.38), workspace_max_m=(0.59, 0.06, 0.51), floor_z_m=0.40
)
WORKSPACE = Workspace(TELEOP.workspace_min_m, TELEOP.workspace_max_m, TELEOP.floor_z_m)

step = st.tuples(*[st.floats(-0.012, 0.012)] * 3, *[st.floats(-0.05, 0.05)] * 3)
segment = st.tuples(
    st.lists(step, min_size=1, max_size=30),  # the hand's increments, one per sample
    st.sampled_from(
        [
            None,
            ("Susp", 0),
            ("Susp", 1),
            ("CoefDem", 0.5),
            ("CoefDem", 2.0),
            ("Retard", 0.0),
            ("Retard", 0.05),
            ("ABS_POS", 0),
            ("RobotRX90", 1),
            ("spike", 0),
            ("silence", 0),
        ]
    ),
)


async def run_stream(segments: list) -> None:
    clock = SimulatedClock()
    state = DaemonState(EventBus(clock))
    robot = SimulatedArm(ARM, clock)
    await robot.connect()
    motion = MotionController(ARM, MODEL, robot, clock)
    teleop = Teleoperation(state=state, motion=motion, model=MODEL, settings=TELEOP, clock=clock)
    problems: list[str] = []
    vmax, amax = ARM.vmax_rad_s * (1 + 1e-9), ARM.amax_rad_s2 * (1 + 1e-9)

    def check(commanded, measured) -> None:
        q = commanded.q
        if np.any(q < ARM.q_min_rad - 1e-9) or np.any(q > ARM.q_max_rad + 1e-9):
            problems.append(f"out of range {np.degrees(q)}")
        if np.any(np.abs(commanded.v) > vmax):
            problems.append("speed above VMAX")
        if np.any(np.abs(commanded.a) > amax):
            problems.append("acceleration above AMAX")
        if not WORKSPACE.contains(MODEL.flange_pose(q).position_m, tol_m=1e-6):
            problems.append(f"flange outside the workspace at {MODEL.flange_pose(q).position_m}")

    motion.subscribe(check)
    state.set_params({"SiteM": 0}, "test")
    tasks = [asyncio.ensure_future(motion.run()), asyncio.ensure_future(teleop.run())]
    teleop.on_connection(0, True)
    hand = np.zeros(6)
    t = 0.0
    try:
        for steps, change in segments:
            if change is not None:
                name, value = change
                if name == "spike":
                    hand[:3] += 0.3
                elif name == "silence":
                    await clock.advance(0.3)
                else:
                    state.set_params({name: value}, "test")
            for inc in steps:
                hand += np.array(inc)
                t += 0.01
                await clock.advance(0.01)
                teleop.on_sample(0, PoseSample(t, *hand), clock.now())
                if problems:
                    raise AssertionError(problems[0])
        await clock.advance(1.0)  # let everything come to rest
        assert not problems, problems[0]
        assert motion.safety_violations == 0 and robot.status == 1
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


_STILL = (0.0,) * 6


def _hand(dx: float = 0.0, dz: float = 0.0) -> tuple[float, ...]:
    return (dx, 0.0, dz, 0.0, 0.0, 0.0)


#: The counterexample hypothesis found (CoefDem 2): the hand moves the tool -x towards the x-min
#: face, then back up along it while the arm still rushes at the face, then falls silent (the
#: watchdog holds). The second target lands behind the arm: its joints brake and overshoot,
#: and the flange bulged 0.3 mm past the x-min face although every target was inside.
RUSH_AT_THE_X_MIN_FACE = [
    (
        [_STILL] * 4
        + [_hand(-0.0078125), _hand(-0.0078125, -0.0078125), _hand(-0.00390625)]
        + [_STILL] * 6,
        ("CoefDem", 2.0),
    ),
    ([_STILL] * 5 + [_hand(dz=0.0078125), _hand(dz=0.01171875)], None),
]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(segment, min_size=1, max_size=8))
@example(RUSH_AT_THE_X_MIN_FACE)
def test_every_cycle_within_range_speed_acceleration_and_workspace(segments: list) -> None:
    asyncio.run(run_stream(segments))
