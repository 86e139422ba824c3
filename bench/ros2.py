"""Benchmark: the ROS 2 node (issue 19) — daemon → subscriber latency of ``/joint_states``, and
the control loop's lateness with and without the node.

Run from the repository root:  PYTHONPATH=. python bench/ros2.py [--duration 8] [--runs 3]

The daemon runs in this process (real clock, simulated arm, move orders back and forth so the
joints change); a DDS subscriber in a child process (in both runs, so that it loads the machine
alike) (its own participant, loopback, a domain of
its own) reads ``/joint_states``, ``/tf`` and ``/diagnostics`` with a listener (Cyclone's
receive thread: the instant of arrival) and records, for each ``/joint_states``, its arrival
wall time minus its header stamp. The stamp is the control cycle that produced the joints, so
the figure is control cycle → subscriber: the wait for the node's next publishing tick (up to
``1 / joint_rate_hz``), serialisation, DDS over loopback, the subscriber's deserialisation.

Reported: that latency p50/p99/max; messages received; the control cycle's lateness
(``MotionController.lateness_s``) p50/p99 of a run without the node and of a run with it and the
subscriber (goal: p99 within 10 % of the run without, or within noise on a loaded machine);
the CPU time of the node's daemon side per stream message (``Ros2Node.cpu_s``: filling and
sending the joint sample on the control cycle's callback, the figure a loaded machine
disturbs least), of the node's DDS process per message (from /proc), and of the daemon's
whole process; the samples dropped because the DDS process's socket was full.
``--runs N`` alternates N pairs of runs (without, with) and prints each pair's ratio and
their median and spread, and the load average: on a machine shared with others one pair is
noise.
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import random
import time
from typing import Any

import numpy as np
from latency import cpu_of as _cpu_of  # bench/, beside this script

from rx90tui.config import parse_config
from rx90tui.daemon import Daemon
from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder

#: the topics whose building and writing ``Ros2Node.cpu_s`` counts
STREAMS = ("/joint_states", "/rx90/commanded_joint_states", "/tf")
A_DEG = [0.0, -60.0, 135.0, 0.0, 60.0, 0.0]
B_DEG = [20.0, -45.0, 120.0, 20.0, 45.0, 30.0]


def _subscriber(domain: int, conn: Any, duration_s: float) -> None:
    """The child: listen, then send the latencies back."""
    from cyclonedds.core import Listener

    from rx90tui.ros2 import messages as m
    from rx90tui.ros2.dds import Participant
    from rx90tui.ros2.settings import Ros2Settings

    latencies: list[float] = []
    counts = {"joint_states": 0, "tf": 0, "diagnostics": 0}
    participant = Participant(Ros2Settings(domain_id=domain))

    def on_joints(reader: Any) -> None:
        now = time.time()
        for message in reader.take(64):
            if hasattr(message, "position"):
                stamp = message.header.stamp.sec + message.header.stamp.nanosec * 1e-9
                latencies.append(now - stamp)
                counts["joint_states"] += 1

    def counter(key: str) -> Any:
        def on_data(reader: Any) -> None:
            counts[key] += len(reader.take(64))

        return on_data

    readers = [
        _reader(participant, "/joint_states", m.JointState, Listener(on_data_available=on_joints)),
        _reader(participant, "/tf", m.TFMessage, Listener(on_data_available=counter("tf"))),
        _reader(
            participant,
            "/diagnostics",
            m.DiagnosticArray,
            Listener(on_data_available=counter("diagnostics")),
        ),
    ]
    conn.send("ready")
    conn.recv()  # the run is over
    del readers
    conn.send({"latencies": latencies, "counts": counts})
    participant.close()


def _reader(participant: Any, topic: str, kind: type, listener: Any) -> Any:
    from cyclonedds.sub import DataReader

    from rx90tui.ros2.dds import qos

    return DataReader(participant.participant, participant.topic(topic, kind), qos(), listener)


async def run(duration_s: float, with_node: bool) -> dict[str, Any]:
    cfg = parse_config({"platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}}})
    daemon = Daemon(cfg, quiet_gc=True)
    await daemon.start()
    # the subscriber runs in both runs (it loads the machine alike; without the node it
    # receives nothing): the difference is the node's
    domain = random.randint(100, 230)
    parent, child_conn = mp.Pipe()
    child = mp.get_context("spawn").Process(
        target=_subscriber, args=(domain, child_conn, duration_s)
    )
    child.start()
    loop = asyncio.get_running_loop()
    await loop.run_in_executor(None, parent.recv)
    node = None
    if with_node:
        from rx90tui.ros2.node import Ros2Node
        from rx90tui.ros2.settings import Ros2Settings

        node = Ros2Node(daemon, Ros2Settings(enabled=True, domain_id=domain))
        await node.start()
    await asyncio.sleep(1.0)  # discovery settles: the start itself is not the figure
    daemon.motion.lateness_s.clear()
    if node is not None:
        node.cpu_s, node.published = 0.0, {}
    dds_pid = _dds_pid(node)
    t0, cpu0, dds0 = time.monotonic(), time.process_time(), _cpu_of(dds_pid)
    sub0 = _cpu_of(child.pid)
    target = B_DEG
    while time.monotonic() - t0 < duration_s:
        order = MoveOrder(MOVE_JOINTS, tuple(np.radians(target).tolist()), 1.0)
        daemon.handle_move_order(order, "bench")
        target = A_DEG if target is B_DEG else B_DEG
        await asyncio.sleep(1.5)
    lateness = list(daemon.motion.lateness_s)
    wall = time.monotonic() - t0
    cpu = (time.process_time() - cpu0) / wall
    dds_cpu = _cpu_of(dds_pid) - dds0
    result: dict[str, Any] = {
        "lateness": lateness,
        "process_cpu": cpu,
        "dds_cpu": dds_cpu / wall,
        "subscriber_cpu": (_cpu_of(child.pid) - sub0) / wall,
    }
    parent.send("stop")
    result.update(await loop.run_in_executor(None, parent.recv))
    child.join(10)
    if node is not None:
        result["published"] = dict(node.published)
        result["dropped"] = sum(node.dropped.values())
        streams = sum(node.published.get(t, 0) for t in STREAMS)
        result["cpu_per_message_s"] = node.cpu_s / max(1, streams)
        result["dds_cpu_per_message_s"] = dds_cpu / max(1, sum(node.published.values()))
        node.stop()
    await daemon.stop()
    return result


def _dds_pid(node: Any) -> int | None:
    """The node's DDS process (none: the node writes DDS in the daemon's process)."""
    bridge = getattr(node, "_bridge", None)
    return None if bridge is None else bridge.pid


def _ms(values: list[float]) -> str:
    if not values:
        return "(none)"
    a = np.asarray(values) * 1e3
    return (
        f"p50 {np.percentile(a, 50):7.3f}  p99 {np.percentile(a, 99):7.3f}  "
        f"max {a.max():7.3f} ms  (n={len(a)})"
    )


async def main(duration_s: float, runs: int) -> None:
    ratios, p50_ratios, cpu = [], [], []
    for i in range(1, runs + 1):
        without = await run(duration_s, with_node=False)
        with_node = await run(duration_s, with_node=True)
        print(f"== ROS 2 node, {duration_s:g} s per run, pair {i} of {runs} ==")
        print(f"  /joint_states control cycle → subscriber  {_ms(with_node['latencies'])}")
        print(f"  received by the subscriber: {with_node['counts']}")
        print(f"  published by the node:      {with_node['published']}")
        print(f"  dropped (the DDS process's socket full): {with_node['dropped']}")
        print(
            f"  node's daemon side CPU per stream message: "
            f"{with_node['cpu_per_message_s'] * 1e6:.1f} µs"
        )
        print(f"  DDS process CPU per message: {with_node['dds_cpu_per_message_s'] * 1e6:.1f} µs")
        print(
            f"  daemon's process CPU without / with the node: {without['process_cpu'] * 100:.1f}"
            f" / {with_node['process_cpu'] * 100:.1f} % of one core; the DDS process "
            f"{with_node['dds_cpu'] * 100:.1f} %, the subscriber "
            f"{without['subscriber_cpu'] * 100:.1f} / {with_node['subscriber_cpu'] * 100:.1f} %"
        )
        late = [float(np.percentile(r["lateness"], 50)) for r in (without, with_node)]
        p50_ratios.append(late[1] / late[0])
        cpu.append((without["process_cpu"], with_node["process_cpu"]))
        print(f"  lateness p50 with / without: {late[1] / late[0]:.2f}")
        print(f"  control cycle lateness without the node   {_ms(without['lateness'])}")
        print(f"  control cycle lateness with the node      {_ms(with_node['lateness'])}")
        p99 = [float(np.percentile(r["lateness"], 99)) for r in (without, with_node)]
        ratios.append(p99[1] / p99[0])
        print(f"  lateness p99 with / without: {ratios[-1]:.2f}", flush=True)
    if runs > 1:
        print(
            f"== lateness p99 ratios {[round(r, 2) for r in ratios]}, median "
            f"{float(np.median(ratios)):.2f}, spread {min(ratios):.2f}-{max(ratios):.2f} "
            "(goal: within 1.10) =="
        )
        print(
            f"== lateness p50 ratios {[round(r, 2) for r in p50_ratios]}, median "
            f"{float(np.median(p50_ratios)):.2f}; daemon's process CPU without / with, median "
            f"{np.median([c[0] for c in cpu]) * 100:.1f} / "
            f"{np.median([c[1] for c in cpu]) * 100:.1f} % of one core =="
        )
    print(
        "== load average (1, 5, 15 min) at the end: {:.2f} {:.2f} {:.2f} ==".format(
            *os.getloadavg()
        )
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=8.0, help="seconds per run")
    parser.add_argument("--runs", type=int, default=1, help="pairs of runs (without, with)")
    args = parser.parse_args()
    if args.duration <= 0 or args.runs < 1:
        parser.error("--duration must be positive, --runs at least 1")
    asyncio.run(main(args.duration, args.runs))
