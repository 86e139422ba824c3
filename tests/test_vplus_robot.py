"""The V+ backend against the controller emulator over a real pseudo-terminal, alone and inside
the daemon: boot from every starting state, power on request only, move orders, faults, stop."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rx90tui.arm.model import ArmModel
from rx90tui.arm.robot import MoveRefused, MoveRequest, MoveResultKind
from rx90tui.arm.settings import ArmSettings
from rx90tui.clock import MonotonicClock
from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder
from rx90tui.robots.settings import RobotSettings
from rx90tui.robots.vplus import RobotLinkError, VPlusRobot
from rx90tui.sim.vplus_sim import VPlusEmulator
from tests.conftest import make_config, wait_for


def robot_for(emu: VPlusEmulator, **settings) -> tuple[VPlusRobot, list[tuple[str, str]]]:
    said: list[tuple[str, str]] = []
    arm = ArmSettings()
    robot = VPlusRobot(
        RobotSettings(backend="vplus", device=emu.path, poll_period_s=0.05, **settings),
        arm,
        ArmModel(arm),
        MonotonicClock(),
        report=lambda level, text: said.append((level, text)),
    )
    return robot, said


@pytest.mark.parametrize(
    ("powered", "calibrated", "calibrates"),
    [(False, False, True), (True, False, True), (True, True, False)],
)
async def test_connect_works_the_first_time_from_every_starting_state(
    emulator_factory, powered: bool, calibrated: bool, calibrates: bool
) -> None:
    emu = emulator_factory(powered=powered, calibrated=calibrated)
    robot, said = robot_for(emu, speed_percent=25.0)
    await robot.connect()
    try:
        assert robot.status == 1
        assert emu.powered and emu.calibrated and emu.speed_percent == 25.0
        assert ("calibrate" in emu.commands) is calibrates
        assert emu.commands.count("en po") == 1
        assert any("HIGH POWER" in text for _, text in said) is not powered
        np.testing.assert_allclose(np.degrees(robot.measured().q), emu.joints_deg(), atol=1e-3)
    finally:
        await robot.disconnect()
    assert robot.status == 0 and not emu.powered


async def test_a_silent_controller_fails_connect_with_a_clear_error(emulator_factory) -> None:
    emu = emulator_factory()
    emu.silent = True
    robot, said = robot_for(emu, command_timeout_s=0.2, wake_tries=2)
    with pytest.raises(RobotLinkError, match="no prompt"):
        await robot.connect()
    assert robot.status == -1 and "no prompt" in (robot.fault or "")


async def test_silence_while_running_is_a_fault_and_the_estop_is_reported(emulator_factory):
    emu = emulator_factory(powered=True, calibrated=True)
    robot, said = robot_for(emu)
    await robot.connect()  # (on the default timeout: a loaded machine's boot replies take time)
    robot.settings = dataclasses.replace(robot.settings, command_timeout_s=1.0)  # fault sooner
    emu.silent = True  # the controller stops answering the `where` polls
    await wait_for(lambda: robot.status == -1, 5.0, "a fault after silence")
    assert "no reply" in (robot.fault or "")
    await robot.disconnect()

    emu2 = emulator_factory(powered=True, calibrated=True)
    robot2, said2 = robot_for(emu2)
    await robot2.connect()
    emu2.estop()
    await wait_for(lambda: robot2.status == -1, 5.0, "a fault after the E-stop message")
    assert "E-STOP" in (robot2.fault or "")
    await robot2.disconnect()


async def test_the_cable_dropped_mid_command_is_a_fault(emulator_factory) -> None:
    emu = emulator_factory(powered=True, calibrated=True)
    # the default timeout: the cable's EIO is the fault (at once), not a reply's timeout
    robot, _ = robot_for(emu)
    await robot.connect()
    emu.drop_cable()
    await wait_for(lambda: robot.status == -1, 5.0, "a fault after the cable is dropped")
    await robot.disconnect()
    assert robot.status == 0


async def test_an_error_reply_to_a_move_is_a_fault_with_the_controllers_text(
    emulator_factory,
) -> None:
    narrow = ArmSettings(joint_max_deg=(10.0, 47.5, 232.5, 270.0, 120.0, 270.0))
    emu = emulator_factory(powered=True, calibrated=True, arm=narrow)
    robot, said = robot_for(emu)
    await robot.connect()
    target = np.radians([20.0, -60.0, 135.0, 0.0, 60.0, 0.0])  # within ours, not within its
    robot.move_order(MoveRequest(7, target, False, np.radians([20.0, 30.0, 45.0, 0, 60, 0])))
    await wait_for(lambda: robot.status == -1, 5.0, "the refused move is a fault")
    assert "*Location out of range*" in (robot.fault or "")
    (result,) = robot.take_move_results()
    assert result.move_id == 7 and result.kind is MoveResultKind.REFUSED
    with pytest.raises(MoveRefused):  # nothing more moves until the link is booted again
        robot.move_order(MoveRequest(8, target, False, np.zeros(6)))
    await robot.disconnect()


# --- inside the daemon ------------------------------------------------------------------
def vplus_config(emu: VPlusEmulator, **params):
    return make_config(
        params={"SiteM": 3, "RobotRX90": 1, **params},
        robot={"backend": "vplus", "device": emu.path, "poll_period_s": 0.05},
        arm={"max_move_duration_s": 60.0},
    )


async def test_the_daemon_powers_the_arm_only_on_request_and_moves_it(
    emulator_factory, daemon_factory
) -> None:
    emu = emulator_factory(powered=False, calibrated=False)
    d = await daemon_factory(vplus_config(emu))
    # the configuration asks RobotRX90=1; on a real backend it starts at 0 (SPEC §6)
    assert d.state["RobotRX90"] == 0
    await d.reconcile()
    assert not emu.powered and "en po" not in emu.commands
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 10.0, "RX90_Stat 1")
    assert emu.powered and emu.calibrated

    target_deg = [10.0, -55.0, 130.0, 5.0, 55.0, 5.0]
    d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(np.radians(target_deg)), 0.5), "test")
    await wait_for(
        lambda: np.max(np.abs(np.array(emu.joints_deg()) - target_deg)) < 1e-3,
        20.0,
        "the emulated arm at the target",
    )
    await wait_for(
        lambda: np.max(np.abs(np.degrees(d.motion.measured.q) - target_deg)) < 1e-3,
        5.0,
        "the measured joints (telemetry's source) at the target",
    )
    d.state.set_params({"RobotRX90": 0}, "test")
    await wait_for(lambda: not emu.powered, 10.0, "power off on release")
    await wait_for(lambda: d.state["RX90_Stat"] == 0, 10.0, "RX90_Stat 0 after the release")


async def test_stop_reaches_the_controller_ahead_of_the_move(emulator_factory, daemon_factory):
    emu = emulator_factory(powered=True, calibrated=True)
    d = await daemon_factory(vplus_config(emu))
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 10.0, "RX90_Stat 1")
    target_deg = [90.0, -60.0, 135.0, 0.0, 60.0, 0.0]  # 90° of J1 at 10%: seconds of motion
    d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(np.radians(target_deg)), 0.5), "test")
    await wait_for(lambda: emu.moving, 10.0, "the controller moving")
    d.operator_stop("test")
    await wait_for(lambda: "abort" in emu.commands, 5.0, "abort sent")
    await wait_for(lambda: not emu.moving, 5.0, "the arm stopped")
    assert abs(emu.joints_deg()[0] - 90.0) > 1.0  # stopped short of the target
    assert not math.isnan(emu.joints_deg()[0])
