"""``rx90tui session export FILE --rosbag2 DIR``: a recorded session as a rosbag2 directory,
read back with rosbags' reader (as ``ros2 bag`` reads it: metadata.yaml, an MCAP storage file,
ros2msg schemas, cdr messages) — the joint states equal the recorded ones."""

from __future__ import annotations

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

from rx90tui.arm.collision import TOOL_BODY, CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.config import parse_config
from rx90tui.core.events import JointsSampled, SampleReceived
from rx90tui.record.format import read_session
from rx90tui.scene.settings import DEFAULT_TABLE_SIZE_M
from tests.procs import rx90tui
from tests.test_record_mcap import moving_session  # noqa: F401  (the fixture)

STORE = get_typestore(Stores.ROS2_HUMBLE)
MODEL = ArmModel(parse_config({}).arm)


def yaml_storage(path) -> str:
    """The storage plugin metadata.yaml names."""
    for line in (path / "metadata.yaml").read_text().splitlines():
        if "storage_identifier:" in line:
            return line.split(":", 1)[1].strip()
    return ""


def read_bag(path):
    with Reader(path) as reader:
        storage = yaml_storage(path)
        topics = {c.topic: c for c in reader.connections}
        messages = [
            (c.topic, ns, STORE.deserialize_cdr(raw, c.msgtype)) for c, ns, raw in reader.messages()
        ]
    return storage, topics, messages


def test_the_joint_states_are_the_recorded_ones(moving_session, tmp_path):  # noqa: F811
    out = tmp_path / "bag"
    done = rx90tui("session", "export", str(moving_session), "--rosbag2", str(out))
    assert done.returncode == 0, done.stderr
    assert (out / "metadata.yaml").is_file() and list(out.glob("*.mcap"))
    storage, topics, messages = read_bag(out)
    assert storage == "mcap"
    assert topics["/joint_states"].msgtype == "sensor_msgs/msg/JointState"
    assert topics["/tf"].msgtype == "tf2_msgs/msg/TFMessage"
    assert topics["/rx90/master_pose"].msgtype == "geometry_msgs/msg/PoseStamped"
    assert "transient_local" in str(topics["/robot_description"].ext.offered_qos_profiles).lower()
    events = read_session(moving_session).events
    recorded = [e for e in events if isinstance(e.payload, JointsSampled)]
    states = [m for t, _ns, m in messages if t == "/joint_states"]
    assert len(states) == len(recorded) == 100
    for state, event in zip(states, recorded, strict=True):
        assert list(state.name) == [f"joint{i}" for i in range(1, 7)]
        assert np.allclose(MODEL.from_model(state.position), event.payload.measured_rad, atol=1e-12)
        assert abs(state.header.stamp.sec + state.header.stamp.nanosec * 1e-9 - event.wall) < 1e-3
    commanded = [m for t, _ns, m in messages if t == "/rx90/commanded_joint_states"]
    assert np.allclose(MODEL.from_model(commanded[-1].position), recorded[-1].payload.commanded_rad)
    samples = [e for e in events if isinstance(e.payload, SampleReceived)]
    poses = [m for t, _ns, m in messages if t == "/rx90/master_pose"]
    assert len(poses) == len(samples)
    assert np.isclose(poses[-1].pose.position.x, samples[-1].payload.values[1])
    urdf = [m for t, _ns, m in messages if t == "/robot_description"]
    assert len(urdf) == 1 and "<robot" in urdf[0].data
    diagnostics = [m for t, _ns, m in messages if t == "/diagnostics"]
    holds = [s.message for m in diagnostics for s in m.status if s.name == "rx90tui: holds"]
    assert any("watchdog" in h for h in holds) and holds[-1] == "no hold"
    times = [ns for _t, ns, _m in messages]
    assert times == sorted(times)


def test_an_existing_directory_is_refused(moving_session, tmp_path):  # noqa: F811
    out = tmp_path / "bag"
    out.mkdir()
    done = rx90tui("session", "export", str(moving_session), "--rosbag2", str(out))
    assert done.returncode == 1 and "exists" in done.stderr and "Traceback" not in done.stderr


def test_the_scene_and_the_nearest_pair_are_markers_for_rviz(moving_session, tmp_path):  # noqa: F811
    out = tmp_path / "bag"
    done = rx90tui("session", "export", str(moving_session), "--rosbag2", str(out))
    assert done.returncode == 0, done.stderr
    _storage, topics, messages = read_bag(out)
    assert topics["/rx90/scene"].msgtype == "visualization_msgs/msg/MarkerArray"
    assert "transient_local" in str(topics["/rx90/scene"].ext.offered_qos_profiles).lower()
    (scene,) = [m for t, _ns, m in messages if t == "/rx90/scene"]
    markers = list(scene.markers)
    assert markers[0].action == 3  # DELETEALL: a new scene replaces the old one in RViz
    # the default scene's table, a box where the collision model has it, in the URDF's root
    collision = CollisionModel(MODEL, parse_config({}).scene)
    body = next(b for b in collision.bodies if b.name == "table")
    placement = collision.geometry_model.geometryObjects[body.index].placement
    (table,) = [k for k in markers if k.text == "table"]
    assert table.type == 1 and table.header.frame_id == "world" and table.ns == "rx90/scene"
    assert np.allclose([table.scale.x, table.scale.y, table.scale.z], DEFAULT_TABLE_SIZE_M)
    position = table.pose.position
    assert np.allclose([position.x, position.y, position.z], placement.translation)
    # the tool, when [arm] has one (it is not in the URDF): a cylinder and two end spheres
    tool = [2, 2, 3] if any(b.name == TOOL_BODY for b in collision.bodies) else []
    assert sorted(k.type for k in markers if k.ns == "rx90/tool") == tool
    nearest = [m.markers[0] for t, _ns, m in messages if t == "/rx90/nearest_pair"]
    assert nearest, "no nearest pair"
    recorded = [
        e for e in read_session(moving_session).events if isinstance(e.payload, JointsSampled)
    ]
    expected = collision.proximity(np.asarray(recorded[0].payload.commanded_rad))
    line = nearest[0]
    assert line.type == 5 and len(line.points) == 2 and line.header.frame_id == "world"
    a, b = ([p.x, p.y, p.z] for p in line.points)
    assert np.allclose(a, expected.point_a_m) and np.allclose(b, expected.point_b_m)
    assert line.text == expected.describe()
