"""The streams' messages, built in the DDS process from the daemon's raw joints.

The daemon sends one :data:`SAMPLE_FIELDS`-float sample per publishing tick (the control
cycle's time, the measured joints and speeds, the commanded joints and speeds, in the
configured V+ convention); everything else is done here, off the daemon's process: the
conversion to the URDF's joint convention, the forward kinematics of ``/tf``, and the CDR of
``joint_states``, ``rx90/commanded_joint_states``, ``/tf`` (pre-built templates,
:class:`~rx90tui.ros2.messages.JointStateEncoder`), and of the latched ``/tf_static`` and
``robot_description``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import Any

import numpy as np

from rx90tui.record.topics import stamp_ns

#: a sample's floats: t, measured q (6) and v (6), commanded q (6) and v (6)
SAMPLE_FIELDS = 25
#: a sample's flag: publish ``/tf`` with it
WITH_TF = 1


def fill_sample(buffer: np.ndarray, commanded: Any, measured: Any) -> None:
    """Write one control cycle's joints into ``buffer`` (:data:`SAMPLE_FIELDS` floats)."""
    buffer[0] = measured.t
    buffer[1:7] = measured.q
    buffer[7:13] = measured.v
    buffer[13:19] = commanded.q
    buffer[19:25] = commanded.v


class ArmStreams:
    """The encoders of one arm: ``samples`` per tick, ``latched`` at each (re)start.

    ``anchor``: one (daemon clock, Unix time) pair, for the ROS stamps (:func:`stamp_ns`).
    """

    def __init__(self, arm: Any, frame_prefix: str, anchor: tuple[float, float]) -> None:
        from rx90tui.arm.model import ArmModel
        from rx90tui.record.topics import ArmFrames
        from rx90tui.ros2 import messages as m

        self.frames = frames = ArmFrames(ArmModel(arm))
        self.model = model = frames.model
        self.anchor = anchor
        self.prefix = frame_prefix
        self.joint_names = list(model.pinocchio_model.names)[1:7]
        self.movable = {
            (j.find("parent").get("link", ""), j.find("child").get("link", ""))  # type: ignore[union-attr]
            for j in ET.fromstring(frames.urdf_text).iter("joint")
            if j.get("type") != "fixed"
            and j.find("parent") is not None
            and j.find("child") is not None
        }
        # /tf's transforms, in the order of frames.edges: built once, FK per message only
        pm = model.pinocchio_model
        movable = [edge for edge in frames.edges if edge in self.movable]
        self._tf_edges = [(pm.getFrameId(p), pm.getFrameId(c)) for p, c in movable]
        self._tf = m.TFMessageEncoder([(frame_prefix + p, frame_prefix + c) for p, c in movable])
        self._joints = m.JointStateEncoder(self.joint_names)
        self._zero = model.to_model(np.zeros(6))

    def latched(self, now_ns: int) -> list[tuple[str, bytes]]:
        """``tf_static`` (the fixed frames, stamped ``now_ns``) and ``urdf``, in CDR."""
        from rx90tui.ros2 import messages as m

        stamp, prefix = m.ros_time(now_ns), self.prefix
        static = [
            m.TransformStamped(
                m.Header(stamp, prefix + tf.parent),
                prefix + tf.child,
                m.Transform(m.Vector3(*tf.xyz), m.Quaternion(*tf.quat_xyzw)),
            )
            for tf in self.frames.transforms(np.zeros(6))
            if (tf.parent, tf.child) not in self.movable
        ]
        return [
            ("tf_static", m.cdr(m.TFMessage(static))),
            ("urdf", m.cdr(m.String(self.frames.urdf_text))),
        ]

    def samples(self, flags: int, values: np.ndarray) -> list[tuple[str, bytes]]:
        """``joints``, ``commanded`` and (flag :data:`WITH_TF`) ``tf`` of one sample."""
        model = self.model
        ns = stamp_ns(float(values[0]), *self.anchor)
        out = []
        for key, q, v in (
            ("joints", values[1:7], values[7:13]),
            ("commanded", values[13:19], values[19:25]),
        ):
            position = model.to_model(q)
            velocity = model.to_model(v) - self._zero  # the signs only
            out.append((key, self._joints.encode(ns, position.tolist(), velocity.tolist())))
        if flags & WITH_TF:
            out.append(("tf", self._tf.encode(ns, self._tf_poses(values[1:7]))))
        return out

    def _tf_poses(self, q: np.ndarray) -> list[tuple[float, ...]]:
        """(x, y, z, qx, qy, qz, qw) of each movable joint's parent → child link."""
        import pinocchio as pin

        model = self.model
        pm, data = model.pinocchio_model, model.pinocchio_data
        pin.forwardKinematics(pm, data, model.to_model(q))
        pin.updateFramePlacements(pm, data)
        placements = data.oMf
        poses = []
        for parent, child in self._tf_edges:
            rel = placements[parent].actInv(placements[child])
            quat = pin.Quaternion(rel.rotation).coeffs()  # x, y, z, w
            poses.append((*rel.translation.tolist(), *quat.tolist()))
        return poses


__all__ = ["SAMPLE_FIELDS", "WITH_TF", "ArmStreams", "fill_sample"]
