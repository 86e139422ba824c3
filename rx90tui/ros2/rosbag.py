"""``rx90tui session export FILE --rosbag2 DIR``: a recorded session as a rosbag2 directory.

Written with ``rosbags`` (pure Python, Apache-2.0; the extra ``rx90tui[ros2]``): an MCAP
storage file with ``ros2msg`` schemas and ``cdr`` messages, and ``metadata.yaml`` (rosbag2
metadata version 8), so that ``ros2 bag play DIR`` replays the session into RViz. The messages
are built and serialised by rosbags' own ROS 2 type store (Humble's definitions), never by hand.

Topics, as the live node publishes them (:mod:`rx90tui.ros2.node`), with its QoS offered:

- ``/robot_description`` (``std_msgs/String``) and ``/tf_static``, once at the start,
  transient-local (a player re-latches them);
- ``/joint_states`` and ``/rx90/commanded_joint_states`` (``sensor_msgs/JointState``, URDF
  names and convention) and ``/tf`` (forward kinematics of the measured joints) for every
  recorded ``joints`` event (velocities were not recorded: the field is empty);
- ``/diagnostics``: the ``IHM_Param`` fields, the holds, the robot link and teleoperation at the
  start and at every change;
- ``/rx90/master_pose`` (``geometry_msgs/PoseStamped``): every master-site sample as received,
  in its tracker's frame (``header.frame_id``: the slot, ``opto``, ``fob`` or ``souris``);
- ``/rx90/scene`` (``visualization_msgs/MarkerArray``, transient-local, once at the start): the
  recorded scene's obstacles and the tool, as the live node draws them (:mod:`rx90tui.ros2.scene`;
  the arm's link shapes are the URDF's ``<collision>`` elements);
- ``/rx90/nearest_pair`` (``MarkerArray``, at most 2 Hz of recording time): the nearest pair
  of the commanded joints, computed again from the recorded joints with that scene.

Stamps and log times are the recording's (Unix epoch ns; :func:`rx90tui.record.topics.stamp_ns`).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from rx90tui.arm.collision import CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.arm.rotations import rpy_to_matrix
from rx90tui.arm.settings import ArmSettings
from rx90tui.core.events import (
    HoldChanged,
    JointsSampled,
    ParamChanged,
    SampleReceived,
    StateChanged,
    TeleopStatusChanged,
)
from rx90tui.core.platforms import PLATFORM_KEYS
from rx90tui.record.extras import MissingExtraError, import_extra
from rx90tui.record.format import SessionReader
from rx90tui.record.mcap_export import ExportReport, recorded_arm, recorded_scene
from rx90tui.record.topics import ArmFrames, measured_joints, stamp_ns
from rx90tui.ros2 import diagnostics as d
from rx90tui.ros2.dds import ROS2_EXTRA
from rx90tui.ros2.scene import NEAREST_RATE_HZ, nearest_marker, scene_markers
from rx90tui.scene.settings import SceneSettings

JOINT_STATES = "/joint_states"
COMMANDED = "/rx90/commanded_joint_states"
TF, TF_STATIC = "/tf", "/tf_static"
URDF = "/robot_description"
DIAGNOSTICS = "/diagnostics"
MASTER_POSE = "/rx90/master_pose"
SCENE = "/rx90/scene"
NEAREST = "/rx90/nearest_pair"
SITE_FRAMES = {number: key for key, number in PLATFORM_KEYS.items()}


def _qos(latched: bool) -> Any:
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    never = QosTime(0x7FFFFFFF, 0xFFFFFFFF)  # rmw's "infinite" duration
    return Qos(
        QosHistory.KEEP_LAST,
        1 if latched else 10,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
        never,
        never,
        QosLiveliness.AUTOMATIC,
        never,
        False,
    )


def _quaternion_xyzw(rotation: np.ndarray) -> tuple[float, float, float, float]:
    import pinocchio as pin

    x, y, z, w = pin.Quaternion(rotation).coeffs()
    return float(x), float(y), float(z), float(w)


class _Bag:
    """The writer, its connections and messages, with rosbags' type store."""

    def __init__(self, out: Path, frames: ArmFrames, report: ExportReport) -> None:
        rosbags = import_extra("rosbags", "rosbags (the rosbag2 library)", ROS2_EXTRA)
        del rosbags
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_HUMBLE)
        self.types = self.store.types
        self.writer = Writer(out, version=8, storage_plugin=StoragePlugin.MCAP)
        self.report = report
        self.frames = frames
        self.model = frames.model
        self.names = list(self.model.pinocchio_model.names)[1:7]
        self._zero = self.model.to_model(np.zeros(6))
        self._connections: dict[str, Any] = {}
        self.movable = {
            (j.find("parent").get("link", ""), j.find("child").get("link", ""))  # type: ignore[union-attr]
            for j in ET.fromstring(frames.urdf_text).iter("joint")
            if j.get("type") != "fixed"
        }

    def open(self) -> None:
        self.writer.open()
        for topic, msgtype, latched in (
            (URDF, "std_msgs/msg/String", True),
            (TF_STATIC, "tf2_msgs/msg/TFMessage", True),
            (JOINT_STATES, "sensor_msgs/msg/JointState", False),
            (COMMANDED, "sensor_msgs/msg/JointState", False),
            (TF, "tf2_msgs/msg/TFMessage", False),
            (DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", False),
            (MASTER_POSE, "geometry_msgs/msg/PoseStamped", False),
            (SCENE, "visualization_msgs/msg/MarkerArray", True),
            (NEAREST, "visualization_msgs/msg/MarkerArray", False),
        ):
            self._connections[topic] = self.writer.add_connection(
                topic, msgtype, typestore=self.store, offered_qos_profiles=[_qos(latched)]
            )
            self.report.counts[topic] = 0

    def close(self) -> None:
        self.writer.close()

    def write(self, topic: str, message: Any, ns: int) -> None:
        connection = self._connections[topic]
        self.writer.write(connection, ns, self.store.serialize_cdr(message, connection.msgtype))
        self.report.counts[topic] += 1

    # -- messages -----------------------------------------------------------------------------
    def header(self, ns: int, frame_id: str = "") -> Any:
        t = self.types
        sec, nanosec = divmod(max(0, ns), 1_000_000_000)
        return t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
        )

    def joint_state(self, q_user: Any, ns: int) -> Any:
        return self.types["sensor_msgs/msg/JointState"](
            header=self.header(ns),
            name=self.names,
            position=np.asarray(self.model.to_model(q_user), dtype=np.float64),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )

    def transforms(self, q_user: Any, ns: int, movable: bool) -> Any:
        t = self.types
        out = []
        for tf in self.frames.transforms(q_user):
            if ((tf.parent, tf.child) in self.movable) != movable:
                continue
            out.append(
                t["geometry_msgs/msg/TransformStamped"](
                    header=self.header(ns, tf.parent),
                    child_frame_id=tf.child,
                    transform=t["geometry_msgs/msg/Transform"](
                        translation=t["geometry_msgs/msg/Vector3"](*tf.xyz),
                        rotation=t["geometry_msgs/msg/Quaternion"](*tf.quat_xyzw),
                    ),
                )
            )
        return t["tf2_msgs/msg/TFMessage"](transforms=out)

    def diagnostics(self, statuses: list[dict[str, Any]], ns: int) -> Any:
        t = self.types
        return t["diagnostic_msgs/msg/DiagnosticArray"](
            header=self.header(ns),
            status=[
                t["diagnostic_msgs/msg/DiagnosticStatus"](
                    level=s["level"],
                    name=s["name"],
                    message=s["message"],
                    hardware_id="rx90",
                    values=[
                        t["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in s["values"]
                    ],
                )
                for s in statuses
            ],
        )

    def markers(self, markers: list[dict[str, Any]], ns: int) -> Any:
        """A ``MarkerArray`` of :mod:`rx90tui.ros2.scene`'s plain markers."""
        t = self.types
        out = []
        for k in markers:
            x, y, z, qx, qy, qz, qw = k["pose"]
            r, g, b, a = k["rgba"]
            out.append(
                t["visualization_msgs/msg/Marker"](
                    header=self.header(ns, k["frame"]),
                    ns=k["ns"],
                    id=k["id"],
                    type=k["type"],
                    action=k["action"],
                    pose=t["geometry_msgs/msg/Pose"](
                        position=t["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                        orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
                    ),
                    scale=t["geometry_msgs/msg/Vector3"](*k["scale"]),
                    color=t["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=a),
                    lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
                    frame_locked=False,
                    points=[t["geometry_msgs/msg/Point"](*p) for p in k["points"]],
                    colors=[],
                    texture_resource="",
                    texture=t["sensor_msgs/msg/CompressedImage"](
                        header=self.header(0), format="", data=np.zeros(0, dtype=np.uint8)
                    ),
                    uv_coordinates=[],
                    text=k["text"],
                    mesh_resource="",
                    mesh_file=t["visualization_msgs/msg/MeshFile"](
                        filename="", data=np.zeros(0, dtype=np.uint8)
                    ),
                    mesh_use_embedded_materials=False,
                )
            )
        return t["visualization_msgs/msg/MarkerArray"](markers=out)

    def pose(self, sample: SampleReceived, ns: int) -> Any | None:
        values = sample.values
        if len(values) != 7 or not all(np.isfinite(values)):
            return None
        t = self.types
        _site_time, x, y, z, phi, theta, psi = values
        qx, qy, qz, qw = _quaternion_xyzw(rpy_to_matrix(phi, theta, psi))
        return t["geometry_msgs/msg/PoseStamped"](
            header=self.header(ns, SITE_FRAMES.get(sample.site, f"site{sample.site}")),
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                orientation=t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            ),
        )


def export_rosbag2(
    path: str | Path, out: str | Path, arm: ArmSettings, scene: SceneSettings | None = None
) -> ExportReport:
    """Write session ``path`` as the rosbag2 directory ``out`` (which must not exist);
    ``arm`` and ``scene``: the settings used when the session's header has none usable (no
    scene: the default one). Raises
    :class:`MissingExtraError`, :class:`~rx90tui.record.format.SessionFormatError`,
    ``FileExistsError``, ``OSError``."""
    out = Path(out)
    if out.exists():
        raise FileExistsError(f"{out} exists: rosbag2 writes a new directory (remove it first)")
    reader = SessionReader(path)
    header = reader.header
    anchor_t, anchor_wall = float(header.get("t", 0.0)), float(header.get("wall", 0.0))
    settings, note = recorded_arm(header, arm)
    frames = ArmFrames(ArmModel(settings))
    report = ExportReport(arm_note=note)
    bag = _Bag(out, frames, report)
    collision = CollisionModel(frames.model, recorded_scene(header, scene or SceneSettings()))
    next_nearest = -math.inf
    initial = header.get("initial") or {}
    fields: dict[str, Any] = dict(initial.get("fields") or {})
    holds: dict[str, tuple[str, str, str]] = {}
    teleop = ("idle", "")

    def statuses() -> list[dict[str, Any]]:
        return [
            d.params_status(fields),
            d.holds_status(holds.values()),
            d.robot_link_status(int(fields.get("RX90_Stat", 0)), fields.get("RobotRX90", 0)),
            d.teleop_status(*teleop),
        ]

    start_ns = stamp_ns(anchor_t, anchor_t, anchor_wall)
    bag.open()
    try:
        bag.write(URDF, bag.types["std_msgs/msg/String"](data=frames.urdf_text), start_ns)
        bag.write(TF_STATIC, bag.transforms(np.zeros(6), start_ns, movable=False), start_ns)
        bag.write(DIAGNOSTICS, bag.diagnostics(statuses(), start_ns), start_ns)
        bag.write(SCENE, bag.markers(scene_markers(collision), start_ns), start_ns)
        for event in reader:
            ns = stamp_ns(event.t, anchor_t, anchor_wall)
            payload = event.payload
            if isinstance(payload, JointsSampled):
                q = measured_joints(payload)
                if q is None:
                    continue
                bag.write(JOINT_STATES, bag.joint_state(q, ns), ns)
                commanded = payload.commanded_rad
                if len(commanded) == 6 and all(np.isfinite(commanded)):
                    bag.write(COMMANDED, bag.joint_state(commanded, ns), ns)
                    if event.t >= next_nearest:
                        next_nearest = event.t + 1.0 / NEAREST_RATE_HZ
                        line = nearest_marker(collision.proximity(np.asarray(commanded)))
                        if line is not None:
                            bag.write(NEAREST, bag.markers([line], ns), ns)
                bag.write(TF, bag.transforms(q, ns, movable=True), ns)
            elif isinstance(payload, SampleReceived):
                pose = bag.pose(payload, ns)
                if pose is not None:
                    bag.write(MASTER_POSE, pose, ns)
            elif isinstance(
                payload, ParamChanged | StateChanged | HoldChanged | TeleopStatusChanged
            ):
                if isinstance(payload, ParamChanged | StateChanged):
                    fields[payload.name] = payload.new
                elif isinstance(payload, HoldChanged):
                    if payload.active:
                        holds[payload.name] = (payload.name, payload.hold_kind, payload.reason)
                    else:
                        holds.pop(payload.name, None)
                else:
                    teleop = (payload.status, payload.detail)
                bag.write(DIAGNOSTICS, bag.diagnostics(statuses(), ns), ns)
    finally:
        bag.close()
    report.problems = reader.problems
    return report


__all__ = ["MissingExtraError", "export_rosbag2"]
