"""The cell's scene for ROS 2 users: ``visualization_msgs/MarkerArray`` as plain data.

The arm's own link shapes reach RViz with the URDF (``/robot_description`` carries its
``<collision>`` elements: RViz's RobotModel display, "Collision Enabled"). What the URDF does
not have is drawn here, from the daemon's :class:`~rx90tui.arm.collision.CollisionModel`, as
the MCAP export draws it (:func:`rx90tui.record.topics.scene_update_message`):

- ``rx90/scene`` (transient-local, on start and when the scene changes): one marker per body
  of the ``[scene]`` table and the tool's capsule — a box as a ``CUBE``, a cylinder as a
  ``CYLINDER``, a capsule as a ``CYLINDER`` and two ``SPHERE``\\ s, a plane as a thin ``CUBE``
  (3 × 3 m, 1 mm) on its surface; in ``world`` (fixed shapes) or the link that carries them
  (the tool's), with ``frame_prefix``; a ``DELETEALL`` first, so a changed scene replaces the
  old one in RViz;
- ``rx90/nearest_pair`` (``NEAREST_RATE_HZ``): the nearest checked pair of the commanded
  joints as a ``LINE_LIST`` between their nearest points, in ``world``, its text the pair and
  the distance.

Each marker is ``{"frame", "ns", "id", "type", "action", "pose" (x, y, z, qx, qy, qz, qw),
"scale" (x, y, z), "rgba", "points" [(x, y, z), …], "text"}``; :func:`marker_messages` makes
the DDS messages (the node's DDS process), the rosbag2 export makes rosbags' own.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: Marker types and actions (visualization_msgs/msg/Marker)
CUBE, SPHERE, CYLINDER, LINE_LIST = 1, 2, 3, 5
ADD, DELETEALL = 0, 3
#: The marker namespaces
SCENE_NS, TOOL_NS, NEAREST_NS = "rx90/scene", "rx90/tool", "rx90/nearest_pair"
#: The nearest pair is published this often (Hz)
NEAREST_RATE_HZ = 2.0
#: A plane is drawn as a square of this side (m), this thick, on its surface.
PLANE_SIDE_M, PLANE_THICKNESS_M = 3.0, 0.001
SCENE_RGBA = (0.3, 0.5, 0.9, 0.5)
TOOL_RGBA = (0.9, 0.6, 0.1, 0.6)
NEAREST_RGBA = (1.0, 0.2, 0.2, 1.0)
#: The nearest pair's line width (m)
LINE_WIDTH_M = 0.005


def _marker(frame: str, ns: str, ident: int, kind: int, **kw: Any) -> dict[str, Any]:
    return {
        "frame": frame,
        "ns": ns,
        "id": ident,
        "type": kind,
        "action": ADD,
        "pose": kw.get("pose", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)),
        "scale": kw.get("scale", (1.0, 1.0, 1.0)),
        "rgba": kw.get("rgba", SCENE_RGBA),
        "points": kw.get("points", []),
        "text": kw.get("text", ""),
    }


def _pose(placement: Any) -> tuple[float, ...]:
    import pinocchio as pin

    quat = pin.Quaternion(placement.rotation).coeffs()  # x, y, z, w
    return (*np.asarray(placement.translation, dtype=float).tolist(), *quat.tolist())


def scene_markers(collision: Any, frame_prefix: str = "") -> list[dict[str, Any]]:
    """The markers of the scene's bodies and the tool (module docstring); a ``DELETEALL``
    first. ``collision``: a :class:`~rx90tui.arm.collision.CollisionModel`."""
    import coal
    import pinocchio as pin

    from rx90tui.arm.collision import TOOL_BODY
    from rx90tui.record.topics import _link_of_joint as link_of_joint  # as the MCAP export

    pm = collision.model.pinocchio_model
    markers = [dict(_marker(frame_prefix + "world", SCENE_NS, 0, CUBE), action=DELETEALL)]
    ident = 0
    for body in collision.bodies:
        if not body.scene and body.name != TOOL_BODY:
            continue  # the arm's links: the URDF's <collision> elements
        obj = collision.geometry_model.geometryObjects[body.index]
        frame = frame_prefix + link_of_joint(pm, obj.parentJoint)
        ns = SCENE_NS if body.scene else TOOL_NS
        rgba = SCENE_RGBA if body.scene else TOOL_RGBA
        geometry, placement = obj.geometry, obj.placement
        shapes: list[tuple[int, Any, tuple[float, float, float]]] = []
        if isinstance(geometry, coal.Box):
            size = tuple(2.0 * float(v) for v in geometry.halfSide)
            shapes.append((CUBE, placement, size))  # type: ignore[arg-type]
        elif isinstance(geometry, coal.Sphere):
            d = 2.0 * float(geometry.radius)
            shapes.append((SPHERE, placement, (d, d, d)))
        elif isinstance(geometry, coal.Cylinder | coal.Capsule):
            d, length = 2.0 * float(geometry.radius), 2.0 * float(geometry.halfLength)
            shapes.append((CYLINDER, placement, (d, d, length)))
            if isinstance(geometry, coal.Capsule):  # its two hemispheres, as spheres
                for end in (-length / 2.0, length / 2.0):
                    cap = placement * pin.SE3(np.eye(3), np.array([0.0, 0.0, end]))
                    shapes.append((SPHERE, cap, (d, d, d)))
        elif isinstance(geometry, coal.Halfspace):
            shapes.append((CUBE, placement, (PLANE_SIDE_M, PLANE_SIDE_M, PLANE_THICKNESS_M)))
        for kind, where, scale in shapes:
            ident += 1
            markers.append(
                _marker(
                    frame, ns, ident, kind, pose=_pose(where), scale=scale, rgba=rgba,
                    text=body.name,
                )
            )  # fmt: skip
    return markers


def nearest_marker(proximity: Any, frame_prefix: str = "") -> dict[str, Any] | None:
    """The nearest pair's line (None when there is no pair: an infinite distance)."""
    if proximity is None or not math.isfinite(proximity.distance_m):
        return None
    return _marker(
        frame_prefix + "world",
        NEAREST_NS,
        0,
        LINE_LIST,
        scale=(LINE_WIDTH_M, 0.0, 0.0),
        rgba=NEAREST_RGBA,
        points=[tuple(proximity.point_a_m), tuple(proximity.point_b_m)],
        text=proximity.describe(),
    )


def marker_messages(m: Any, stamp_ns: int, markers: list[dict[str, Any]]) -> Any:
    """The ``MarkerArray`` of ``markers`` in the DDS types of :mod:`rx90tui.ros2.messages`."""
    stamp = m.ros_time(stamp_ns)
    out = []
    for k in markers:
        x, y, z, qx, qy, qz, qw = k["pose"]
        out.append(
            m.Marker(
                m.Header(stamp, k["frame"]),
                k["ns"],
                k["id"],
                k["type"],
                k["action"],
                m.Pose(m.Point(x, y, z), m.Quaternion(qx, qy, qz, qw)),
                m.Vector3(*k["scale"]),
                m.ColorRGBA(*k["rgba"]),
                points=[m.Point(*p) for p in k["points"]],
                text=k["text"],
            )
        )
    return m.MarkerArray(out)


__all__ = ["NEAREST_RATE_HZ", "marker_messages", "nearest_marker", "scene_markers"]
