"""``rx90tui daemon --ros2``: the cell on ROS 2 over DDS, through the real program.

Two processes on loopback: the daemon, and this test's own DDS participant (a Cyclone DDS
configuration on ``lo`` only, no multicast, a domain of its own: :mod:`tests.ros2_peer`). The
test reads with the ROS 2 type names and XCDR1, and decodes the bytes with rosbags' ROS 2
message definitions; it drives the arm as a ROS 2 user would (a PoseStamped stream, MoveIt
Servo twists, a JointTrajectory) and checks what the arm did on ``/joint_states``.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from rx90tui.arm.collision import CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.config import parse_config
from rx90tui.protocols.p2_telemetry import TelemetryFormat, parse_telemetry
from rx90tui.ros2 import messages as m
from rx90tui.scene.settings import DEFAULT_TABLE_SIZE_M
from tests.conftest import free_port, wait_until
from tests.procs import Program, ports_config, rx90tui
from tests.ros2_peer import LOOPBACK_XML, XCDR1_LE, Peer, Stream, fresh_domain

#: the arm's model as the daemon builds it from the default [arm]
MODEL = ArmModel(parse_config({}).arm)
#: VMAX (rad/s) of the default [arm]
VMAX = np.radians(parse_config({}).arm.vmax_deg_s)


@pytest.fixture(autouse=True)
def _own_network(monkeypatch):
    """The daemon makes its loopback configuration: no CYCLONEDDS_URI from the environment."""
    monkeypatch.delenv("CYCLONEDDS_URI", raising=False)
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)


def start_daemon(
    tmp_path: Path, ros2: str, extra: str = "", *args: str
) -> tuple[Program, dict, int]:
    domain = fresh_domain()
    ports = {"ihm": free_port(), "dreams": free_port()}
    config = ports_config(
        tmp_path / "cell.toml", ports, f"[ros2]\ndomain_id = {domain}\n{ros2}\n{extra}"
    )
    program = Program("daemon", "--config", str(config), "--ros2", *args)
    program.wait_line(r"ros2 node on DDS domain \d+, loopback only")
    program.wait_line("daemon running")
    return program, ports, domain


def ihm(ports: dict, *lines: str) -> None:
    done = rx90tui("ihm", "--port", str(ports["ihm"]), *lines)
    assert done.returncode == 0, done.stderr


def stamp_s(message) -> float:
    return message.header.stamp.sec + message.header.stamp.nanosec * 1e-9


def q_user(joint_state) -> np.ndarray:
    """The joints of a JointState (URDF convention) in the configured (V+) convention."""
    return MODEL.from_model(np.asarray(joint_state.position, dtype=float))


def dreams_line(port: int) -> tuple[float, ...]:
    fmt = TelemetryFormat.from_mapping({})
    with socket.create_connection(("127.0.0.1", port), timeout=20) as s:
        data = b""
        while data.count(b";") < 2:
            chunk = s.recv(4096)
            assert chunk, "DREAMS closed"
            data += chunk
    line = data.split(b";")[1].decode().strip() + ";"
    return parse_telemetry(fmt, line)[1]


def compose(transforms: list, parent: str, child: str) -> tuple[np.ndarray, np.ndarray]:
    """``child``'s pose in ``parent`` through a set of TransformStamped (rotation, position)."""
    by_child = {t.child_frame_id: t for t in transforms}
    rotation, position = np.eye(3), np.zeros(3)
    frame = child
    chain = []
    while frame != parent:
        t = by_child[frame]
        chain.append(t)
        frame = t.header.frame_id
    for t in reversed(chain):
        r = t.transform.rotation
        x, y, z, w = r.x, r.y, r.z, r.w
        local = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        tr = t.transform.translation
        position = position + rotation @ np.array([tr.x, tr.y, tr.z])
        rotation = rotation @ local
    return rotation, position


def test_joint_states_tf_and_a_late_robot_description(tmp_path):
    program, ports, domain = start_daemon(tmp_path, "")
    peer = Peer(domain)
    try:
        for topic, kind in (
            ("/joint_states", m.JointState),
            ("/tf", m.TFMessage),
            ("/diagnostics", m.DiagnosticArray),
        ):
            peer.listen(topic, kind)
        peer.listen("/tf_static", m.TFMessage, latched=True)
        peer.listen("/rx90/commanded_joint_states", m.JointState)
        peer.listen("/rx90/nearest_pair", m.MarkerArray)
        peer.wait(lambda: len(peer.messages("/joint_states")) >= 20, what="20 joint states")
        # RViz started later still gets the URDF (transient-local, keep-last 1)
        peer.listen("/robot_description", m.String, latched=True)
        urdf = peer.wait(lambda: peer.messages("/robot_description"), what="/robot_description")
        peer.listen("/rx90/scene", m.MarkerArray, latched=True)  # late too
        scene = peer.wait(lambda: peer.messages("/rx90/scene"), what="/rx90/scene")[-1]
        nearest = peer.wait(lambda: peer.messages("/rx90/nearest_pair"), what="nearest")[-1]
        peer.wait(lambda: peer.messages("/tf") and peer.messages("/tf_static"), what="tf")
        peer.wait(lambda: peer.messages("/diagnostics"), timeout=10, what="/diagnostics")
        telemetry = dreams_line(ports["dreams"])
        joint_states = peer.messages("/joint_states")
        tf = peer.messages("/tf")
        tf_static = peer.messages("/tf_static")[-1]
        diagnostics = peer.messages("/diagnostics")[-1]
        raw = peer.raw("/joint_states")[0]
        commanded = peer.messages("/rx90/commanded_joint_states")
    finally:
        peer.close()
        program.stop()
    assert raw[:2] == XCDR1_LE  # classic CDR, as rmw_cyclonedds_cpp writes it
    latest = joint_states[-1]
    assert list(latest.name) == [f"joint{i}" for i in range(1, 7)]
    # the measured joints, in the URDF's convention: back in V+ convention they are DREAMS's
    assert np.allclose(q_user(latest), telemetry, atol=2e-6), (q_user(latest), telemetry)
    assert np.allclose(latest.velocity, 0.0)
    assert not np.allclose(latest.position, telemetry)  # the conventions do differ (offsets)
    assert np.allclose(commanded[-1].position, latest.position, atol=1e-9)
    # stamps: ROS time, the Unix epoch, now
    assert abs(stamp_s(latest) - time.time()) < 30
    # /tf + /tf_static give the flange where the model's forward kinematics put it
    by_stamp = {stamp_s(j): j for j in joint_states}
    frames = next(t for t in reversed(tf) if stamp_s(t.transforms[0]) in by_stamp)
    joints = by_stamp[stamp_s(frames.transforms[0])]
    rotation, position = compose(
        list(frames.transforms) + list(tf_static.transforms), "world", "flange"
    )
    flange = MODEL.flange_pose(q_user(joints))
    assert np.allclose(position, flange.position_m, atol=1e-9)
    assert np.allclose(rotation, flange.rotation, atol=1e-9)
    tool_rot, tool_pos = compose(
        list(frames.transforms) + list(tf_static.transforms), "world", "tool"
    )
    assert np.allclose(tool_pos, MODEL.fk(q_user(joints)).position_m, atol=1e-9)
    assert {t.child_frame_id for t in tf_static.transforms} >= {"mounting_face", "flange", "tool"}
    assert urdf[-1].data == Path(parse_config({}).arm.urdf_path).read_text(encoding="utf-8")
    names = {s.name for s in diagnostics.status}
    assert {
        "rx90tui: IHM_Param",
        "rx90tui: holds",
        "rx90tui: robot link",
        "rx90tui: master site",
    } <= names
    params = next(s for s in diagnostics.status if s.name == "rx90tui: IHM_Param")
    assert {kv.key: kv.value for kv in params.values}["SiteM"] == "3"
    # the link shapes are the URDF's; the scene's obstacles and the tool are markers
    assert urdf[-1].data.count("<collision") >= 6
    collision = CollisionModel(MODEL, parse_config({}).scene)
    body = next(b for b in collision.bodies if b.name == "table")
    placement = collision.geometry_model.geometryObjects[body.index].placement
    (table,) = [k for k in scene.markers if k.text == "table"]
    assert scene.markers[0].action == m.MARKER_DELETEALL
    assert table.type == m.MARKER_CUBE and table.header.frame_id == "world"
    assert np.allclose([table.scale.x, table.scale.y, table.scale.z], DEFAULT_TABLE_SIZE_M)
    p = table.pose.position
    assert np.allclose([p.x, p.y, p.z], placement.translation)
    # the nearest pair of the arm at rest, as the daemon's collision model finds it
    (line,) = nearest.markers
    expected = collision.proximity(q_user(latest))
    assert line.type == m.MARKER_LINE_LIST and line.text == expected.describe()
    assert np.allclose(
        [[q.x, q.y, q.z] for q in line.points], [expected.point_a_m, expected.point_b_m]
    )


def commanding(tmp_path, accept: bool = True) -> tuple[Program, dict, Peer]:
    """A daemon taking ROS 2 commands (recording to ``tmp_path / "session.jsonl"``), a peer."""
    program, ports, domain = start_daemon(
        tmp_path,
        f'accept_commands = {"true" if accept else "false"}\nmaster_site = "opto"\n',
        "[teleop]\nwatchdog_s = 0.5\n",  # a loaded 2-core machine: the test's stream jitters
        "--record",
        str(tmp_path / "session.jsonl"),
    )
    peer = Peer(domain)
    peer.listen("/joint_states", m.JointState)
    peer.listen("/diagnostics", m.DiagnosticArray)
    return program, ports, peer


def recorded(path: Path, kind: str) -> list[dict]:
    """The recorded events of ``kind``, as written."""
    events = [json.loads(line) for line in path.read_text().splitlines()[1:] if line.strip()]
    return [e for e in events if e.get("kind") == kind]


def recorded_sources(path: Path, kind: str) -> set[str]:
    """The sources of the recorded events of ``kind``."""
    return {e["source"] for e in recorded(path, kind)}


def refusals(peer: Peer) -> list[str]:
    return [
        s.message
        for d in peer.messages("/diagnostics")
        for s in d.status
        if s.name == "rx90tui: ros2 commands" and "refused" in s.message
    ]


def command_count(peer: Peer, key: str) -> int:
    """A counter of the daemon's ``rx90tui: ros2 commands`` status (0 until it shows)."""
    for diagnostics in reversed(peer.messages("/diagnostics")):
        for status in diagnostics.status:
            if status.name == "rx90tui: ros2 commands":
                return int({kv.key: kv.value for kv in status.values}.get(key, 0))
    return 0


def teleop_status(peer: Peer) -> str:
    for diagnostics in reversed(peer.messages("/diagnostics")):
        for status in diagnostics.status:
            if status.name == "rx90tui: teleoperation":
                return status.message
    return ""


def circle(t: float) -> m.PoseStamped:
    """A hand moving on a 3 cm circle, anywhere in the tracker's frame (relative mode)."""
    a = 2 * math.pi * t / 4.0
    pose = m.Pose(m.Point(0.5 + 0.03 * math.cos(a), 0.2 + 0.03 * math.sin(a), 0.3), m.Quaternion())
    return m.PoseStamped(m.Header(m.ros_time(time.time_ns()), "tracker"), pose)


def assert_no_jump(joint_states: list) -> None:
    """No step between consecutive joint states faster than VMAX (plus round-off)."""
    for a, b in zip(joint_states, joint_states[1:], strict=False):
        dt = stamp_s(b) - stamp_s(a)
        step = np.abs(np.asarray(b.position) - np.asarray(a.position))
        assert np.all(step <= VMAX * max(dt, 0.0) * 1.05 + 1e-6), (dt, step)


def test_a_pose_stamped_stream_engages_and_moves_the_arm_without_a_jump(tmp_path):
    program, ports, peer = commanding(tmp_path)
    writer = peer.writer("/master_pose", m.PoseStamped)
    stream = None
    try:
        rest = peer.wait(lambda: peer.messages("/joint_states"), what="joint states")[-1]
        ihm(ports, "10 0 1 0 1 0 0 0 0 0 1 0")  # SiteM 0: the slot ROS 2 feeds; RobotRX90 1
        peer.wait(writer.get_matched_subscriptions, what="the daemon's master_pose reader")
        # not a quaternion: rejected like a bad line, nothing moves
        writer.write(
            m.PoseStamped(m.Header(), m.Pose(m.Point(0.5, 0, 0.3), m.Quaternion(0, 0, 0, 0)))
        )
        peer.wait(lambda: command_count(peer, "received master_pose"), what="the bad pose taken")
        stream = Stream(writer, circle)
        peer.wait(lambda: teleop_status(peer).startswith("engaged"), what="engaged")
        peer.wait(
            lambda: (
                np.max(np.abs(q_user(peer.messages("/joint_states")[-1]) - q_user(rest))) > 0.01
            ),
            what="the arm moving",
        )
        stream.stop()
        joint_states = peer.messages("/joint_states")
    finally:
        if stream is not None:
            stream.stop()
        peer.close()
        program.stop()
    assert_no_jump(joint_states)
    moving = [j for j in joint_states if np.max(np.abs(q_user(j) - q_user(rest))) > 1e-9]
    first = moving[0]
    assert np.max(np.abs(q_user(first) - q_user(rest))) < 0.01  # it left the rest pose smoothly
    # the flange followed the circle's motion: centimetres, not a leap to the hand's pose
    travel = np.linalg.norm(
        MODEL.fk(q_user(moving[-1])).position_m - MODEL.fk(q_user(rest)).position_m
    )
    assert 0.001 < travel < 0.07
    assert program.wait(20) == 0
    sources = recorded_sources(tmp_path / "session.jsonl", "sample")
    assert sources == {"ros2:master_pose"}
    rejected = recorded(tmp_path / "session.jsonl", "rejected")
    assert [(e["source"], e["data"]["protocol"]) for e in rejected] == [
        ("ros2:master_pose", "ros2")
    ]
    assert "unit quaternion" in rejected[0]["data"]["reason"]


def test_a_twist_stream_that_stops_holds_the_arm_within_the_timeout(tmp_path):
    program, ports, peer = commanding(tmp_path)
    writer = peer.writer("/servo/delta_twist_cmds", m.TwistStamped)
    try:
        rest = peer.wait(lambda: peer.messages("/joint_states"), what="joint states")[-1]
        ihm(ports, "10 0 1 0 1 0 0 0 0 0 1 0")

        def twist(_t: float) -> m.TwistStamped:  # 5 cm/s along World x, base frame
            return m.TwistStamped(
                m.Header(m.ros_time(time.time_ns()), "world"), m.Twist(m.Vector3(0.05, 0, 0))
            )

        stream = Stream(writer, twist)
        peer.wait(
            lambda: (
                MODEL.fk(q_user(peer.messages("/joint_states")[-1])).position_m[0]
                > MODEL.fk(q_user(rest)).position_m[0] + 0.02
            ),
            what="the tool moving 2 cm along x",
        )
        last_sent = stream.stop()
        peer.wait(
            lambda: any(stamp_s(j) > last_sent + 1.5 for j in peer.messages("/joint_states")),
            what="joint states 1.5 s after the last twist",
        )
        joint_states = peer.messages("/joint_states")
    finally:
        peer.close()
        program.stop()
    after = [j for j in joint_states if stamp_s(j) > last_sent]
    still = [j for j in after if np.allclose(j.velocity, 0.0, atol=1e-9)]
    assert still, "the arm never came to rest"
    rest_at = stamp_s(still[0])
    # incoming_command_timeout_s (0.1 s), then the few milliseconds to reach the last target
    assert rest_at - last_sent < 0.1 + 0.4, rest_at - last_sent
    assert all(np.allclose(j.position, still[0].position) for j in after if stamp_s(j) >= rest_at)
    start = MODEL.fk(q_user(rest)).position_m
    end = MODEL.fk(q_user(still[0])).position_m
    assert (
        end[0] - start[0] > 0.02
        and abs(end[1] - start[1]) < 0.005
        and abs(end[2] - start[2]) < 0.005
    )
    assert_no_jump(joint_states)


def test_joint_jog_velocities_move_the_named_joint_in_the_urdf_convention(tmp_path):
    program, ports, peer = commanding(tmp_path)
    writer = peer.writer("/servo/delta_joint_cmds", m.JointJog)
    try:
        rest = peer.wait(lambda: peer.messages("/joint_states"), what="joint states")[-1]
        ihm(ports, "10 0 1 0 1 0 0 0 0 0 1 0")

        def jog(_t: float) -> m.JointJog:  # joint 4 at +0.3 rad/s (URDF convention)
            return m.JointJog(m.Header(m.ros_time(time.time_ns())), ["joint4"], [], [0.3], 0.0)

        stream = Stream(writer, jog)
        peer.wait(
            lambda: peer.messages("/joint_states")[-1].position[3] > rest.position[3] + 0.05,
            what="joint 4 turning",
        )
        stream.stop()
        joint_states = peer.messages("/joint_states")
    finally:
        peer.close()
        program.stop()
    moved = np.asarray(joint_states[-1].position) - np.asarray(rest.position)
    assert moved[3] > 0.05
    # the others stay (the pose through the pipeline's IK comes back to the same joints)
    assert np.all(np.abs(np.delete(moved, 3)) < 0.01), moved
    assert_no_jump(joint_states)


def test_a_joint_trajectory_runs_as_move_orders_and_a_bad_one_is_refused(tmp_path):
    program, ports, peer = commanding(tmp_path)
    writer = peer.writer("/joint_trajectory", m.JointTrajectory)
    try:
        rest = peer.wait(lambda: peer.messages("/joint_states"), what="joint states")[-1]
        names = [f"joint{i}" for i in range(1, 7)]
        peer.wait(writer.get_matched_subscriptions, what="the daemon's joint_trajectory reader")
        # while a tracker's slot is the master site, the one rule refuses any move order
        ihm(ports, "10 0 1 0 1 0 0 0 0 0 1 0")
        writer.write(
            m.JointTrajectory(
                m.Header(),
                names,
                [m.JointTrajectoryPoint(list(rest.position), [], [], [], m.Duration(1, 0))],
            )
        )
        not_now = peer.wait(lambda: refusals(peer), what="the refusal while SiteM is 0")[-1]
        ihm(ports, "10 0 1 3 1 0 0 0 0 0 1 0")  # SiteM 3: move orders
        target = np.asarray(rest.position) + np.radians([10, -5, 5, 10, 5, 10])
        middle = (np.asarray(rest.position) + target) / 2
        points = [
            m.JointTrajectoryPoint(list(middle), [], [], [], m.Duration(1, 0)),
            m.JointTrajectoryPoint(list(target), [], [], [], m.Duration(2, 0)),
        ]
        peer.wait(writer.get_matched_subscriptions, what="the daemon's joint_trajectory reader")
        # a point out of joint 2's range (V+ -227.5..47.5 deg): refused, the arm stays
        bad = list(target)
        bad[1] += math.radians(200)
        writer.write(
            m.JointTrajectory(
                m.Header(), names, [m.JointTrajectoryPoint(bad, [], [], [], m.Duration(1, 0))]
            )
        )
        refused = peer.wait(
            lambda: [r for r in refusals(peer) if r != not_now], what="the range refusal"
        )[0]
        writer.write(
            m.JointTrajectory(
                m.Header(),
                names[::-1],
                [
                    m.JointTrajectoryPoint(list(p.positions)[::-1], [], [], [], p.time_from_start)
                    for p in points
                ],
            )
        )
        peer.wait(
            lambda: np.allclose(peer.messages("/joint_states")[-1].position, target, atol=1e-6),
            what="the arm at the last point",
        )
        joint_states = peer.messages("/joint_states")
    finally:
        peer.close()
        program.stop()
    assert program.wait(20) == 0
    assert refused.startswith("joint_trajectory refused: point 1 of 1:"), refused
    assert "J2" in refused or "joint 2" in refused, refused
    assert f"joint_trajectory refused: {refused.split(': ', 1)[1]}" in program.text
    every_move = [
        e
        for e in map(json.loads, (tmp_path / "session.jsonl").read_text().splitlines()[1:])
        if e.get("kind") == "move"
    ]
    moves = [e for e in every_move if e["source"] == "ros2:joint_trajectory"]
    assert [e["data"]["outcome"] for e in moves] == [
        "rejected",
        "rejected",
        "executed",
        "executed",
    ]
    # the one rule's words (rx90tui.core.permission.why_not)
    assert not_now == (
        "joint_trajectory refused: move orders run only while the IHM is the master site "
        "(SiteM=3); SiteM is 0"
    ), not_now
    assert_no_jump(joint_states)
    # One move order per point, to the point itself (the arm stops at every point): the
    # first ends ("finished", at the middle point) before the second starts. A /joint_states
    # sample at 100 Hz may or may not fall in the stop between them, which lasts a cycle
    # or two; the recording says it for certain.
    first, second = (e["data"] for e in moves[2:])
    assert np.allclose(first["target"], MODEL.from_model(middle), atol=1e-9)
    assert np.allclose(second["target"], MODEL.from_model(target), atol=1e-9)
    ends = [(e["data"].get("move_id"), e["data"]["outcome"]) for e in every_move]
    assert ends.index((first["move_id"], "finished")) < ends.index((second["move_id"], "executed"))
    assert (second["move_id"], "finished") in ends


def test_with_accept_commands_false_every_command_is_ignored(tmp_path):
    program, ports, peer = commanding(tmp_path, accept=False)
    streams = []
    try:
        rest = peer.wait(lambda: peer.messages("/joint_states"), what="joint states")[-1]
        ihm(ports, "10 0 1 0 1 0 0 0 0 0 1 0")
        streams.append(Stream(peer.writer("/master_pose", m.PoseStamped), circle))
        streams.append(
            Stream(
                peer.writer("/servo/delta_twist_cmds", m.TwistStamped),
                lambda _t: m.TwistStamped(m.Header(), m.Twist(m.Vector3(0.05, 0, 0))),
            )
        )
        count = len(peer.messages("/joint_states"))
        peer.wait(
            lambda: len(peer.messages("/joint_states")) > count + 150, what="1.5 s of joint states"
        )
        ihm(ports, "10 0 1 3 1 0 0 0 0 0 1 0")
        names = [f"joint{i}" for i in range(1, 7)]
        target = list(np.asarray(rest.position) + 0.1)
        peer.writer("/joint_trajectory", m.JointTrajectory).write(
            m.JointTrajectory(
                m.Header(), names, [m.JointTrajectoryPoint(target, [], [], [], m.Duration(1, 0))]
            )
        )
        count = len(peer.messages("/joint_states"))
        peer.wait(lambda: len(peer.messages("/joint_states")) > count + 150, what="1.5 s more")
        joint_states = peer.messages("/joint_states")
        status = next(
            s
            for s in peer.messages("/diagnostics")[-1].status
            if s.name == "rx90tui: ros2 commands"
        )
    finally:
        for stream in streams:
            stream.stop()
        peer.close()
        program.stop()
    assert all(np.array_equal(j.position, rest.position) for j in joint_states)
    assert "not accepted" in status.message
    assert "commands ignored (accept_commands = false)" in program.text


def test_a_missing_extra_is_one_line_naming_the_install(tmp_path):
    shim = tmp_path / "shim" / "cyclonedds"
    shim.mkdir(parents=True)
    (shim / "__init__.py").write_text("raise ImportError('No module named cyclonedds')\n")
    config = ports_config(tmp_path / "cell.toml", {"ihm": 0, "dreams": 0})
    env = {
        **os.environ,
        "PYTHONPATH": f"{shim.parent}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
    }
    done = subprocess.run(
        [sys.executable, "-m", "rx90tui", "daemon", "--ros2", "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert done.returncode == 1
    assert "pip install 'rx90tui[ros2]'" in done.stderr
    assert "Traceback" not in done.stderr
    assert [line for line in done.stderr.splitlines() if "rx90tui[ros2]" in line] == [
        done.stderr.splitlines()[-1]
    ]
    assert "cannot start: ros2: " in done.stderr


def test_ros2_sim_echoes_the_joint_states_and_its_circle_drives_the_arm(tmp_path):
    program, ports, domain = start_daemon(
        tmp_path, 'accept_commands = true\nmaster_site = "opto"\n', "[teleop]\nwatchdog_s = 0.5\n"
    )
    try:
        ihm(ports, "10 0 1 0 1 0 0 0 0 0 1 0")
        sim = subprocess.run(
            [sys.executable, "-m", "rx90tui", "ros2-sim", "--domain", str(domain)]
            + ["--send", "pose", "--period", "2", "--duration", "6", "--echo-hz", "5"],
            capture_output=True,
            text=True,
            timeout=120,
        )
    finally:
        program.stop()
    assert sim.returncode == 0, sim.stderr
    lines = [line.split() for line in sim.stdout.splitlines() if line.startswith("joint_states")]
    assert len(lines) >= 10, sim.stdout
    joints = np.array([[float(v.split("=")[1]) for v in line[2:]] for line in lines])
    assert lines[0][2].startswith("joint1=")
    assert np.ptp(joints, axis=0).max() > 0.005  # the arm followed the circle


def alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_the_dds_process_is_restarted_when_it_dies_and_ends_with_the_daemon(tmp_path):
    program, _ports, domain = start_daemon(tmp_path, "")
    peer = Peer(domain)
    try:
        first = int(re.search(r"DDS process pid (\d+)", program.text).group(1))
        assert first != program.proc.pid and alive(first)
        peer.listen("/joint_states", m.JointState)
        peer.wait(lambda: len(peer.messages("/joint_states")) >= 10, what="joint states")
        os.kill(first, signal.SIGKILL)
        program.wait_line(r"the DDS process died \(killed by SIGKILL\); restarting it in 1 s")
        back = program.wait_line(r"the DDS process is back \(pid \d+\)")
        second = int(re.search(r"pid (\d+)", back).group(1))
        count = len(peer.messages("/joint_states"))
        peer.wait(lambda: len(peer.messages("/joint_states")) > count + 10, what="them again")
        # RViz started now still gets the URDF from the new process
        peer.listen("/robot_description", m.String, latched=True)
        peer.wait(lambda: peer.messages("/robot_description"), what="/robot_description")
        program.proc.kill()  # the daemon dies without a word: the DDS process goes with it
        program.wait(20)
        wait_until(lambda: not alive(second), 20, "the DDS process to go with the daemon")
    finally:
        peer.close()
        program.stop()


def test_an_explicit_cyclonedds_uri_wins_over_the_daemons_network(tmp_path, monkeypatch):
    # loopback still, but DDS ports from 7600 instead of 7400: only a participant configured
    # the same way finds the daemon, so the joint states prove which configuration it used
    xml = LOOPBACK_XML.replace("</Discovery>", "<Ports><Base>7600</Base></Ports></Discovery>")
    (tmp_path / "cyclone.xml").write_text(xml)
    monkeypatch.setenv("CYCLONEDDS_URI", (tmp_path / "cyclone.xml").as_uri())
    domain = fresh_domain()
    ports = {"ihm": free_port(), "dreams": free_port()}
    config = ports_config(tmp_path / "cell.toml", ports, f"[ros2]\ndomain_id = {domain}\n")
    program = Program("daemon", "--config", str(config), "--ros2")
    peer = None
    try:
        program.wait_line(r"ros2 node on DDS domain \d+, network from CYCLONEDDS_URI \(file:")
        peer = Peer(domain, xml)
        peer.listen("/joint_states", m.JointState)
        peer.wait(lambda: len(peer.messages("/joint_states")) >= 5, what="joint states")
    finally:
        if peer is not None:
            peer.close()
        program.stop()


async def test_the_control_loop_runs_while_the_dds_process_starts(monkeypatch) -> None:
    """Issue 21 (nothing blocks the loop): the DDS process takes a second or more to be ready;
    the node waits for it off the loop, so control cycles go on meanwhile (they stopped for
    the whole start when the wait was on the loop)."""
    from rx90tui.daemon import Daemon
    from rx90tui.ros2.node import Ros2Node
    from rx90tui.ros2.settings import Ros2Settings
    from tests.conftest import make_config

    daemon = Daemon(make_config())
    await daemon.start()
    node = Ros2Node(daemon, Ros2Settings(enabled=True, domain_id=fresh_domain()))
    try:
        daemon.motion.lateness_s.clear()
        await node.start()
        cycles_during_start = len(daemon.motion.lateness_s)
    finally:
        node.stop()
        await daemon.stop()
    assert cycles_during_start >= 10


async def test_a_stalled_dds_process_drops_samples_and_never_stalls_the_control_loop() -> None:
    """The joints go to the DDS process from the control cycle's callback, on the daemon's
    loop: when that process takes nothing (stopped, its socket full), the samples are dropped
    and counted, the cycle goes on; when it reads again, the joints flow again."""
    from rx90tui.daemon import Daemon
    from rx90tui.ros2.node import Ros2Node
    from rx90tui.ros2.settings import Ros2Settings
    from tests.conftest import make_config, wait_for

    daemon = Daemon(make_config())
    await daemon.start()
    node = Ros2Node(daemon, Ros2Settings(enabled=True, domain_id=fresh_domain()))
    pid = resume = None
    try:
        await node.start()
        pid = node._bridge.pid
        os.kill(pid, signal.SIGSTOP)
        # a send that blocked would stop the loop for good: resumed, the test then fails
        resume = threading.Timer(40, os.kill, (pid, signal.SIGCONT))
        resume.start()
        await wait_for(lambda: node.dropped.get("/joint_states", 0) > 0, 60, "a dropped sample")
        cycles, dropped = daemon.motion.cycles, node.dropped["/joint_states"]
        await wait_for(
            lambda: node.dropped["/joint_states"] >= dropped + 50, 30, "50 more dropped samples"
        )
        # the control cycle goes on meanwhile (waited for, not compared at once: a late
        # control thread catches up on missed periods in fewer cycles than their samples)
        await wait_for(
            lambda: daemon.motion.cycles >= cycles + 100, 30, "100 cycles, the process stopped"
        )
        os.kill(pid, signal.SIGCONT)
        pid = None
        published = node.published["/joint_states"]
        await wait_for(
            lambda: node.published["/joint_states"] > published + 20, 30, "joints taken again"
        )
        assert node.restarts == 0  # a slow DDS process is not a dead one
    finally:
        if resume is not None:
            resume.cancel()
        if pid is not None:
            os.kill(pid, signal.SIGCONT)
        node.stop()
        await daemon.stop()
