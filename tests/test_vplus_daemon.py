"""The daemon drives the emulated V+ controller as it drives the simulated arm: teleoperation
from a simulated master site (as separate moves, and through the streaming program), and a
Cartesian move order (``ArtCart`` = 1) run as the controller's straight line."""

from __future__ import annotations

import numpy as np
import pytest

from rx90tui.arm.rotations import matrix_to_rpy
from rx90tui.arm.settings import ArmSettings
from rx90tui.protocols.p3_ihm import MOVE_CARTESIAN, MoveOrder
from rx90tui.sim.site_sim import SiteSimulator
from rx90tui.sim.vplus_sim import VPlusEmulator
from tests.conftest import make_config, wait_for
from tests.test_vplus_stream import assert_within

ARM = ArmSettings()


@pytest.fixture
async def emulator():
    emu = VPlusEmulator(baud=115200, powered=True, calibrated=True, power_press_s=0.05).start()
    yield emu
    emu.stop()


@pytest.fixture
async def site():
    sim = SiteSimulator("127.0.0.1", 0, rate_hz=100.0)
    await sim.start()
    yield sim
    await sim.stop()


@pytest.mark.parametrize("mode", ["stream", "moves"])
async def test_teleoperation_from_the_simulated_site_reaches_the_controller(
    emulator, site, daemon_factory, mode: str
) -> None:
    config = make_config(
        params={"SiteM": 0, "RobotRX90": 1},
        site_ports={"opto": site.bound_port},
        robot={
            "backend": "vplus",
            "device": emulator.path,
            "baud": 115200,
            "poll_period_s": 0.05,
            "stream_period_s": 0.1,
            "teleop": mode,
        },
    )
    d = await daemon_factory(config)
    assert d.state["RobotRX90"] == 0  # a real backend starts released (SPEC §6)
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 10.0, "RX90_Stat 1")
    await wait_for(lambda: d.teleop.engaged, 10.0, "teleoperation engaged")
    start = np.array(emulator.joints_deg())
    robot = d.robot
    if mode == "stream":
        await wait_for(lambda: robot.setpoints_streamed >= 20, 20.0, "setpoints streamed")
        assert emulator.stream_setpoints, "the program received no setpoint"
        assert_within(robot.sent_setpoints)
    else:
        moves = emulator.moves_started
        await wait_for(lambda: emulator.moves_started >= moves + 5, 20.0, "teleop moves")
    await wait_for(
        lambda: np.max(np.abs(np.array(emulator.joints_deg()) - start)) > 0.5,
        20.0,
        "the emulated arm following the hand",
    )
    # the measured joints (telemetry's and the recording's source) follow the controller's
    await wait_for(
        lambda: np.max(np.abs(np.degrees(d.motion.measured.q) - emulator.joints_deg())) < 2.0,
        5.0,
        "the measure following the emulated arm",
    )
    assert d.robot.status == 1 and not d.state.latched


async def test_a_cartesian_move_order_is_the_controllers_straight_line(
    emulator, daemon_factory
) -> None:
    config = make_config(
        params={"SiteM": 3, "ArtCart": 1},
        robot={"backend": "vplus", "device": emulator.path, "poll_period_s": 0.05},
        arm={"max_move_duration_s": 60.0},
    )
    d = await daemon_factory(config)
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 10.0, "RX90_Stat 1")
    here = d.model.fk(d.motion.measured.q)
    goal = here.position_m + np.array([0.05, -0.03, 0.02])
    rpy = matrix_to_rpy(here.rotation)
    # the connection's last command is "speed N" (after the calibration probe's joint move);
    # the emulator's thread may record it a moment after the link has the reply
    await wait_for(
        lambda: any(c.startswith("speed ") for c in emulator.commands), 5.0, "the speed command"
    )
    before = max(i for i, c in enumerate(emulator.commands) if c.startswith("speed ")) + 1
    d.handle_move_order(MoveOrder(MOVE_CARTESIAN, (*goal, *rpy), 2.0), "test")
    await wait_for(
        lambda: "do moves rxp" in emulator.commands[before:], 10.0, "the straight-line move"
    )
    assert any(c.startswith("do set rxp = trans(") for c in emulator.commands[before:])
    assert not any(c.startswith("do move ") for c in emulator.commands[before:])

    def tool_mm() -> np.ndarray:
        q = np.radians(emulator.joints_deg())
        return d.model.fk(q).position_m * 1000.0

    await wait_for(
        lambda: np.max(np.abs(tool_mm() - goal * 1000.0)) < 0.5, 20.0, "the tool at the goal"
    )
