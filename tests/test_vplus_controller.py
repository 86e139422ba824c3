"""The V+ link as the real controller behaves (issue 17), through the real link on a pty:
``do move`` blocks until the motion is done, Ctrl-C is the only stop while it runs, one order
is one controller move whose end the controller tells, arrival is verified, a reply the link
did not expect is a refusal, the echo is tolerated, one boot at a time, a cleared fault boots
the link again."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import re
import time

import numpy as np
import pytest

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.robot import MoveRequest, MoveResultKind
from rx90tui.arm.rotations import matrix_to_rpy
from rx90tui.arm.settings import ArmSettings
from rx90tui.core.events import LogNoted, MoveReported
from rx90tui.protocols.p3_ihm import MOVE_CARTESIAN, MOVE_JOINTS, MoveOrder
from rx90tui.robots.vplus_link import CommandDropped, LinkTimeout, VPlusLink
from rx90tui.sim.vplus_sim import VPlusEmulator
from tests.conftest import make_config, wait_for, wait_until
from tests.test_console import no_idle_wait  # noqa: F401 (autouse: Pilot waits on conditions)
from tests.test_vplus_robot import robot_for

START_DEG = np.array(ArmSettings().start_pose_deg, dtype=float)


def request(move_id: int | None, target_deg, start_deg=START_DEG, cartesian=False) -> MoveRequest:
    target = np.radians(np.asarray(target_deg, dtype=float))
    return MoveRequest(move_id, target, cartesian, np.abs(target - np.radians(start_deg)))


def away(d_j1: float) -> list[float]:
    q = START_DEG.copy()
    q[0] += d_j1
    return q.tolist()


def assert_controllers_time(reported_s: float, emulated_s: float) -> None:
    """A move's reported duration is the emulated controller's: from the send to the prompt,
    so no shorter than the motion (the emulator's start and end are inside it), and longer
    only by the line's and the threads' delays (timed on the link's thread, not the loop's)."""
    assert emulated_s - 0.02 <= reported_s < emulated_s + 0.25, (reported_s, emulated_s)


async def results(robot, count: int = 1, timeout: float = 20.0):
    got: list = []

    def take() -> bool:
        got.extend(robot.take_move_results())
        return len(got) >= count

    await wait_for(take, timeout, f"{count} move result(s)")
    return got


def after_connect(emu: VPlusEmulator) -> int:
    """The index of the first command after the connection's (the last is ``speed N``)."""
    return max(i for i, c in enumerate(emu.commands) if c.startswith("speed ")) + 1


# --- 1. do move returns its prompt when the motion is done ----------------------------
async def test_a_move_longer_than_the_command_timeout_finishes_and_nothing_is_sent_during_it(
    emulator_factory,
) -> None:
    emu = emulator_factory(powered=True, calibrated=True)
    robot, said = robot_for(emu)
    await robot.connect()  # (on the default timeout: a loaded machine's boot replies take time)
    timeout_s = 1.0
    robot.settings = dataclasses.replace(robot.settings, command_timeout_s=timeout_s)
    try:
        first = after_connect(emu)
        robot.move_order(request(1, away(40.0)))
        await wait_for(lambda: emu.moving, 5.0, "the controller moving")
        assert robot.measure_note and "before move #1" in robot.measure_note
        # a busy event loop (blocked here) past the prompt does not lengthen the duration
        wait_until(lambda: not emu.moving, 10.0, "the motion's end")
        time.sleep(0.5)
        (result,) = await results(robot)
        assert result.kind is MoveResultKind.FINISHED and robot.status == 1
        command, started, ended = emu.move_log[-1]
        assert command == "do move #rxj" and ended is not None
        assert ended - started > 3 * timeout_s  # a 2 s timeout failed (of a 3.5 s move)
        # the outcome gives the controller's own duration (prompt minus send)
        assert_controllers_time(result.duration_s, ended - started)
        # nothing was typed at the busy terminal: no `where` arrived while it moved
        assert not [line for t, line in emu.arrivals if started < t < ended]
        assert emu.commands[first:].count("do move #rxj") == 1
        assert robot.measure_note is None
        np.testing.assert_allclose(np.degrees(robot.measured().q), away(40.0), atol=1e-3)
        deadline_lines = [t for _, t in said if "reply deadline" in t]
        assert deadline_lines and "J1 travels 40.0°" in deadline_lines[0]
    finally:
        await robot.disconnect()


# --- 3. the stop: Ctrl-C at once, then the prompt, then abort --------------------------
async def test_stop_while_a_move_runs_writes_ctrl_c_at_once_then_abort_and_where(
    emulator_factory,
) -> None:
    emu = emulator_factory(powered=True, calibrated=True)
    robot, _ = robot_for(emu)
    await robot.connect()
    try:
        first = after_connect(emu)
        robot.move_order(request(1, away(90.0)))
        await wait_for(lambda: emu.moving, 5.0, "the controller moving")
        robot.halt()
        assert robot._link.interrupts, "Ctrl-C is written by halt() itself, not queued"
        (result,) = await results(robot)
        assert result.kind is MoveResultKind.STOPPED and robot.status == 1
        assert emu.interrupts == 1 and not emu.moving
        later = emu.commands[first:]
        assert later[later.index("do move #rxj") + 1] == "abort"  # abort after the prompt
        stopped = emu.joints_deg()
        assert abs(stopped[0] - away(90.0)[0]) > 1.0  # short of the target
        np.testing.assert_allclose(np.degrees(robot.measured().q), stopped, atol=1e-3)
        assert later.count("do move #rxj") == 1  # nothing replayed
        with pytest.raises(Exception, match="stopped"):
            robot.move_order(request(2, away(10.0), stopped))  # halted until resume()
    finally:
        await robot.disconnect()


async def test_a_newer_order_preempts_the_running_one_and_each_order_is_one_move(
    emulator_factory,
) -> None:
    emu = emulator_factory(powered=True, calibrated=True)
    robot, _ = robot_for(emu)
    await robot.connect()
    try:
        first = after_connect(emu)
        robot.move_order(request(1, away(90.0)))
        await wait_for(lambda: emu.moving, 5.0, "the first move running")
        robot.move_order(request(2, away(-10.0)))
        got = await results(robot, 2)
        assert [(r.move_id, r.kind) for r in got] == [
            (1, MoveResultKind.PREEMPTED),
            (2, MoveResultKind.FINISHED),
        ]
        assert emu.interrupts == 1
        assert emu.commands[first:].count("do move #rxj") == 2
        np.testing.assert_allclose(emu.joints_deg(), away(-10.0), atol=1e-3)
    finally:
        await robot.disconnect()


async def test_queued_motion_is_never_written_after_a_stop_or_a_cancelled_await(
    emulator_factory,
) -> None:
    emu = emulator_factory(powered=True, calibrated=True)
    link = VPlusLink(emu.path, 115200)
    await asyncio.get_running_loop().run_in_executor(None, link.open)
    try:
        await link.run("", timeout_s=2.0)
        (await link.run("speed 20", timeout_s=2.0))
        await link.run("do set #rxj = #PPOINT(60,-60,135,0,60,0)", timeout_s=2.0)
        moving = asyncio.ensure_future(link.run("do move #rxj", timeout_s=30.0, droppable=True))
        await wait_for(lambda: emu.moving, 5.0, "the move running")
        queued = asyncio.ensure_future(
            link.run("do set #rxj = #PPOINT(0,0,0,0,0,0)", timeout_s=2.0, droppable=True)
        )
        cancelled = asyncio.ensure_future(
            link.run("do set #zzz = #PPOINT(1,1,1,1,1,1)", timeout_s=2.0)
        )
        await wait_for(lambda: len(link._jobs) == 2, 5.0, "both commands queued")
        cancelled.cancel()
        assert link.interrupt()
        # The loop does not run again until the link's thread has ended the move and reached
        # the cancelled command: a command is abandoned when its task is cancelled, not when
        # the task next runs (on a loaded machine the thread gets there first).
        wait_until(  # (blocking: the loop does not run meanwhile)
            lambda: not link._jobs and link._taken is None and link._current is None,
            10.0,
            "the link's thread past the cancelled command",
        )
        with pytest.raises(CommandDropped):
            await queued
        reply = await moving
        assert reply.interrupted and not emu.moving
        with pytest.raises(asyncio.CancelledError):
            await cancelled
        await link.run("where", timeout_s=2.0)  # the link goes on
        assert not any("PPOINT(0,0,0" in c or "#zzz" in c for c in emu.commands)
        assert not link.interrupt()  # nothing in flight: no Ctrl-C
    finally:
        await asyncio.get_running_loop().run_in_executor(None, link.close)


async def test_a_reply_timeout_says_its_deadline_in_three_figures(emulator_factory) -> None:
    """A move's deadline is computed (7.0562 s, say): the fault reads "7.06 s", as an
    operator reads it, not every digit of the float."""
    emu = emulator_factory(powered=True, calibrated=True)
    emu.silent = True
    link = VPlusLink(emu.path, 115200)
    await asyncio.get_running_loop().run_in_executor(None, link.open)
    try:
        with pytest.raises(LinkTimeout, match=r"no reply within 0\.123 s \(got"):
            await link.run("where", timeout_s=0.123456)
    finally:
        await asyncio.get_running_loop().run_in_executor(None, link.close)


# --- 5. arrival verified; an answer that is not the echo is a refusal ------------------
class _ShortController(VPlusEmulator):
    """A controller whose J1 ends 1° short of every target (a position error)."""

    def _queue_move(self, q_to: np.ndarray) -> str | None:
        q = np.array(q_to, dtype=float)
        q[0] -= 1.0
        return super()._queue_move(q)


async def test_a_move_the_controller_does_not_reach_is_a_fault_not_a_finish() -> None:
    emu = _ShortController(baud=115200, powered=True, calibrated=True).start()
    try:
        robot, _ = robot_for(emu)
        await robot.connect()
        robot.move_order(request(1, away(20.0)))
        (result,) = await results(robot)
        assert result.kind is MoveResultKind.NOT_REACHED
        assert robot.status == -1 and "not reached" in (robot.fault or "")
        assert "J1 1.000°" in (robot.fault or "")
        await robot.disconnect()
    finally:
        emu.stop()


async def test_text_without_a_star_in_reply_to_a_move_is_a_refusal(
    emulator_factory,
) -> None:
    emu = emulator_factory(powered=True, calibrated=True)
    robot, said = robot_for(emu)
    await robot.connect()
    emu.misread = True  # from now on it misreads `do set` (answers text, no `*`)
    robot.move_order(request(1, away(20.0)))
    (result,) = await results(robot)
    assert result.kind is MoveResultKind.REFUSED
    assert robot.status == -1 and "not understood" in (robot.fault or "")
    assert any(level == "warning" and "taken as a refusal" in text for level, text in said)
    assert not emu.moving and "do move #rxj" not in emu.commands[after_connect(emu) :]
    await robot.disconnect()


# --- 6. echo tolerated, not required; CR LF or LF ---------------------------------------
@pytest.mark.parametrize(("echo", "eol"), [(True, "\r\n"), (False, "\r\n"), (False, "\n")])
async def test_the_link_works_with_and_without_echo_and_either_line_end(
    emulator_factory,
    echo: bool,
    eol: str,
) -> None:
    emu = emulator_factory(powered=False, calibrated=False, echo=echo, line_ending=eol)
    robot, _ = robot_for(emu)
    await robot.connect()
    try:
        assert robot.status == 1 and emu.powered and emu.calibrated
        robot.move_order(request(1, away(5.0)))
        (result,) = await results(robot)
        assert result.kind is MoveResultKind.FINISHED
        np.testing.assert_allclose(np.degrees(robot.measured().q), away(5.0), atol=1e-3)
    finally:
        await robot.disconnect()


async def test_a_silent_controller_gives_a_hold_reason_that_names_what_failed(
    emulator_factory,
) -> None:
    emu = emulator_factory(powered=True, calibrated=True, echo=False)
    robot, _ = robot_for(emu)
    await robot.connect()  # (on the default timeout: a loaded machine's boot replies take time)
    robot.settings = dataclasses.replace(robot.settings, command_timeout_s=1.0)  # fault sooner
    emu.silent = True
    await wait_for(lambda: robot.status == -1, 5.0, "a fault")
    assert "no reply within 1 s" in (robot.fault or "") and "where" in (robot.fault or "")
    await robot.disconnect()


# --- 8. the controller's tool is the model's -----------------------------------------
async def test_the_tool_is_set_at_connect_and_a_straight_line_ends_at_the_pose(
    emulator_factory,
) -> None:
    arm = ArmSettings(tool_xyz_m=(0.0, 0.0, 0.15), tool_rpy_rad=(0.0, math.radians(30), 0.0))
    emu = emulator_factory(powered=True, calibrated=True, arm=arm)
    robot, _ = robot_for(emu)
    robot._arm = arm  # the backend sets the tool of its [arm]
    model = ArmModel(arm)
    robot._model = model
    await robot.connect()
    try:
        assert emu.tool_values[2] == pytest.approx(150.0)
        assert any(c.startswith("tool rxtool") for c in emu.commands)
        target = np.radians(away(15.0))
        robot.move_order(MoveRequest(1, target, True, np.radians([15.0, 1, 1, 1, 1, 1])))
        (result,) = await results(robot)
        assert result.kind is MoveResultKind.FINISHED
        want = model.fk(target)
        got = emu.tool_pose()
        np.testing.assert_allclose(got.position_m, want.position_m, atol=2e-5)
        np.testing.assert_allclose(got.rotation, want.rotation, atol=1e-4)
        np.testing.assert_allclose(emu.joints_deg(), np.degrees(target), atol=1e-3)
    finally:
        await robot.disconnect()


# --- inside the daemon ------------------------------------------------------------------
def vplus_config(device: str, **robot):
    return make_config(
        params={"SiteM": 3, "RobotRX90": 1},
        robot={"backend": "vplus", "device": device, "poll_period_s": 0.05, **robot},
        arm={"max_move_duration_s": 60.0},
    )


def collect(d, kinds=(MoveReported, LogNoted)) -> list:
    seen: list = []
    d.bus.subscribe(lambda e: seen.append(e.payload), set(kinds))
    return seen


async def powered_daemon(daemon_factory, device: str, **robot):
    d = await daemon_factory(vplus_config(device, **robot))
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 15.0, "RX90_Stat 1")
    return d


async def test_one_boot_while_parameters_change_during_a_slow_connect(
    emulator_factory,
    daemon_factory,
) -> None:
    emu = emulator_factory(powered=False, calibrated=True, power_press_s=2.0)
    d = await daemon_factory(vplus_config(emu.path))
    seen = collect(d)
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: "en po" in emu.commands, 10.0, "the boot under way")
    for i in range(5):  # each change runs a reconcile pass while the connect waits for power
        d.state.set_params({"CoefDem": 1.0 + 0.1 * (i + 1)}, "test")
        await d.reconcile()
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 15.0, "RX90_Stat 1")
    assert emu.commands.count("en po") == 1 and d.robot.boots == 1
    texts = [e.message for e in seen if isinstance(e, LogNoted)]
    assert sum(t.split(": ")[-1] == "power on" for t in texts) == 1
    assert sum(t.startswith("V+ controller ready") for t in texts) == 1
    assert not d.state.latched


async def test_a_move_order_is_finished_when_the_controller_says_so_with_its_duration(
    emulator_factory,
    daemon_factory,
) -> None:
    emu = emulator_factory(powered=True, calibrated=True)
    d = await powered_daemon(daemon_factory, emu.path)
    seen = collect(d)
    first = after_connect(emu)
    target = np.radians(away(-50.0))
    d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(target), 0.5), "test")
    (started,) = [e for e in seen if isinstance(e, MoveReported)]
    assert started.outcome == "executed" and "not tps" in (started.description or "")
    await wait_for(lambda: emu.moving, 5.0, "the controller moving")
    # past the local plan's 0.5 s the controller still moves: the move is still MOVE
    await wait_for(lambda: time.monotonic() - emu.move_log[-1][1] > 0.6, 5.0, "0.6 s of motion")
    assert emu.moving and d.motion.mode.value == "move"
    await wait_for(
        lambda: len([e for e in seen if isinstance(e, MoveReported)]) == 2, 20.0, "the move's end"
    )
    ended = [e for e in seen if isinstance(e, MoveReported)][-1]
    assert ended.outcome == "finished" and not emu.moving
    _, t0, t1 = emu.move_log[-1]
    assert ended.duration_s > 1.0  # not the plan's 0.5 s
    assert_controllers_time(ended.duration_s, t1 - t0)
    assert "controller's time" in (ended.description or "")
    assert emu.commands[first:].count("do move #rxj") == 1  # no replayed profile
    polls = emu.commands.count("where")
    await wait_for(lambda: emu.commands.count("where") >= polls + 3, 5.0, "three more polls")
    assert emu.commands[first:].count("do move #rxj") == 1
    np.testing.assert_allclose(np.degrees(d.motion.measured.q), np.degrees(target), atol=1e-3)


async def test_a_star_reply_to_a_move_latches_robot_link_and_nothing_more_moves(
    daemon_factory,
) -> None:
    narrow = ArmSettings(joint_max_deg=(10.0, 47.5, 232.5, 270.0, 120.0, 270.0))
    emu = VPlusEmulator(narrow, baud=115200, powered=True, calibrated=True).start()
    try:
        d = await powered_daemon(daemon_factory, emu.path)
        seen = collect(d)
        target = np.radians([20.0, -60.0, 135.0, 0.0, 60.0, 0.0])  # beyond the controller's J1
        d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(target), 1.0), "test")
        await wait_for(
            lambda: any(h.name == "robot_link" for h in d.state.holds.latched),
            10.0,
            "robot_link latched",
        )
        hold = next(h for h in d.state.holds.latched if h.name == "robot_link")
        assert "*Location out of range*" in hold.reason
        await wait_for(lambda: d.state["RX90_Stat"] == -1, 5.0, "RX90_Stat -1")
        ends = [e for e in seen if isinstance(e, MoveReported) and e.outcome != "executed"]
        await wait_for(
            lambda: any(e.outcome == "aborted" for e in seen if isinstance(e, MoveReported)),
            5.0,
            "the move aborted",
        )
        assert not any(e.outcome == "finished" for e in ends)
        moves = emu.moves_started
        for _ in range(3):
            d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(np.radians(away(1.0))), 1.0), "t")
        assert [e.outcome for e in seen if isinstance(e, MoveReported)][-3:] == ["rejected"] * 3
        assert emu.moves_started == moves
    finally:
        emu.stop()


async def test_a_link_failure_during_a_move_aborts_it_at_once(
    emulator_factory,
    daemon_factory,
) -> None:
    emu = emulator_factory(powered=True, calibrated=True)
    d = await powered_daemon(daemon_factory, emu.path)  # (the cable's EIO ends it, not a timeout)
    seen = collect(d)
    d.handle_move_order(MoveOrder(MOVE_JOINTS, tuple(np.radians(away(90.0))), 3.0), "test")
    await wait_for(lambda: emu.moving, 5.0, "the controller moving")
    emu.drop_cable()
    # the end's report (it reaches the loop a moment after the control thread's mode changes)
    await wait_for(
        lambda: any(isinstance(e, MoveReported) and e.outcome != "executed" for e in seen),
        10.0,
        "the move's end",
    )
    assert d.motion.mode.value == "hold"
    ends = [e for e in seen if isinstance(e, MoveReported) and e.outcome != "executed"]
    assert [e.outcome for e in ends] == ["aborted"]
    assert "aborted by the fault" in (ends[0].description or "")
    await wait_for(
        lambda: any(h.name == "robot_link" for h in d.state.holds.latched),
        5.0,
        "robot_link latched",
    )


async def test_clearing_robot_link_boots_the_link_again_on_the_same_name(
    tmp_path, daemon_factory
) -> None:
    link = tmp_path / "rx90"
    emu = VPlusEmulator(baud=115200, powered=True, calibrated=True).start()
    os.symlink(emu.path, link)
    emu2 = None
    try:
        d = await powered_daemon(daemon_factory, str(link))  # (the cable's EIO, not a timeout)
        seen = collect(d)
        emu.drop_cable()
        await wait_for(
            lambda: any(h.name == "robot_link" for h in d.state.holds.latched),
            10.0,
            "robot_link latched",
        )
        emu2 = VPlusEmulator(baud=115200, powered=True, calibrated=True).start()
        os.unlink(link)
        os.symlink(emu2.path, link)
        d.clear_holds("test")  # F10, with RobotRX90 = 1: reopen the port and boot
        await wait_for(lambda: d.state["RX90_Stat"] == 1, 15.0, "RX90_Stat 1 again")
        assert d.robot.boots == 2 and "en po" in emu2.commands
        texts = [e.message for e in seen if isinstance(e, LogNoted)]
        assert any("opening" in t for t in texts)
        assert not any(h.name == "robot_link" for h in d.state.holds.latched)
    finally:
        emu.stop()
        if emu2 is not None:
            emu2.stop()


async def test_a_cartesian_order_with_a_tool_ends_at_the_ordered_pose(
    emulator_factory,
    daemon_factory,
) -> None:
    tool = {"tool_xyz_m": [0.0, 0.0, 0.12], "tool_rpy_rad": [0.0, math.radians(20), 0.0]}
    arm = ArmSettings(tool_xyz_m=(0.0, 0.0, 0.12), tool_rpy_rad=(0.0, math.radians(20), 0.0))
    emu = emulator_factory(powered=True, calibrated=True, arm=arm)
    config = make_config(
        params={"SiteM": 3, "RobotRX90": 1, "ArtCart": 1},
        robot={"backend": "vplus", "device": emu.path, "poll_period_s": 0.05},
        arm={"max_move_duration_s": 60.0, **tool},
    )
    d = await daemon_factory(config)
    d.state.set_params({"RobotRX90": 1}, "test")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 15.0, "RX90_Stat 1")
    here = d.model.fk(d.motion.measured.q)
    goal = Pose(here.position_m + np.array([0.04, 0.03, -0.02]), here.rotation)
    d.handle_move_order(
        MoveOrder(MOVE_CARTESIAN, (*goal.position_m, *matrix_to_rpy(goal.rotation)), 1.0), "test"
    )
    await wait_for(lambda: d.motion.mode.value == "hold" and not emu.moving, 20.0, "done")
    got = emu.tool_pose()
    np.testing.assert_allclose(got.position_m, goal.position_m, atol=5e-5)
    np.testing.assert_allclose(got.rotation, goal.rotation, atol=1e-4)


# --- the console: F9 while the controller runs a move -----------------------------------
async def test_f9_in_the_console_stops_a_controller_move_and_the_console_says_so(
    emulator_factory,
    monkeypatch,
) -> None:
    from rx90tui.console.app import create_app
    from rx90tui.console.bridge import DaemonBridge
    from tests.test_console import NARROW, text_of, until

    emu = emulator_factory(powered=True, calibrated=True)
    bridge = DaemonBridge(vplus_config(emu.path))
    await asyncio.to_thread(bridge.start)
    try:
        d = bridge.daemon
        d.call_soon(d.state.set_params, {"RobotRX90": 1}, "test")
        await wait_for(lambda: d.state["RX90_Stat"] == 1, 15.0, "RX90_Stat 1")
        app = create_app(bridge, handle_signals=False)
        async with app.run_test(size=NARROW) as pilot:
            order = MoveOrder(MOVE_JOINTS, tuple(np.radians(away(120.0))), 1.0)
            d.call_soon(d.handle_move_order, order, "test")
            await wait_for(lambda: emu.moving, 10.0, "the controller moving")
            await until(lambda: "MOVING" in text_of(app, "#status-line"), what="MOVING shown")
            await until(
                lambda: "joints: before the move" in text_of(app, "#status-line"),
                what="the measure said to be from before the move",
            )
            await pilot.press("f9")
            await wait_for(lambda: emu.interrupts == 1, 5.0, "Ctrl-C at the controller")
            await wait_for(lambda: not emu.moving, 5.0, "the arm stopped")
            assert abs(emu.joints_deg()[0] - away(120.0)[0]) > 1.0
            await until(
                lambda: "HOLD operator_stop" in text_of(app, "#status-line"), what="the stop shown"
            )
            await until(lambda: d.motion.mode.value == "hold", what="the move ended")
            await until(lambda: "MOVING" not in text_of(app, "#status-line"), what="MOVING gone")
            assert d.robot.status == 1  # a stop is no fault
    finally:
        await asyncio.to_thread(bridge.stop, "test over")


async def test_every_command_sent_while_the_link_closes_gets_an_answer(emulator_factory) -> None:
    """A command queued as the link closes (a stop's `abort` racing the release) was left
    waiting for ever: the daemon's stop hung. Each is answered or refused, never lost."""
    emu = emulator_factory(powered=True, calibrated=True)
    loop = asyncio.get_running_loop()
    for _ in range(5):
        link = VPlusLink(emu.path, 115200)
        await loop.run_in_executor(None, link.open)
        sent = [asyncio.ensure_future(link.run("where", timeout_s=2.0)) for _ in range(20)]
        closing = loop.run_in_executor(None, link.close)
        sent += [asyncio.ensure_future(link.run("where", timeout_s=2.0)) for _ in range(20)]
        await asyncio.sleep(0)
        sent += [asyncio.ensure_future(link.run("where", timeout_s=2.0)) for _ in range(20)]
        _, pending = await asyncio.wait(sent, timeout=30.0)
        assert not pending, f"{len(pending)} commands never answered"
        await closing


async def test_a_missing_device_is_one_clear_reason(emulator_factory) -> None:
    emu = emulator_factory()
    robot, said = robot_for(emu)
    robot.settings = robot.settings.__class__(backend="vplus", device="/dev/rx90-none")
    words = "No such file or directory (not there: is it plugged in, or its program running?)"
    with pytest.raises(Exception, match=re.escape(f"cannot open /dev/rx90-none: {words}") + "$"):
        await robot.connect()
    assert robot.status == -1
    errors = [text for level, text in said if level == "error"]
    assert errors == [f"connect failed: cannot open /dev/rx90-none: {words}"]  # said once
