"""``rx90tui ros2-sim``: the other side of the cell's ROS 2 node, for rehearsals and tests.

A ROS 2 participant of its own (the same ``[ros2]`` network: domain, interfaces, namespace)
that echoes ``joint_states`` at the terminal (``--echo-hz`` lines a second: stamp and the six
positions, rad) and, with ``--send``, plays a user: ``pose`` a circle of ``master_pose``
PoseStamped (radius ``--radius`` m, ``--period`` s, in the tracker's x-y plane), ``twist`` the
same circle as ``servo/delta_twist_cmds`` TwistStamped velocities (base frame), at ``--rate``
Hz, for ``--duration`` s (0: until interrupted).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TextIO

from rx90tui.ros2 import messages as m
from rx90tui.ros2.dds import Participant
from rx90tui.ros2.node import topic_name
from rx90tui.ros2.settings import Ros2Settings


@dataclass(frozen=True)
class SimOptions:
    """What ``ros2-sim`` does (module docstring); rates in Hz, lengths in m, times in s."""

    send: str = "none"  # "none", "pose" or "twist"
    rate_hz: float = 100.0
    radius_m: float = 0.03
    period_s: float = 8.0
    duration_s: float = 0.0
    echo_hz: float = 2.0


def circle_pose(t: float, o: SimOptions) -> m.PoseStamped:
    """The hand on the circle at ``t`` s (tracker frame, around (0.5, 0, 0.3) m)."""
    a = 2 * math.pi * t / o.period_s
    position = m.Point(0.5 + o.radius_m * math.cos(a), o.radius_m * math.sin(a), 0.3)
    return m.PoseStamped(
        m.Header(m.ros_time(time.time_ns()), "tracker"), m.Pose(position, m.Quaternion())
    )


def circle_twist(t: float, o: SimOptions) -> m.TwistStamped:
    """The circle's velocity at ``t`` s (m/s, base frame)."""
    w = 2 * math.pi / o.period_s
    a = w * t
    linear = m.Vector3(-o.radius_m * w * math.sin(a), o.radius_m * w * math.cos(a), 0.0)
    return m.TwistStamped(m.Header(m.ros_time(time.time_ns()), "world"), m.Twist(linear))


def run_sim(settings: Ros2Settings, options: SimOptions, out: TextIO, stop: threading.Event) -> int:
    """Run until ``stop`` is set or ``--duration`` has passed; the joint states echoed."""
    participant = Participant(settings)
    try:
        ns = settings.namespace
        reader = participant.reader(topic_name(ns, "joint_states"), m.JointState)
        make: Callable[[float, SimOptions], object] | None = None
        writer = None
        if options.send == "pose":
            writer = participant.writer(topic_name(ns, "master_pose"), m.PoseStamped)
            make = circle_pose
        elif options.send == "twist":
            writer = participant.writer(topic_name(ns, "servo/delta_twist_cmds"), m.TwistStamped)
            make = circle_twist
        t0 = time.monotonic()
        next_send = next_echo = t0
        echoed = 0
        while not stop.is_set():
            now = time.monotonic()
            if options.duration_s and now - t0 >= options.duration_s:
                break
            if writer is not None and make is not None and now >= next_send:
                writer.write(make(now - t0, options))
                next_send = max(next_send + 1.0 / options.rate_hz, now)
            states = [s for s in reader.take(256) if hasattr(s, "position")]
            if states and now >= next_echo:
                latest = states[-1]
                stamp = latest.header.stamp.sec + latest.header.stamp.nanosec * 1e-9
                joints = " ".join(
                    f"{n}={p:+.4f}" for n, p in zip(latest.name, latest.position, strict=False)
                )
                out.write(f"joint_states {stamp:.3f} {joints}\n")
                out.flush()
                echoed += 1
                next_echo = now + 1.0 / options.echo_hz
            wake = min(next_echo, next_send if writer is not None else next_echo + 0.05)
            stop.wait(max(0.001, min(0.01, wake - time.monotonic())))
        return echoed
    finally:
        participant.close()


__all__ = ["SimOptions", "circle_pose", "circle_twist", "run_sim"]
