"""Move orders over the legacy IHM port (SPEC §3 P3 `10000`, §4, §6) reach the simulated arm."""

from __future__ import annotations

import math

import numpy as np

from rx90tui.arm.model import Pose
from rx90tui.core.events import MoveReported
from rx90tui.protocols.p2_telemetry import parse_telemetry
from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder, format_ihm_line
from tests.conftest import LineClient, wait_for

TARGET = "10000 1 0.5 0.1 0.4 3.1416 0 0 2"  # the acceptance order: tool down, in front


def joint_order(q_rad, duration_s: float) -> str:
    """A legacy joint move order, formatted by the project's own P3 codec."""
    return format_ihm_line(MoveOrder(MOVE_JOINTS, tuple(float(v) for v in q_rad), duration_s))


async def connected(d) -> tuple[LineClient, np.ndarray]:
    """An IHM connection once the robot is up, and the arm's joints then."""
    ihm = await LineClient.connect(d.ihm_listener.port)
    await wait_for(lambda: d.state["RX90_Stat"] == 1)
    return ihm, d.motion.measured.q.copy()


async def _moves(d) -> list:
    events = []
    d.bus.subscribe(events.append, {MoveReported})
    return events


async def test_cartesian_order_moves_the_arm_and_dreams_sees_it_arrive(daemon_factory) -> None:
    d = await daemon_factory(params={"SiteM": 3, "RobotRX90": 1, "DREAMS_Telem": 1})
    moves = await _moves(d)
    ihm = await LineClient.connect(d.ihm_listener.port)
    dreams = await LineClient.connect(d.dreams_listener.port)
    await wait_for(lambda: d.state["RX90_Stat"] == 1)
    start_q = d.motion.measured.q.copy()
    await ihm.send(TARGET)
    await wait_for(
        lambda: any(e.payload.outcome in ("executed", "slowed") for e in moves),
        what="move accepted",
    )
    accepted = next(e for e in moves if e.payload.outcome in ("executed", "slowed"))
    assert accepted.source.startswith("ihm 127.0.0.1:")
    await wait_for(
        lambda: any(e.payload.outcome == "finished" for e in moves),
        timeout=20,
        what="move finished",
    )
    pose = d.model.fk(d.motion.measured.q)
    np.testing.assert_allclose(pose.position_m, [0.5, 0.1, 0.4], atol=1e-6)
    target = Pose.from_xyz_rpy(0.5, 0.1, 0.4, 3.1416, 0, 0)
    assert np.allclose(pose.rotation, target.rotation, atol=1e-6)
    # DREAMS' telemetry shows the measured joints arriving at the target
    line = await dreams.readline()
    while True:
        _, q = parse_telemetry(d.config.telemetry, line)
        if np.allclose(q, d.motion.measured.q, atol=1e-5):
            break
        line = await dreams.readline()
    assert not np.allclose(q, start_q, atol=1e-3)
    await ihm.close(), await dreams.close()


async def test_too_short_a_duration_is_slowed_never_faster_and_the_operator_told(
    daemon_factory,
) -> None:
    d = await daemon_factory(params={"SiteM": 3, "RobotRX90": 1})
    moves = await _moves(d)
    ihm = await LineClient.connect(d.ihm_listener.port)
    await wait_for(lambda: d.state["RX90_Stat"] == 1)
    q = d.motion.measured.q + np.array([1.0, -0.5, 0.5, 1.0, 0.5, 1.0])
    await ihm.send(joint_order(q, 0.01))
    await wait_for(lambda: moves, what="move outcome")
    ev = moves[0]
    assert ev.payload.outcome == "slowed" and ev.payload.slowed
    assert ev.payload.duration_s > ev.payload.requested_duration_s == 0.01
    # no joint faster than VMAX: the quintic bound of the original gives a floor on the time
    vmax = d.config.arm.vmax_rad_s
    assert ev.payload.duration_s >= max(abs(q - d.motion.commanded.q) / vmax) * 0.999
    await ihm.close()


async def test_orders_are_refused_unless_the_ihm_is_the_site_and_no_hold_is_latched(
    daemon_factory,
) -> None:
    d = await daemon_factory(params={"SiteM": 0, "RobotRX90": 1})
    moves = await _moves(d)
    ihm = await LineClient.connect(d.ihm_listener.port)
    q = d.motion.measured.q.copy()
    await ihm.send(joint_order(q + 0.1, 2))
    await wait_for(lambda: moves)
    assert moves[-1].payload.outcome == "rejected" and "SiteM=3" in moves[-1].payload.reason
    await ihm.send("10 0 1 3 1 0 0 0 0 0 1 0")  # the IHM becomes the site
    await wait_for(lambda: d.state["SiteM"] == 3)
    d.operator_stop("console")
    await ihm.send(joint_order(q + 0.1, 2))
    await wait_for(lambda: len(moves) == 2)
    assert moves[-1].payload.outcome == "rejected" and "latched" in moves[-1].payload.reason
    assert np.allclose(d.motion.commanded.q, q, atol=1e-9)  # the arm did not move
    d.clear_holds("console")
    await ihm.send(joint_order(q + 0.1, 2))
    await wait_for(lambda: len(moves) == 3)
    assert moves[-1].payload.outcome == "executed"
    await ihm.close()


async def test_bad_orders_are_rejected_and_the_arm_keeps_its_move(daemon_factory) -> None:
    d = await daemon_factory(params={"SiteM": 3, "RobotRX90": 1})
    moves = await _moves(d)
    ihm, q = await connected(d)
    await ihm.send(joint_order(q + 0.3, 3))
    await wait_for(lambda: moves)
    goal = np.array(moves[0].payload.target_rad)
    await ihm.send("10000 1 3.0 0 0 0 0 0 2")  # unreachable: 3 m away
    await ihm.send("10000 0 " + " ".join(["3.1"] * 6) + " 2")  # outside the joint ranges
    await ihm.send("10000 0 0 0 0 0 0 0 0")  # zero duration: a bad line, not even an order
    await wait_for(lambda: len(moves) == 3)
    assert [e.payload.outcome for e in moves] == ["executed", "rejected", "rejected"]
    assert all(e.payload.reason for e in moves[1:])
    assert d.state.rejected["ihm"] == 1
    await wait_for(lambda: any(e.payload.outcome == "finished" for e in moves), timeout=20)
    np.testing.assert_allclose(d.motion.measured.q, goal, atol=1e-6)
    await ihm.close()


async def test_a_new_order_preempts_the_running_one_without_a_stop(daemon_factory) -> None:
    d = await daemon_factory(params={"SiteM": 3, "RobotRX90": 1})
    moves = await _moves(d)
    ihm, q = await connected(d)
    await ihm.send(joint_order(q + 0.5, 4))
    await wait_for(lambda: np.max(np.abs(d.motion.commanded.v)) > 0.05, what="moving")
    await ihm.send(joint_order(q - 0.2, 3))
    await wait_for(
        lambda: any(e.payload.outcome == "preempted" for e in moves), what="preempted reported"
    )
    assert math.isclose(moves[-1].payload.requested_duration_s, 3.0) or any(
        e.payload.requested_duration_s == 3.0 for e in moves
    )
    await ihm.close()


async def test_susp_stops_a_running_order_and_refuses_new_ones(daemon_factory) -> None:
    d = await daemon_factory(params={"SiteM": 3, "RobotRX90": 1})
    moves = await _moves(d)
    ihm, q = await connected(d)
    await ihm.send(joint_order(q + 0.5, 4))
    await wait_for(lambda: np.max(np.abs(d.motion.commanded.v)) > 0.05, what="moving")
    await ihm.send("10 0 1 3 1 0 0 0 1 0 1 0")  # Susp = 1
    await wait_for(lambda: d.motion.mode.value == "hold", timeout=10, what="held")
    assert not np.allclose(d.motion.commanded.q, q + 0.5, atol=1e-3)  # stopped short
    assert any(e.payload.outcome == "stopped" for e in moves)
    await ihm.send(joint_order(q, 4))
    await wait_for(lambda: moves[-1].payload.outcome == "rejected", what="refused")
    assert "Susp" in moves[-1].payload.reason
    await ihm.close()


async def test_robot_off_while_moving_brakes_within_the_limits_then_lets_go(daemon_factory) -> None:
    d = await daemon_factory(params={"SiteM": 3, "RobotRX90": 1})
    cycles = []
    d.motion.subscribe(lambda c, m: cycles.append((c, m)))
    ihm, q = await connected(d)
    await ihm.send(joint_order(q + 0.6, 2))
    await wait_for(lambda: np.max(np.abs(d.motion.commanded.v)) > 0.2, what="moving fast")
    n = len(cycles)
    await ihm.send("10 0 1 3 0 0 0 0 0 0 1 0")  # RobotRX90 = 0
    await wait_for(lambda: not d.motion.drive_enabled, timeout=10, what="drive released")
    after = cycles[n:]
    amax = d.config.arm.amax_rad_s2
    assert all(np.all(np.abs(c.a) <= amax * (1 + 1e-9)) for c, _ in after)
    # the measured arm followed the braking to rest (the drive stayed on until then)
    _, last_measured = after[-1]
    assert np.allclose(last_measured.v, 0.0, atol=1e-9)
    assert np.allclose(d.motion.measured.q, d.motion.commanded.q, atol=1e-9)
    await ihm.close()


async def test_orders_with_extreme_durations_are_refused_with_the_reason(daemon_factory) -> None:
    """Issue 9 item 2: `tps` 10000 leaked Ruckig's -101; `tps` 1000 moved for 16 minutes."""
    d = await daemon_factory(params={"SiteM": 3, "RobotRX90": 1})
    moves = await _moves(d)
    ihm, q = await connected(d)
    await ihm.send("10000 0 0.5 -1.0 2.3 0 1 0 10000")
    await ihm.send("10000 0 0.5 -1.0 2.3 0 1 0 1000")
    await ihm.send("10000 1 0.5 0.1 0.4 3.1416 0 0 1000")
    await wait_for(lambda: len(moves) >= 3, what="three move outcomes")
    assert [e.payload.outcome for e in moves] == ["rejected"] * 3
    assert [e.payload.reason for e in moves] == [
        "tps 10000 s is longer than arm.max_move_duration_s = 120 s",
        "tps 1000 s is longer than arm.max_move_duration_s = 120 s",
        "tps 1000 s is longer than arm.max_move_duration_s = 120 s",
    ]
    assert d.state.rejected["ihm"] == 0  # well-formed lines: refused orders, not bad lines
    # the arm did not move, and a sensible order still runs
    assert d.motion.mode.value == "hold" and d.motion.current_move is None
    np.testing.assert_array_equal(d.motion.commanded.q, q)
    await ihm.send("10000 0 0.5 -1.0 2.3 0 1 0 100")
    await wait_for(lambda: len(moves) == 4)
    assert moves[-1].payload.outcome == "executed"
    assert moves[-1].payload.duration_s == 100.0
    await ihm.close()
