"""``rx90tui session export FILE --mcap OUT``: a recorded session read back with the ``mcap``
reader, as Foxglove reads it — every topic with its schema, as many messages as events, time
stamps that never go back, and link frames that are the model's forward kinematics."""

from __future__ import annotations

import json
import sys
from collections import Counter

import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader

from rx90tui.arm.model import ArmModel
from rx90tui.config import parse_config
from rx90tui.core.events import JointsSampled, MoveReported, SafetyActed, SampleReceived
from rx90tui.record.format import read_session
from rx90tui.record.recorder import Recorder
from tests.procs import rx90tui
from tests.test_record_session import ScriptedDaemon


@pytest.fixture
def moving_session(tmp_path):
    """2 s: the arm sweeping every joint (telemetry 50 Hz), samples at 100 Hz, Retard set to
    0.1 s at 1 s, a hold, a safety event, a move order, a log line, a rejected line."""
    daemon = ScriptedDaemon()
    path = tmp_path / "moving.jsonl"
    recorder = Recorder(daemon.recording_source(), path)
    recorder.start()
    bus, clock, state = daemon.bus, daemon.clock, daemon.state
    for i in range(200):
        clock.t = 100.0 + i * 0.01
        values = (clock.t, 0.3 + 0.001 * i, 0.0, 0.2, 0.0, 0.0, 0.0)
        bus.publish(SampleReceived(0, " ".join(map(repr, values)), values), "site 0")
        if i % 2 == 0:
            s = i / 200
            q = (0.5 * s, -1.2 + 0.4 * s, 2.0 - 0.5 * s, 0.8 * s, 1.0 - 0.3 * s, -1.5 * s)
            bus.publish(JointsSampled(clock.t, tuple(v + 0.01 for v in q), q), "arm")
        if i == 100:
            state.set_params({"Retard": 0.1}, "console")
        if i == 120:
            state.add_hold("watchdog", "transient", "no sample for 120 ms")
            bus.publish(SafetyActed("watchdog", "no sample for 120 ms"), "teleop")
        if i == 150:
            state.clear_hold("watchdog")
            bus.publish(MoveReported("rejected", reason="SiteM is 0"), "console")
            state.reject("p3", "ihm 127.0.0.1:4000", "unknown first token", "42 1 2")
    clock.t = 102.0
    recorder.stop()
    return path


def read_mcap(path):
    """(summary, [(topic, schema name, log_time, decoded JSON)], attachments)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = [
            (channel.topic, schema.name, message.log_time, json.loads(message.data))
            for schema, channel, message in reader.iter_messages(log_time_order=False)
        ]
        attachments = {a.name: a for a in reader.iter_attachments()}
    return summary, messages, attachments


def test_every_event_is_on_its_kind_topic_with_its_schema_in_time_order(moving_session, tmp_path):
    out = tmp_path / "moving.mcap"
    result = rx90tui("session", "export", str(moving_session), "--mcap", str(out))
    assert result.returncode == 0, result.stderr
    assert f"written to {out}" in result.stderr

    summary, messages, attachments = read_mcap(out)
    session = read_session(moving_session)
    by_kind = Counter(event.kind for event in session.events)
    assert {"joints", "sample", "param", "hold", "safety", "move", "rejected"} <= set(by_kind)
    counts = Counter(topic for topic, _, _, _ in messages)
    for kind, n in by_kind.items():
        assert counts[f"/rx90/{kind}"] == n, kind  # one message per recorded event
    assert counts["/tf"] == by_kind["joints"] and counts["/robot_description"] == 1

    # every channel has its schema: JSON messages, a JSON schema naming the event class
    schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    for schema in schemas.values():
        assert schema.encoding == "jsonschema"
        assert json.loads(schema.data)["type"] == "object"
    assert schemas["/rx90/joints"].name == "rx90tui.JointsSampled"
    assert schemas["/rx90/hold"].name == "rx90tui.HoldChanged"
    assert schemas["/tf"].name == "foxglove.FrameTransforms"
    joints_schema = json.loads(schemas["/rx90/joints"].data)
    assert joints_schema["properties"]["measured"] == {"type": "array", "items": {"type": "number"}}
    assert set(joints_schema["required"]) == {"source", "t", "commanded", "measured"}
    assert all(c.message_encoding == "json" for c in summary.channels.values())

    # the messages are the recorded data, under the recorded names, with their source
    recorded = [e for e in session.events if e.kind == "hold"]
    holds = [m for topic, _, _, m in messages if topic == "/rx90/hold"]
    assert [(m["name"], m["kind"], m["active"]) for m in holds] == [
        (e.payload.name, e.payload.hold_kind, e.payload.active) for e in recorded
    ]
    assert all(m["source"] for topic, _, _, m in messages if topic.startswith("/rx90/"))

    # stamps: Unix ns anchored at the recording's start, never going back
    stamps = [t for _, _, t, _ in messages]
    assert stamps == sorted(stamps)
    start_ns = round(session.header["wall"] * 1e9)
    first_joints = next(e for e in session.events if e.kind == "joints")
    joint_stamps = [t for topic, _, t, _ in messages if topic == "/rx90/joints"]
    expected = start_ns + (first_joints.t - session.header["t"]) * 1e9
    assert joint_stamps[0] == pytest.approx(expected, abs=1e3)

    # the URDF is embedded: topic, attachment and metadata
    urdf = next(m for topic, _, _, m in messages if topic == "/robot_description")["data"]
    assert '<robot name="staubli_rx90">' in urdf
    assert attachments["rx90.urdf"].data.decode() == urdf

    # the delayed samples: before Retard was set, at arrival; after, 0.1 s later
    delayed = [
        (t, m["values"][0]) for topic, _, t, m in messages if topic == "/rx90/sample_delayed"
    ]
    lags = [(t - start_ns) / 1e9 - (site_t - session.header["t"]) for t, site_t in delayed]
    assert lags[0] == pytest.approx(0.0, abs=1e-6) and lags[-1] == pytest.approx(0.1, abs=1e-6)


def in_world(tree: dict, frame: str) -> pin.SE3:
    """``frame``'s placement in world, composing the transforms of ``tree`` (child → (parent,
    transform)) as Foxglove does."""
    if frame == "world":
        return pin.SE3.Identity()
    parent, tf = tree[frame]
    r, p = tf["rotation"], tf["translation"]
    quat = pin.Quaternion(r["w"], r["x"], r["y"], r["z"])
    return in_world(tree, parent) * pin.SE3(quat.matrix(), np.array([p["x"], p["y"], p["z"]]))


def test_the_frames_are_the_models_forward_kinematics(moving_session, tmp_path):
    out = tmp_path / "moving.mcap"
    assert rx90tui("session", "export", str(moving_session), "--mcap", str(out)).returncode == 0
    _, messages, _ = read_mcap(out)
    joints = [m for topic, _, _, m in messages if topic == "/rx90/joints"]
    frames = [m for topic, _, _, m in messages if topic == "/tf"]
    model = ArmModel(parse_config({}).arm)
    for i in (0, 33, 66, 99):  # sampled instants across the sweep
        tree = {tf["child_frame_id"]: (tf["parent_frame_id"], tf) for tf in frames[i]["transforms"]}
        q = joints[i]["measured"]
        flange, tool = model.flange_pose(q), model.fk(q)
        composed = in_world(tree, "flange")
        assert np.allclose(composed.translation, flange.position_m, atol=1e-9)
        assert np.allclose(composed.rotation, flange.rotation, atol=1e-9)
        assert np.allclose(in_world(tree, "tool").translation, tool.position_m, atol=1e-9)
        assert {"link1", "link6", "mounting_face"} <= set(tree)
        ns = frames[i]["transforms"][0]["timestamp"]
        assert ns["sec"] > 1_600_000_000 and 0 <= ns["nsec"] < 1_000_000_000


def test_without_the_sdk_the_export_names_the_extra_and_writes_nothing(moving_session, tmp_path):
    out = tmp_path / "moving.mcap"
    blocked = (
        "import sys; sys.modules['foxglove'] = None;"
        "from rx90tui.commands import main; sys.exit(main(sys.argv[1:]))"
    )
    import subprocess

    result = subprocess.run(
        [
            sys.executable,
            "-c",
            blocked,
            "session",
            "export",
            str(moving_session),
            "--mcap",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert "pip install 'rx90tui[foxglove]'" in result.stderr
    assert not out.exists()
