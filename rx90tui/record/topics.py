"""A session's events as Foxglove topics: one topic and one JSON schema per event kind, the
arm's link frames from forward kinematics, the tracker's delayed pose, the URDF.

Shared by the MCAP export (:mod:`rx90tui.record.mcap_export`) and the live WebSocket view
(:mod:`rx90tui.record.live`), so that a file and the live cell show the same topics:

- ``/rx90/<kind>`` — every event kind (``joints``, ``sample``, ``param``, ``hold``, ``safety``,
  ``move``, ``log``, …): the event's ``data`` as recorded (:func:`rx90tui.record.format.
  payload_data`, the recorded field names) plus its ``source``, JSON-encoded, with a JSON
  schema built from the event's dataclass in :mod:`rx90tui.core.events` (schema name
  ``rx90tui.<ClassName>``);
- ``/rx90/sample_delayed`` — each master-site sample again, at the instant teleoperation
  applied it: its arrival plus the ``Retard`` in force then (derived from the recording;
  the daemon applies it at the next control period, at most ``control_period_s`` later);
- ``/tf`` — ``foxglove.FrameTransforms`` (JSON encoding, Foxglove's own schema name): every
  URDF joint's parent link → child link placement, and ``flange`` → ``tool``, computed by the
  arm model's forward kinematics (Pinocchio) from each ``joints`` event's *measured* joints;
- ``/robot_description`` — the URDF text (``{"data": "<robot …>"}``), once at the start;
- ``/scene`` — ``foxglove.SceneUpdate``, once at the start: the arm's collision shapes in
  their link frames (locked to ``/tf``) and the cell's scene (``[scene]``) in ``world``, so
  Foxglove's 3D panel shows the bodies and the table, not only frames.

Message times are nanoseconds since the Unix epoch on the daemon's monotonic clock, anchored
at the recording's start (``header.wall + (t - header.t)``): they never go backwards, even if
the wall clock was stepped during the session.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
import xml.etree.ElementTree as ET
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from rx90tui.arm.model import FLANGE_FRAME, TOOL_FRAME, ArmModel
from rx90tui.core.events import (
    KINDS,
    Event,
    JointsSampled,
    ParamChanged,
    SampleReceived,
    UnknownEvent,
    schema,
)
from rx90tui.record.format import payload_data

TOPIC_PREFIX = "/rx90/"
TF_TOPIC = "/tf"
URDF_TOPIC = "/robot_description"
DELAYED_TOPIC = "/rx90/sample_delayed"
WORLD_FRAME = "world"


def topic_of(kind: str) -> str:
    """The topic of an event kind (``joints`` → ``/rx90/joints``)."""
    return TOPIC_PREFIX + kind


def stamp_ns(t: float, anchor_t: float, anchor_wall: float) -> int:
    """Nanoseconds since the epoch of monotonic ``t`` (s), given one (monotonic, Unix) pair."""
    return max(0, round((anchor_wall + (t - anchor_t)) * 1e9))


# -- JSON schemas ------------------------------------------------------------------------------
def _json_type(hint: Any) -> dict[str, Any]:
    """The JSON schema of one field's type hint."""
    if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union:
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if len(args) == 1:
            return _json_type(args[0])
        if set(args) <= {int, float}:
            return {"type": "number"}
        return {}
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        return {"type": "array", "items": _json_type(args[0]) if args else {}}
    if origin is dict or hint is dict:
        return {"type": "object"}
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _object_schema(hint)
    return {
        str: {"type": "string"},
        bool: {"type": "boolean"},
        int: {"type": "integer"},
        float: {"type": "number"},
    }.get(hint, {})


def _object_schema(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    properties: dict[str, Any] = {}
    required: list[str] = []
    for spec in schema(cls):
        properties[spec.key] = _json_type(hints[spec.attr])
        if not spec.optional:
            required.append(spec.key)
    doc = (cls.__doc__ or "").strip().split("\n\n")[0]
    return {
        "title": f"rx90tui.{cls.__name__}",
        "description": " ".join(doc.split()),
        "type": "object",
        "properties": properties,
        "required": required,
    }


def event_schema(cls: type) -> dict[str, Any]:
    """The JSON schema of an event kind's messages: its recorded fields plus ``source``."""
    if cls is UnknownEvent:
        return {
            "title": "rx90tui.UnknownEvent",
            "description": "An event of a kind this version does not know, as recorded.",
            "type": "object",
            "properties": {"source": {"type": "string"}},
        }
    out = _object_schema(cls)
    out["properties"] = {"source": {"type": "string"}, **out["properties"]}
    out["required"] = ["source", *out["required"]]
    return out


def event_message(event: Event) -> dict[str, Any]:
    """The JSON message of ``event`` on its topic (non-finite numbers become null)."""
    return {"source": event.source, **_finite(payload_data(event.payload))}


def event_record(
    event: Event, known: dict[str, dict[str, Any]]
) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """One event's topic, schema (``known``'s, else its payload's) and message: what the
    live view publishes and an MCAP export writes for it."""
    topic = topic_of(event.kind)
    return topic, known.get(topic) or event_schema(type(event.payload)), event_message(event)


def _finite(value: Any) -> Any:
    """JSON cannot carry NaN/inf: None instead (as the session file does)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.generic):
        return _finite(value.item())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _finite(payload_data(value))
    return value


#: Every typed kind's schema, by topic (unknown kinds get the generic one when they appear).
def known_topics() -> dict[str, dict[str, Any]]:
    """``{topic: schema}`` of every typed event kind and of the delayed samples."""
    topics = {topic_of(kind): event_schema(cls) for kind, cls in KINDS.items()}
    delayed = event_schema(SampleReceived)
    delayed["title"] = "rx90tui.SampleDelayed"
    delayed["description"] = (
        "A master-site sample at the instant teleoperation applied it (arrival + Retard)."
    )
    topics[DELAYED_TOPIC] = delayed
    return topics


# -- frames ------------------------------------------------------------------------------------
_VECTOR = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in "xyz"},
    "required": list("xyz"),
}
#: Foxglove's ``foxglove.FrameTransforms`` schema (its published JSON schema's structure).
FRAME_TRANSFORMS_SCHEMA: dict[str, Any] = {
    "title": "foxglove.FrameTransforms",
    "description": "An array of FrameTransform messages",
    "type": "object",
    "properties": {
        "transforms": {
            "type": "array",
            "items": {
                "title": "foxglove.FrameTransform",
                "type": "object",
                "properties": {
                    "timestamp": {
                        "type": "object",
                        "title": "time",
                        "properties": {
                            "sec": {"type": "integer", "minimum": 0},
                            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999},
                        },
                    },
                    "parent_frame_id": {"type": "string"},
                    "child_frame_id": {"type": "string"},
                    "translation": {"title": "foxglove.Vector3", **_VECTOR},
                    "rotation": {
                        "title": "foxglove.Quaternion",
                        "type": "object",
                        "properties": {k: {"type": "number"} for k in "xyzw"},
                        "required": list("xyzw"),
                    },
                },
                "required": [
                    "timestamp",
                    "parent_frame_id",
                    "child_frame_id",
                    "translation",
                    "rotation",
                ],
            },
        }
    },
    "required": ["transforms"],
}
URDF_SCHEMA: dict[str, Any] = {
    "title": "rx90tui.RobotDescription",
    "description": "The arm's URDF (kinematic chain, no meshes).",
    "type": "object",
    "properties": {"data": {"type": "string"}},
    "required": ["data"],
}


@dataclass(frozen=True)
class LinkTransform:
    """``child`` link's placement in ``parent``: ``xyz`` (m), ``quat_xyzw`` (unit)."""

    parent: str
    child: str
    xyz: tuple[float, float, float]
    quat_xyzw: tuple[float, float, float, float]


class ArmFrames:
    """The arm's link frames for given joints, by the arm model's forward kinematics.

    The tree is the URDF's (each joint: parent link → child link) plus ``flange`` → ``tool``.
    Owns its :class:`ArmModel` (one Pinocchio work area: use one ArmFrames per thread).
    """

    def __init__(self, model: ArmModel) -> None:
        self.model = model
        self.urdf_path = Path(model.settings.urdf_path)
        self.urdf_text = self.urdf_path.read_text(encoding="utf-8")
        pm = model.pinocchio_model
        edges: list[tuple[str, str]] = []
        for joint in ET.fromstring(self.urdf_text).iter("joint"):
            parent, child = joint.find("parent"), joint.find("child")
            if parent is not None and child is not None:
                edges.append((parent.get("link", ""), child.get("link", "")))
        edges.append((FLANGE_FRAME, TOOL_FRAME))
        self.edges = [(p, c) for p, c in edges if pm.existFrame(p) and pm.existFrame(c)]
        self._ids = [(pm.getFrameId(p), pm.getFrameId(c)) for p, c in self.edges]

    def transforms(self, q_user_rad: Any) -> list[LinkTransform]:
        """Every edge's transform for joints ``q_user_rad`` (rad, the configured convention)."""
        pm, data = self.model.pinocchio_model, self.model.pinocchio_data
        pin.forwardKinematics(pm, data, self.model.to_model(np.asarray(q_user_rad, dtype=float)))
        pin.updateFramePlacements(pm, data)
        out = []
        for (parent, child), (pid, cid) in zip(self.edges, self._ids, strict=True):
            rel = data.oMf[pid].actInv(data.oMf[cid])
            quat = pin.Quaternion(rel.rotation).coeffs()  # x, y, z, w
            out.append(
                LinkTransform(
                    parent,
                    child,
                    tuple(float(v) for v in rel.translation),  # type: ignore[arg-type]
                    tuple(float(v) for v in quat),  # type: ignore[arg-type]
                )
            )
        return out

    def message(self, q_user_rad: Any, ns: int) -> dict[str, Any]:
        """The ``foxglove.FrameTransforms`` message of joints ``q_user_rad`` at ``ns``."""
        sec, nsec = divmod(ns, 1_000_000_000)
        return {
            "transforms": [
                {
                    "timestamp": {"sec": sec, "nsec": nsec},
                    "parent_frame_id": tf.parent,
                    "child_frame_id": tf.child,
                    "translation": dict(zip("xyz", tf.xyz, strict=True)),
                    "rotation": dict(zip("xyzw", tf.quat_xyzw, strict=True)),
                }
                for tf in self.transforms(q_user_rad)
            ]
        }


# -- the bodies: foxglove.SceneUpdate ---------------------------------------------------------
SCENE_TOPIC = "/scene"
#: Foxglove's ``foxglove.SceneUpdate`` (JSON encoding): the structure this export writes.
SCENE_UPDATE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": {"type": "array", "items": {"type": "object"}},
        "entities": {
            "type": "array",
            "items": {
                "title": "foxglove.SceneEntity",
                "type": "object",
                "properties": {
                    "timestamp": {"type": "object"},
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "lifetime": {"type": "object"},
                    "frame_locked": {"type": "boolean"},
                    "metadata": {"type": "array", "items": {"type": "object"}},
                    **{
                        kind: {"type": "array", "items": {"type": "object"}}
                        for kind in (
                            "arrows",
                            "cubes",
                            "spheres",
                            "cylinders",
                            "lines",
                            "triangles",
                            "texts",
                            "models",
                        )
                    },  # fmt: skip
                },
                "required": ["frame_id", "id"],
            },
        },
    },
    "required": ["entities"],
}
#: Colours (r, g, b, a) of the arm's bodies and of the scene's shapes.
_ARM_RGBA = (0.9, 0.6, 0.1, 0.6)
_SCENE_RGBA = (0.3, 0.5, 0.9, 0.5)
#: A plane is drawn as a square of this side (m), 1 mm thick, on its surface.
_PLANE_SIDE_M = 3.0


def _pose(placement: pin.SE3) -> dict[str, Any]:
    x, y, z, w = (float(v) for v in pin.Quaternion(placement.rotation).coeffs())
    return {
        "position": dict(zip("xyz", (float(v) for v in placement.translation), strict=True)),
        "orientation": {"x": x, "y": y, "z": z, "w": w},
    }


def _primitives(geometry: Any, placement: pin.SE3, rgba: tuple[float, ...]) -> dict[str, list]:
    """The SceneEntity primitive lists drawing one Coal shape at ``placement``."""
    import coal

    color = dict(zip("rgba", rgba, strict=True))
    out: dict[str, list] = {"cubes": [], "spheres": [], "cylinders": []}
    if isinstance(geometry, coal.Box):
        size = dict(zip("xyz", (2.0 * float(v) for v in geometry.halfSide), strict=True))
        out["cubes"].append({"pose": _pose(placement), "size": size, "color": color})
    elif isinstance(geometry, coal.Sphere):
        d = 2.0 * float(geometry.radius)
        out["spheres"].append(
            {"pose": _pose(placement), "size": {"x": d, "y": d, "z": d}, "color": color}
        )
    elif isinstance(geometry, coal.Cylinder | coal.Capsule):
        d, length = 2.0 * float(geometry.radius), 2.0 * float(geometry.halfLength)
        out["cylinders"].append(
            {
                "pose": _pose(placement),
                "size": {"x": d, "y": d, "z": length},
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": color,
            }
        )
        if isinstance(geometry, coal.Capsule):  # its two hemispheres, as spheres
            for end in (-length / 2.0, length / 2.0):
                cap = placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, end]))
                out["spheres"].append(
                    {"pose": _pose(cap), "size": {"x": d, "y": d, "z": d}, "color": color}
                )
    elif isinstance(geometry, coal.Halfspace):
        size = {"x": _PLANE_SIDE_M, "y": _PLANE_SIDE_M, "z": 0.001}
        out["cubes"].append({"pose": _pose(placement), "size": size, "color": color})
    return out


def scene_update_message(collision: Any, ns: int) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` of every body of ``collision`` (a
    :class:`~rx90tui.arm.collision.CollisionModel`): the arm's shapes in their link frames
    (locked to them, so they move with ``/tf``), the scene's in ``world``; forever."""
    pm = collision.model.pinocchio_model
    sec, nsec = divmod(ns, 1_000_000_000)
    entities = []
    for body in collision.bodies:
        obj = collision.geometry_model.geometryObjects[body.index]
        # A geometry's placement is in its joint's frame: the link frame the joint moves
        # (world for joint 0).
        frame = _link_of_joint(pm, obj.parentJoint)
        rgba = _SCENE_RGBA if body.scene else _ARM_RGBA
        entities.append(
            {
                "timestamp": {"sec": sec, "nsec": nsec},
                "frame_id": frame,
                "id": f"{'scene' if body.scene else 'arm'}/{body.name}/{body.index}",
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": True,
                "metadata": [{"key": "body", "value": body.name}],
                **_primitives(obj.geometry, obj.placement, rgba),
            }
        )
    return {"deletions": [], "entities": entities}


def _link_of_joint(pm: pin.Model, joint: int) -> str:
    """The URDF link whose frame is joint ``joint``'s (``world`` for the universe)."""
    if joint == 0:
        return WORLD_FRAME
    for frame in pm.frames:
        if frame.parentJoint == joint and frame.type == pin.FrameType.BODY:
            return frame.name
    return pm.names[joint]


def measured_joints(payload: JointsSampled) -> list[float] | None:
    """The six measured joints of a ``joints`` event, or None when any is missing/not finite."""
    q = payload.measured_rad
    if len(q) < 6 or not all(isinstance(v, int | float) and math.isfinite(v) for v in q[:6]):
        return None
    return [float(v) for v in q[:6]]


class DelayLine:
    """The samples as teleoperation applied them: each at its arrival plus the ``Retard``
    (s) in force at its arrival. Feed every event in time order with :meth:`push`; take the
    samples due by a time with :meth:`due`."""

    def __init__(self, retard_s: float = 0.0, maxlen: int = 100_000) -> None:
        self.retard_s = float(retard_s)
        self._pending: deque[tuple[float, Event]] = deque(maxlen=maxlen)

    def push(self, event: Event) -> None:
        payload = event.payload
        if isinstance(payload, ParamChanged) and payload.name == "Retard":
            if isinstance(payload.new, int | float) and math.isfinite(payload.new):
                self.retard_s = float(payload.new)
                # as the pipeline does: a new Retard drops the samples still waiting
                self._pending.clear()
        elif isinstance(payload, SampleReceived):
            self._pending.append((event.t + self.retard_s, event))

    def due(self, t: float) -> list[tuple[float, Event]]:
        """The (applied at, sample event) pairs due by monotonic ``t`` (s), in order."""
        out = []
        while self._pending and self._pending[0][0] <= t:
            out.append(self._pending.popleft())
        return out

    def rest(self) -> list[tuple[float, Event]]:
        """Every sample still pending (the end of a recording)."""
        out = list(self._pending)
        self._pending.clear()
        return out


Record = tuple[str, dict[str, Any], dict[str, Any]]  # a topic, its schema, one message


def urdf_record(frames: ArmFrames) -> Record:
    """The arm's URDF on ``/robot_description``, for a viewer to draw the arm from."""
    return URDF_TOPIC, URDF_SCHEMA, {"data": frames.urdf_text}


def delayed_record(sample: Event, known: dict[str, dict[str, Any]]) -> Record:
    """A site sample as teleoperation applied it, ``Retard`` later: the delayed topic's."""
    return DELAYED_TOPIC, known[DELAYED_TOPIC], event_message(sample)


def tf_record(frames: ArmFrames, payload: JointsSampled, ns: int) -> Record | None:
    """The arm's frames at a joints sample's measured joints (None without all six)."""
    q = measured_joints(payload)
    return None if q is None else (TF_TOPIC, FRAME_TRANSFORMS_SCHEMA, frames.message(q, ns))


__all__ = [
    "Record",
    "delayed_record",
    "event_record",
    "tf_record",
    "urdf_record",
    "DELAYED_TOPIC",
    "FRAME_TRANSFORMS_SCHEMA",
    "SCENE_TOPIC",
    "SCENE_UPDATE_SCHEMA",
    "TF_TOPIC",
    "TOPIC_PREFIX",
    "URDF_SCHEMA",
    "URDF_TOPIC",
    "WORLD_FRAME",
    "ArmFrames",
    "DelayLine",
    "LinkTransform",
    "event_message",
    "event_schema",
    "known_topics",
    "measured_joints",
    "scene_update_message",
    "stamp_ns",
    "topic_of",
]
