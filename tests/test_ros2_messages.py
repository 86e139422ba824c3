"""The pre-built CDR encoders of the streams write the bytes cyclonedds' own serializer writes
(a ROS 2 subscriber reads them as any ``sensor_msgs/JointState`` or ``tf2_msgs/TFMessage``)."""

from __future__ import annotations

import random

from rx90tui.ros2 import messages as m


def library_bytes(message) -> bytes:
    """What ``DataWriter.write`` sends for ``message``: XCDR1, padded to 4."""
    data = message.serialize(use_version_2=False)
    return data + b"\0" * (-len(data) % 4)


def test_the_joint_state_encoder_writes_the_serializers_bytes():
    rng = random.Random(19)
    for names in (
        [f"joint{i}" for i in range(1, 7)],
        ["a", "bb", "ccc"],  # names that shift the doubles' alignment
        ["j"],
    ):
        encoder = m.JointStateEncoder(names)
        for _ in range(20):
            ns = rng.randrange(0, 2**31 * 10**9)
            position = [rng.uniform(-4, 4) for _ in names]
            velocity = [rng.uniform(-4, 4) for _ in names]
            expected = m.JointState(m.Header(m.ros_time(ns), ""), names, position, velocity, [])
            assert encoder.encode(ns, position, velocity) == library_bytes(expected), names


def test_the_tf_encoder_writes_the_serializers_bytes():
    rng = random.Random(20)
    pairs = [("world", "link1"), ("link1", "link2"), ("cell_a/link22", "cell_a/x")]
    encoder = m.TFMessageEncoder(pairs)
    for _ in range(20):
        ns = rng.randrange(0, 2**31 * 10**9)
        poses = [tuple(rng.uniform(-1, 1) for _ in range(7)) for _ in pairs]
        expected = m.TFMessage(
            [
                m.TransformStamped(
                    m.Header(m.ros_time(ns), parent),
                    child,
                    m.Transform(m.Vector3(*pose[:3]), m.Quaternion(*pose[3:])),
                )
                for (parent, child), pose in zip(pairs, poses, strict=True)
            ]
        )
        assert encoder.encode(ns, poses) == library_bytes(expected)
