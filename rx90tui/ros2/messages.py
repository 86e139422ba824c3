"""The ROS 2 messages the cell speaks, as DDS types: defined here once.

Each class follows its ROS 2 message definition field for field (the ``.msg`` files of
``ros2/common_interfaces`` — ``std_msgs``, ``sensor_msgs``, ``geometry_msgs``,
``diagnostic_msgs``, ``trajectory_msgs``, ``visualization_msgs`` —, ``ros2/rcl_interfaces`` for ``builtin_interfaces``,
``ros2/geometry2`` for ``tf2_msgs`` and ``ros-controls/control_msgs`` for ``JointJog``), in the
form ``rosidl`` gives it on DDS (ROS 2 design, "Topic and Service name mapping to DDS" and the
``rosidl_generator_dds_idl`` mapping):

- type ``pkg/msg/Name`` is the DDS type ``pkg::msg::dds_::Name_`` (the ``typename`` below);
- ROS ``string`` is an IDL ``string``, ``T[]`` a ``sequence<T>``, ``byte`` an ``octet``,
  ``float64`` a ``double``; nested messages are nested structs;
- every type is *final* (``@final``): it is written in classic CDR (XCDR1), the encoding
  ``rmw_cyclonedds_cpp`` and ``rmw_fastrtps_cpp`` read — the writers and readers of
  :mod:`rx90tui.ros2.dds` ask for that representation explicitly.

Topic ``X`` is DDS topic ``rt/X`` (:func:`dds_topic`).
"""

# no ``from __future__ import annotations``: cyclonedds reads the field types at run time
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import byte, float32, float64, int32, sequence, uint8, uint32

#: DDS topics of ROS 2 topics carry this prefix ("rt": ROS topic).
ROS_TOPIC_PREFIX = "rt"


def dds_topic(ros_topic: str) -> str:
    """The DDS topic of an absolute ROS 2 topic: ``/joint_states`` → ``rt/joint_states``."""
    return ROS_TOPIC_PREFIX + "/" + ros_topic.lstrip("/")


def ros_type_name(dds_type_name: str) -> str:
    """``sensor_msgs::msg::dds_::JointState_`` → ``sensor_msgs/msg/JointState``."""
    pkg, kind, _dds, name = dds_type_name.split("::")
    return f"{pkg}/{kind}/{name.rstrip('_')}"


# -- builtin_interfaces ------------------------------------------------------------------------
@dataclass
@final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    """builtin_interfaces/msg/Time: ``sec`` since the Unix epoch, and ``nanosec``."""

    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
@final
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    """builtin_interfaces/msg/Duration."""

    sec: int32 = 0
    nanosec: uint32 = 0


# -- std_msgs ----------------------------------------------------------------------------------
@dataclass
@final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    """std_msgs/msg/Header."""

    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
@final
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    """std_msgs/msg/String."""

    data: str = ""


# -- sensor_msgs -------------------------------------------------------------------------------
@dataclass
@final
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    """sensor_msgs/msg/JointState: positions (rad), velocities (rad/s), efforts (N·m)."""

    header: Header = field(default_factory=Header)
    name: sequence[str] = field(default_factory=list)
    position: sequence[float64] = field(default_factory=list)
    velocity: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)


# -- geometry_msgs -----------------------------------------------------------------------------
@dataclass
@final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
@final
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
@final
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    """geometry_msgs/msg/Quaternion (the ROS default is the identity: w = 1)."""

    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
@final
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
@final
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
@final
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
@final
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    """geometry_msgs/msg/TransformStamped: ``child_frame_id`` in ``header.frame_id``."""

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass
@final
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    """geometry_msgs/msg/Twist: ``linear`` (m/s), ``angular`` (rad/s)."""

    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
@final
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


# -- tf2_msgs ----------------------------------------------------------------------------------
@dataclass
@final
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped] = field(default_factory=list)


# -- diagnostic_msgs ---------------------------------------------------------------------------
#: diagnostic_msgs/msg/DiagnosticStatus levels
DIAG_OK, DIAG_WARN, DIAG_ERROR, DIAG_STALE = 0, 1, 2, 3


@dataclass
@final
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str = ""
    value: str = ""


@dataclass
@final
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    """diagnostic_msgs/msg/DiagnosticStatus: ``level`` OK 0, WARN 1, ERROR 2, STALE 3."""

    level: byte = DIAG_OK
    name: str = ""
    message: str = ""
    hardware_id: str = ""
    values: sequence[KeyValue] = field(default_factory=list)


@dataclass
@final
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header = field(default_factory=Header)
    status: sequence[DiagnosticStatus] = field(default_factory=list)


# -- control_msgs, trajectory_msgs -------------------------------------------------------------
@dataclass
@final
class JointJog(IdlStruct, typename="control_msgs::msg::dds_::JointJog_"):
    """control_msgs/msg/JointJog: per named joint a ``displacements`` (rad) or ``velocities``
    (rad/s) entry; ``duration`` (s) of the displacement."""

    header: Header = field(default_factory=Header)
    joint_names: sequence[str] = field(default_factory=list)
    displacements: sequence[float64] = field(default_factory=list)
    velocities: sequence[float64] = field(default_factory=list)
    duration: float64 = 0.0


@dataclass
@final
class JointTrajectoryPoint(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectoryPoint_"):
    positions: sequence[float64] = field(default_factory=list)
    velocities: sequence[float64] = field(default_factory=list)
    accelerations: sequence[float64] = field(default_factory=list)
    effort: sequence[float64] = field(default_factory=list)
    time_from_start: Duration = field(default_factory=Duration)


@dataclass
@final
class JointTrajectory(IdlStruct, typename="trajectory_msgs::msg::dds_::JointTrajectory_"):
    header: Header = field(default_factory=Header)
    joint_names: sequence[str] = field(default_factory=list)
    points: sequence[JointTrajectoryPoint] = field(default_factory=list)


# -- visualization_msgs (Humble, Jazzy, Rolling: with the texture and mesh_file fields) ------
@dataclass
@final
class ColorRGBA(IdlStruct, typename="std_msgs::msg::dds_::ColorRGBA_"):
    """std_msgs/msg/ColorRGBA: 0..1 each."""

    r: float32 = 0.0
    g: float32 = 0.0
    b: float32 = 0.0
    a: float32 = 0.0


@dataclass
@final
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    """sensor_msgs/msg/CompressedImage (a Marker's ``texture``; empty here)."""

    header: Header = field(default_factory=Header)
    format: str = ""
    data: sequence[uint8] = field(default_factory=list)


@dataclass
@final
class UVCoordinate(IdlStruct, typename="visualization_msgs::msg::dds_::UVCoordinate_"):
    u: float32 = 0.0
    v: float32 = 0.0


@dataclass
@final
class MeshFile(IdlStruct, typename="visualization_msgs::msg::dds_::MeshFile_"):
    filename: str = ""
    data: sequence[uint8] = field(default_factory=list)


#: visualization_msgs/msg/Marker types and actions
MARKER_CUBE, MARKER_SPHERE, MARKER_CYLINDER, MARKER_LINE_LIST = 1, 2, 3, 5
MARKER_ADD, MARKER_DELETEALL = 0, 3


@dataclass
@final
class Marker(IdlStruct, typename="visualization_msgs::msg::dds_::Marker_"):
    """visualization_msgs/msg/Marker (ROS 2 Humble and later: ``Marker.msg`` of
    ``ros2/common_interfaces``): a shape (``type``) at ``pose`` in ``header.frame_id``,
    ``scale`` its size (m; a cube's extents, a cylinder's diameters and height, a line's
    width in ``scale.x``), ``lifetime`` 0: forever."""

    header: Header = field(default_factory=Header)
    ns: str = ""
    id: int32 = 0
    type: int32 = 0
    action: int32 = MARKER_ADD
    pose: Pose = field(default_factory=Pose)
    scale: Vector3 = field(default_factory=Vector3)
    color: ColorRGBA = field(default_factory=ColorRGBA)
    lifetime: Duration = field(default_factory=Duration)
    frame_locked: bool = False
    points: sequence[Point] = field(default_factory=list)
    colors: sequence[ColorRGBA] = field(default_factory=list)
    texture_resource: str = ""
    texture: CompressedImage = field(default_factory=CompressedImage)
    uv_coordinates: sequence[UVCoordinate] = field(default_factory=list)
    text: str = ""
    mesh_resource: str = ""
    mesh_file: MeshFile = field(default_factory=MeshFile)
    mesh_use_embedded_materials: bool = False


@dataclass
@final
class MarkerArray(IdlStruct, typename="visualization_msgs::msg::dds_::MarkerArray_"):
    markers: sequence[Marker] = field(default_factory=list)


# -- the streams' encoders ---------------------------------------------------------------------
#: The encapsulation header of classic CDR, little endian (XCDR1 ``CDR_LE``, options 0).
CDR_LE_HEADER = b"\x00\x01\x00\x00"
_TIME = struct.Struct("<iI")
_U32 = struct.Struct("<I")


class _Cdr:
    """Classic CDR (XCDR1) bytes of a message body, built once: each primitive aligned to
    its size (8-byte types to 8) from the body's start, as :meth:`IdlStruct.serialize` does."""

    def __init__(self, offset: int = 0) -> None:
        self.data = bytearray()
        self.offset = offset

    def align(self, size: int) -> None:
        pad = -(self.offset + len(self.data)) % size
        self.data += b"\0" * pad

    def u32(self, value: int) -> None:
        self.align(4)
        self.data += _U32.pack(value)

    def string(self, text: str) -> None:
        raw = text.encode("utf-8") + b"\0"
        self.u32(len(raw))
        self.data += raw

    def take(self) -> bytes:
        out, self.offset = bytes(self.data), self.offset + len(self.data)
        self.data = bytearray()
        return out


def cdr(message: IdlStruct) -> bytes:
    """A message's sample as ``DataWriter.write`` sends it: XCDR1, zeros to a multiple of 4."""
    data = message.serialize(use_version_2=False)
    return data + b"\0" * (-len(data) % 4)


class JointStateEncoder:
    """``sensor_msgs/JointState`` samples of fixed joint names, in a few microseconds.

    The DDS process writes ``/joint_states`` at 100 Hz (:mod:`rx90tui.ros2.streams`);
    cyclonedds' generic serializer takes ~0.1 ms per message. The names and the frame id never
    change, so every byte but the stamp and the 2 × n doubles is built once here. Same bytes as ``JointState(...).serialize(use_version_2=False)`` (the tests compare).
    """

    def __init__(self, names: Sequence[str], frame_id: str = "") -> None:
        n = self.n = len(names)
        cdr = _Cdr(offset=_TIME.size)  # after the stamp
        cdr.string(frame_id)
        cdr.u32(n)
        for name in names:
            cdr.string(name)
        cdr.u32(n)  # position
        cdr.align(8)
        self._names = cdr.take()
        cdr.offset += 8 * n
        cdr.u32(n)  # velocity
        cdr.align(8)
        self._velocity = cdr.take()
        cdr.offset += 8 * n
        cdr.u32(0)  # effort: empty
        self._tail = cdr.take()
        self._doubles = struct.Struct(f"<{n}d")
        self._pad = b"\0" * (-cdr.offset % 4)

    def encode(self, stamp_ns: int, position: Sequence[float], velocity: Sequence[float]) -> bytes:
        """The sample (header included) of a stamp (ns since the Unix epoch) and n + n values."""
        sec, nanosec = divmod(max(0, int(stamp_ns)), 1_000_000_000)
        return b"".join(
            (
                CDR_LE_HEADER,
                _TIME.pack(sec, nanosec),
                self._names,
                self._doubles.pack(*position),
                self._velocity,
                self._doubles.pack(*velocity),
                self._tail,
                self._pad,
            )
        )


class TFMessageEncoder:
    """``tf2_msgs/TFMessage`` samples of fixed (parent, child) frame pairs: as
    :class:`JointStateEncoder`, only the stamp and 7 doubles per transform change.

    ``encode`` takes one ``(x, y, z, qx, qy, qz, qw)`` per pair, in order.
    """

    _POSE = struct.Struct("<7d")

    def __init__(self, pairs: Sequence[tuple[str, str]]) -> None:
        cdr = _Cdr()
        cdr.u32(len(pairs))
        self._head = cdr.take()
        self._frames: list[bytes] = []
        for parent, child in pairs:  # each starts 4-aligned: after a u32 or 8-aligned doubles
            cdr.offset += _TIME.size
            cdr.string(parent)
            cdr.string(child)
            cdr.align(8)
            self._frames.append(cdr.take())
            cdr.offset += self._POSE.size
        self._pad = b"\0" * (-cdr.offset % 4)

    def encode(self, stamp_ns: int, poses: Sequence[Sequence[float]]) -> bytes:
        """The sample (header included) of a stamp (ns since the Unix epoch) and the poses."""
        sec, nanosec = divmod(max(0, int(stamp_ns)), 1_000_000_000)
        stamp = _TIME.pack(sec, nanosec)
        pack = self._POSE.pack
        parts = [CDR_LE_HEADER, self._head]
        for frames, pose in zip(self._frames, poses, strict=True):
            parts += (stamp, frames, pack(*pose))
        parts.append(self._pad)
        return b"".join(parts)


# -- stamps ------------------------------------------------------------------------------------
def ros_time(ns: int) -> Time:
    """A ROS time from nanoseconds since the Unix epoch (never negative)."""
    sec, nanosec = divmod(max(0, int(ns)), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def time_ns(stamp: Time | Duration) -> int:
    """Nanoseconds of a ROS time or duration."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


__all__ = [
    "DIAG_ERROR",
    "DIAG_OK",
    "DIAG_STALE",
    "DIAG_WARN",
    "DiagnosticArray",
    "DiagnosticStatus",
    "Duration",
    "Header",
    "CDR_LE_HEADER",
    "JointJog",
    "JointState",
    "JointStateEncoder",
    "JointTrajectory",
    "JointTrajectoryPoint",
    "KeyValue",
    "Point",
    "Pose",
    "PoseStamped",
    "Quaternion",
    "String",
    "TFMessage",
    "TFMessageEncoder",
    "Time",
    "Transform",
    "TransformStamped",
    "Twist",
    "TwistStamped",
    "Vector3",
    "cdr",
    "dds_topic",
    "ros_time",
    "ros_type_name",
    "time_ns",
]
