"""Teleoperation near the scene, through the real program (issue 20): ``site-sim opto`` drives
the simulated arm towards racks on either side; the arm slows, holds at the stop distance with a
``collision`` hold naming the bodies, and backs out when the hand moves away — no clearing,
and no recorded setpoint closer than the stop distance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, event, example, given, settings, target
from hypothesis import strategies as st

from rx90tui.arm.collision import CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.config import load_config
from rx90tui.core.events import HoldChanged, JointsSampled, TeleopStatusChanged
from rx90tui.core.holds import COLLISION
from rx90tui.record.format import read_session
from tests.conftest import free_port, wait_until
from tests.procs import Program, ports_config, rx90tui

#: How far (m) each rack starts from the arm: inside the slowdown distance (0.10 m), beyond
#: the stop distance (0.02 m). site-sim's hand sweeps ±0.08 m in y: whatever its phase when
#: teleoperation engages (relative mode), it then goes 0.08 m or more towards one rack.
START_GAP_M = 0.045
#: After the hold, "backed out" is this much (m) farther than the stop distance.
BACKED_OUT_M = 0.015


def _scene_toml(y_centre_m: float) -> str:
    return (
        "[params]\nSiteM = 0\nRobotRX90 = 1\n"
        "[[scene.box]]\nname = 'table'\nsize_m = [1.6, 1.6, 0.05]\ncenter_m = [0, 0, -0.375]\n"
        "[[scene.box]]\nname = 'left rack'\nsize_m = [0.2, 0.1, 0.8]\n"
        f"center_m = [0.72, {y_centre_m:.6f}, 0.45]\n"
        "[[scene.box]]\nname = 'right rack'\nsize_m = [0.2, 0.1, 0.8]\n"
        f"center_m = [0.72, {-y_centre_m:.6f}, 0.45]\n"
    )


def _rack_gap(cfg_path: Path) -> float:
    config = load_config(cfg_path)
    collision = CollisionModel(ArmModel(config.arm), config.scene)
    q = config.arm.start_pose_rad
    return min(d for a, b, d in collision.distances(q) if "rack" in a.name + b.name)


def _events(record: Path) -> list:
    return read_session(record).events if record.exists() else []


def test_teleoperation_slows_holds_at_the_stop_distance_and_backs_out(tmp_path: Path) -> None:
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = tmp_path / "cell.toml"
    # Place the racks START_GAP_M from the arm at its start pose, either side (the arm is
    # symmetric there; the gap is linear in the racks' y while the same faces are nearest).
    ports_config(cfg, ports, _scene_toml(0.5))
    y_centre = 0.5 - (_rack_gap(cfg) - START_GAP_M)
    ports_config(cfg, ports, _scene_toml(y_centre))
    assert abs(_rack_gap(cfg) - START_GAP_M) < 1e-6
    config = load_config(cfg)
    collision = CollisionModel(ArmModel(config.arm), config.scene)

    record = tmp_path / "s.jsonl"
    site = Program("site-sim", "opto", "--port", str(ports["opto"]))
    daemon = Program("daemon", "--config", str(cfg), "--record", str(record))
    try:
        site.wait_line("simulated master site")
        daemon.wait_line("teleoperation engaged")
        # the hold: at the stop distance, or the way to a target would pass it
        daemon.wait_line("safety collision: holding", timeout=30)  # logged once (issue 18)

        def backed_out() -> bool:
            joints = [e.payload for e in _events(record) if isinstance(e.payload, JointsSampled)]
            cleared = any(
                isinstance(e.payload, HoldChanged)
                and e.payload.name == COLLISION
                and not e.payload.active
                for e in _events(record)
            )
            return (
                bool(joints)
                and cleared
                and collision.proximity(np.array(joints[-1].commanded_rad)).distance_m
                > config.scene.proximity_stop_m + BACKED_OUT_M
            )

        wait_until(backed_out, 30, "the arm backing out")
    finally:
        daemon.stop()
        site.stop()
    assert "Traceback" not in daemon.text

    events = _events(record)
    holds = [e.payload for e in events if isinstance(e.payload, HoldChanged)]
    set_on = [h for h in holds if h.name == COLLISION and h.active]
    assert set_on, "no collision hold was recorded"
    assert "rack" in set_on[0].reason and "mm" in set_on[0].reason
    statuses = [e.payload for e in events if isinstance(e.payload, TeleopStatusChanged)]
    assert any(s.status == "slowed" and "near an obstacle" in s.detail for s in statuses)
    # never closer than the stop distance, at every recorded setpoint
    joints = [
        (e.t, collision.proximity(np.array(e.payload.commanded_rad)).distance_m)
        for e in events
        if isinstance(e.payload, JointsSampled)
    ]
    stop = config.scene.proximity_stop_m
    assert min(d for _, d in joints) >= stop
    # held within a few mm of the stop distance, then backed out without any clearing
    t_hold = next(
        e.t
        for e in events
        if isinstance(e.payload, HoldChanged) and e.payload.active and e.payload.name == COLLISION
    )
    t_clear = next(
        e.t
        for e in events
        if isinstance(e.payload, HoldChanged)
        and not e.payload.active
        and e.payload.name == COLLISION
    )
    assert t_clear > t_hold
    assert min(d for t, d in joints if t <= t_clear) < stop + 0.005
    assert max(d for t, d in joints if t >= t_clear) > stop + BACKED_OUT_M
    # session info lists the hold like every other
    info = rx90tui("session", "info", str(record))
    assert info.returncode == 0, info.stderr
    listed = [line for line in info.stdout.splitlines() if "hold collision (transient) set" in line]
    assert listed and "rack" in listed[0]


# --- property: no streamed setpoint comes closer than the stop distance -----------------------

start_pose = st.tuples(
    st.floats(-60, 60),
    st.floats(-100, -20),
    st.floats(60, 160),
    st.floats(-90, 90),
    st.floats(30, 100),
    st.floats(-90, 90),
)
obstacle = st.tuples(
    st.tuples(*[st.floats(-0.35, 0.35)] * 3),  # centre, from the start pose's flange
    st.tuples(*[st.floats(0.05, 0.4)] * 3),  # size
    st.floats(-180, 180),  # yaw
)
drift = st.tuples(
    st.tuples(*[st.floats(-0.01, 0.01)] * 3),  # hand step per sample (m), up to 1 m/s
    st.integers(1, 60),  # samples
)


async def _stream_near(start_deg, obstacles, drifts) -> float:
    """Stream the hand along ``drifts`` with the arm among ``obstacles``; the smallest distance
    at any control cycle (inf when the scene starts too close to test anything)."""
    import asyncio

    from rx90tui.arm.motion import MotionController
    from rx90tui.arm.settings import ArmSettings
    from rx90tui.clock import SimulatedClock
    from rx90tui.core.events import EventBus
    from rx90tui.core.state import DaemonState
    from rx90tui.protocols.p1_site import PoseSample
    from rx90tui.robots.sim import SimulatedArm
    from rx90tui.scene.settings import SceneSettings
    from rx90tui.teleop.pipeline import Teleoperation
    from rx90tui.teleop.settings import TeleopSettings

    arm = ArmSettings(start_pose_deg=start_deg)
    model = ArmModel(arm)
    flange = model.flange_pose(arm.start_pose_rad).position_m
    boxes = [
        {
            "name": f"b{i}",
            "size_m": list(size),
            "center_m": list(flange + np.array(offset)),
            "rpy_deg": [0.0, 0.0, yaw],
        }
        for i, (offset, size, yaw) in enumerate(obstacles)
    ]
    scene = SceneSettings.from_mapping({"box": boxes})
    collision = CollisionModel(model, scene)
    stop = scene.proximity_stop_m
    if collision.proximity(arm.start_pose_rad).distance_m <= stop + 0.001:
        return float("inf")
    clock = SimulatedClock()
    state = DaemonState(EventBus(clock))
    robot = SimulatedArm(arm, clock)
    await robot.connect()
    motion = MotionController(arm, model, robot, clock, collision=collision)
    teleop = Teleoperation(
        state=state, motion=motion, model=model, settings=TeleopSettings(), clock=clock
    )
    smallest = [float("inf")]

    def watch(commanded, measured) -> None:
        assert motion.proximity is not None
        smallest[0] = min(smallest[0], motion.proximity.distance_m)

    motion.subscribe(watch)
    state.set_params({"SiteM": 0}, "test")
    tasks = [asyncio.ensure_future(motion.run()), asyncio.ensure_future(teleop.run())]
    teleop.on_connection(0, True)
    hand = np.zeros(6)
    t = 0.0
    try:
        for step, count in drifts:
            for _ in range(count):
                hand[:3] += step
                t += 0.01
                await clock.advance(0.01)
                teleop.on_sample(0, PoseSample(t, *hand), clock.now())
        await clock.advance(1.0)
        assert motion.safety_violations == 0 and teleop.errors == 0
    finally:
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
    return smallest[0]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    start_deg=start_pose,
    obstacles=st.lists(obstacle, min_size=1, max_size=3),
    drifts=st.lists(drift, min_size=1, max_size=4),
)
#: Found by hypothesis: the hand lifts the tool towards a box above it, then falls silent; the
#: watchdog's stop braked along another way than the checked one and came 19.2 mm close. The
#: stop is now checked too (else the arm finishes the checked way to its last target).
@example(
    start_deg=(0.0, -52.0, 128.0, 0.0, 30.0, 0.0),
    obstacles=[((0.0, 0.0, 0.25), (0.25, 0.25, 0.125), 0.0)],
    drifts=[((0.0, 0.0, 0.0), 1), ((0.0, 0.0, 0.0), 1), ((0.0, 0.0, 0.00390625), 13)],
)
def test_property_no_streamed_setpoint_comes_closer_than_the_stop_distance(
    start_deg, obstacles, drifts
) -> None:
    import asyncio

    smallest = asyncio.run(_stream_near(start_deg, obstacles, drifts))
    # Steer the search towards streams that press against an obstacle.
    target(-min(smallest, 1.0), label="closest approach (negated, m)")
    event("came within the slowdown distance" if smallest < 0.1 else "stayed away")
    assert smallest >= 0.02, f"a setpoint came {smallest * 1e3:.2f} mm from an obstacle"
