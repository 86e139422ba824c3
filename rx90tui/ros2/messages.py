"""The ROS 2 messages the cell speaks, as DDS types: defined here once.

Each class follows its ROS 2 message definition field for field (the ``.msg`` files of
``ros2/common_interfaces`` — ``std_msgs``, ``sensor_msgs``, ``geometry_msgs``,
``diagnostic_msgs``, ``trajectory_msgs`` —, ``ros2/rcl_interfaces`` for ``builtin_interfaces``,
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
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.annotations import final
from cyclonedds.idl.types import byte, float64, int32, sequence, uint32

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
    "JointJog",
    "JointState",
    "JointTrajectory",
    "JointTrajectoryPoint",
    "KeyValue",
    "Point",
    "Pose",
    "PoseStamped",
    "Quaternion",
    "String",
    "TFMessage",
    "Time",
    "Transform",
    "TransformStamped",
    "Twist",
    "TwistStamped",
    "Vector3",
    "dds_topic",
    "ros_time",
    "ros_type_name",
    "time_ns",
]
