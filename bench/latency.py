"""Benchmark: teleoperation latency over loopback, headless (issue 4).

Run from the repository root:  PYTHONPATH=. python bench/latency.py [--duration 15] [--rates 1000 100]

For each tracker rate, a master site (in a child process, so that its CPU is not the
daemon's) streams P1 lines over 127.0.0.1 into the running daemon (real sockets, real clock,
simulated arm) and, in the same run, to a bare asyncio relay (site → relay → client, in the
daemon's process). Every second the hand wiggles (±5 mm for 0.4 s), holds still, and steps by
1 cm from rest; a DREAMS client (in the child) records when the telemetry first shows the arm
starting to move after each step. Reported:

- sample received → new Ruckig target applied (``Teleoperation.latency_s``: from the arrival
  time stamp of a sample to its joint target handed to the trajectory generator), p50/p99/max;
- sample sent by the site → telemetry line showing the arm starting to move, received by the
  DREAMS client, p50/p99/max, beside the bare relay's sent → received;
- lines lost (sent by the site and not received by the daemon; must be 0);
- CPU use of the daemon's process (the relay included; it is a small part), % of one core;
- the control cycle's lateness against its schedule (``MotionController.lateness_s``).

Targets: sample-to-target p99 < 1 ms; end-to-end within 3× the bare relay plus one control
period and one telemetry period; no line lost at 1 kHz for 60 s (``--duration 60``).

``--foxglove``: each rate is run twice, without and then with the live Foxglove view
(``rx90tui.record.live``, at its default rate, a WebSocket client in a third process
subscribed to every topic), and the control cycle's lateness of both runs is printed side
by side: the live view must leave it within noise.

``--ros2``: the same, with the ROS 2 node (``rx90tui.ros2.node``, its default rates, a DDS
subscriber to ``/joint_states``, ``/tf`` and ``/diagnostics`` in a third process, loopback, a
domain of its own) instead of the live view: the goal is a lateness p99 within 10 % of the run
without it. ``bench/ros2.py`` measures the node's own latency.

``--collision``: each rate is run twice more, with the collision checks off and on (the
default scene, the table under the arm: every sample's proximity now and at the target and
the path check of the generator's preview, issue 20), alternating, ``--repeat`` times each;
the sample → target p50/p99 of every run are printed with the ratio on / off. Goal: p99 < 1 ms
with the checks on.

``measure(daemon_factory, rate_hz, duration_s)`` is the reusable part: the console's engineer
adds ``--console`` by passing a factory that starts the console in the same process, and
prints both runs side by side.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import multiprocessing as mp
import os
import random
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from rx90tui.config import parse_config
from rx90tui.daemon import Daemon
from rx90tui.protocols.p1_site import PoseSample, format_pose_line
from rx90tui.protocols.p2_telemetry import TelemetryFormat, parse_telemetry

# Each 1 s cycle: the hand wiggles (±5 mm, 0.4 s), holds still, and at 0.7 s steps by 1 cm.
CYCLE_S = 1.0
WIGGLE_S = 0.4
WIGGLE_M = 0.005
STEP_AT_S = 0.7
#: The step comes at a random moment in [STEP_AT_S, STEP_AT_S + STEP_JITTER_S) of its cycle,
#: as an extra line between the site's regular ones: steps on the site's grid (1 s cycles,
#: 10 ms samples) kept one phase to the 20 ms telemetry ticks for a whole run, and the
#: site → DREAMS p50 of two runs differed by up to 16 ms for that alone (issue 21: the live
#: view's "7.5 → 18.7 ms" was that). The same seed in both runs of a comparison.
STEP_JITTER_S = 0.2
STEP_SEED = 21
STEP_M = 0.01
START_DEG = [0.0, 0.0, 0.0, 0.0, 90.0, 0.0]

DaemonFactory = Callable[[int], Daemon]


def default_daemon(site_port: int) -> Daemon:
    """The headless daemon, Optotrak at ``site_port``, every listening port ephemeral."""
    cfg = parse_config(
        {
            "platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}, "opto": {"port": site_port}},
            "params": {"SiteM": 0, "DREAMS_Telem": 1},
            "arm": {"start_pose_deg": START_DEG},
            "teleop": {"stack_size": 200_000},
        }
    )
    return Daemon(cfg, quiet_gc=True)  # as `rx90tui daemon` runs it


# -- the child process: master site + DREAMS client + relay client ---------------------------
def _child(conn: Any, rate_hz: float, duration_s: float) -> None:
    asyncio.run(_child_main(conn, rate_hz, duration_s))


async def _child_main(conn: Any, rate_hz: float, duration_s: float) -> None:
    writers: list[asyncio.StreamWriter] = []

    async def accept(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        writers.append(writer)
        try:
            while await reader.read(4096):
                pass
        except (asyncio.CancelledError, ConnectionError):
            pass  # the run is over

    server = await asyncio.start_server(accept, "127.0.0.1", 0)
    conn.send(server.sockets[0].getsockname()[1])
    dreams_port, relay_port = conn.recv()
    while len(writers) < 2:  # the daemon and the relay
        await asyncio.sleep(0.01)

    fmt = TelemetryFormat()
    telemetry: list[tuple[float, tuple[float, ...]]] = []
    relay_latency: list[float] = []

    async def dreams() -> None:
        reader, _ = await asyncio.open_connection("127.0.0.1", dreams_port)
        while line := await reader.readline():
            telemetry.append((time.monotonic(), parse_telemetry(fmt, line.decode("ascii"))[1]))

    async def relay_client() -> None:
        reader, _ = await asyncio.open_connection("127.0.0.1", relay_port)
        while line := await reader.readline():
            relay_latency.append(time.monotonic() - float(line.split()[0]))

    tasks = [asyncio.ensure_future(dreams()), asyncio.ensure_future(relay_client())]
    await asyncio.sleep(0.3)
    period = 1.0 / rate_hz
    rng = random.Random(STEP_SEED)
    step_at = STEP_AT_S + rng.uniform(0.0, STEP_JITTER_S)
    t0 = time.monotonic()
    sent = regular = 0
    steps: list[float] = []
    base = 0.0
    cycle = 0
    while (now := time.monotonic()) - t0 < duration_s:
        phase = (now - t0) - cycle * CYCLE_S
        if phase >= CYCLE_S:
            cycle += 1
            phase -= CYCLE_S
            step_at = STEP_AT_S + rng.uniform(0.0, STEP_JITTER_S)
        if phase < WIGGLE_S:  # moving: sample → target measured with a moving hand
            y = base + WIGGLE_M * math.sin(2.0 * math.pi * phase / WIGGLE_S)
        else:
            if phase >= step_at and len(steps) <= cycle:  # from rest: end-to-end measured
                base = STEP_M - base
                steps.append(now)
            y = base
        # the site's time field carries the send time (monotonic, shared by the processes)
        line = format_pose_line(PoseSample(time.monotonic(), 0.0, y, 0.0, 0.0, 0.0, 0.0)).encode(
            "ascii"
        )
        for writer in writers:
            writer.write(line)
        sent += 1
        if now >= t0 + regular * period:
            regular += 1
        wake = t0 + regular * period
        step_due = t0 + cycle * CYCLE_S + step_at
        if len(steps) <= cycle and now < step_due < wake:
            wake = step_due  # the step, between two regular lines
        await asyncio.sleep(max(0.0, wake - time.monotonic()))
    await asyncio.sleep(0.5)
    for task in tasks:
        task.cancel()
    conn.send({"sent": sent, "steps": steps, "telemetry": telemetry, "relay": relay_latency})
    server.close()


# -- the bare relay (in the daemon's process) -------------------------------------------------
class Relay:
    """site → relay → client: the floor any daemon's end-to-end latency is compared with."""

    def __init__(self) -> None:
        self.clients: list[asyncio.StreamWriter] = []
        self.server: asyncio.Server | None = None
        self.task: asyncio.Task | None = None

    async def start(self, site_port: int) -> int:
        self.server = await asyncio.start_server(self._accept, "127.0.0.1", 0)
        self.task = asyncio.ensure_future(self._pump(site_port))
        return self.server.sockets[0].getsockname()[1]

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.clients.append(writer)

    async def _pump(self, site_port: int) -> None:
        reader, _ = await asyncio.open_connection("127.0.0.1", site_port)
        while line := await reader.readline():
            for client in self.clients:
                client.write(line)

    def close(self) -> None:
        if self.task is not None:
            self.task.cancel()
        if self.server is not None:
            self.server.close()


def _percentiles(values: list[float]) -> dict[str, float]:
    if not values:
        return {"n": 0, "p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    arr = np.asarray(values)
    return {
        "n": len(values),
        "p50": float(np.percentile(arr, 50)),
        "p99": float(np.percentile(arr, 99)),
        "max": float(arr.max()),
    }


def _end_to_end(
    steps: list[float], telemetry: list[tuple[float, tuple[float, ...]]]
) -> list[float]:
    """For each step: first telemetry line after it whose joints changed, minus the step's send time."""
    out = []
    for t_step in steps:
        before = [q for t, q in telemetry if t <= t_step]
        if not before:
            continue
        rest = np.asarray(before[-1])
        for t, q in telemetry:
            if t > t_step and np.max(np.abs(np.asarray(q) - rest)) > 1e-7:
                out.append(t - t_step)
                break
    return out


def _foxglove_client(port: int, ready: Any) -> None:
    """A Foxglove client (another process): subscribe to every advertised topic, then read
    until the server closes."""
    import json

    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    with connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]) as ws:
        channels: list[int] = []
        while not channels:
            message = ws.recv()
            if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                channels = [c["id"] for c in json.loads(message)["channels"]]
        subscriptions = [{"id": c, "channelId": c} for c in channels]
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        ready.set()
        try:
            while True:
                ws.recv()
        except ConnectionClosed:
            return


def _ros2_subscriber(domain: int, ready: Any, done: Any) -> None:
    """A ROS 2 subscriber (another process) to the node's streams, until ``done`` is set."""
    from rx90tui.ros2 import messages as m
    from rx90tui.ros2.dds import Participant
    from rx90tui.ros2.settings import Ros2Settings

    participant = Participant(Ros2Settings(domain_id=domain))
    readers = [
        participant.reader("/joint_states", m.JointState),
        participant.reader("/tf", m.TFMessage),
        participant.reader("/diagnostics", m.DiagnosticArray),
    ]
    ready.set()
    while not done.wait(0.01):
        for reader in readers:
            reader.take(256)
    participant.close()


async def measure(
    daemon_factory: DaemonFactory,
    rate_hz: float,
    duration_s: float,
    foxglove: bool = False,
    ros2: bool = False,
) -> dict[str, Any]:
    """One run at ``rate_hz`` for ``duration_s``: the figures of the module docstring; with
    ``foxglove`` the live view runs beside the daemon, a client subscribed to every topic; with
    ``ros2`` the ROS 2 node, a subscriber to its streams."""
    parent, child_conn = mp.Pipe()
    child = mp.get_context("spawn").Process(target=_child, args=(child_conn, rate_hz, duration_s))
    child.start()
    loop = asyncio.get_running_loop()
    site_port = await loop.run_in_executor(None, parent.recv)
    daemon = daemon_factory(site_port)
    await daemon.start()
    live, viewer = None, None
    if foxglove:
        from rx90tui.record.live import LivePublisher
        from rx90tui.record.settings import LiveSettings

        live = LivePublisher(daemon.bus, daemon.clock, daemon.config.arm, LiveSettings(port=0))
        live.start()
        ctx = mp.get_context("spawn")
        ready = ctx.Event()
        viewer = ctx.Process(target=_foxglove_client, args=(live.port, ready))
        viewer.start()
        await loop.run_in_executor(None, ready.wait, 30.0)
    node, subscriber, done = None, None, None
    if ros2:
        import random

        from rx90tui.ros2.node import Ros2Node
        from rx90tui.ros2.settings import Ros2Settings

        domain = random.randint(100, 230)
        ctx = mp.get_context("spawn")
        ready, done = ctx.Event(), ctx.Event()
        subscriber = ctx.Process(target=_ros2_subscriber, args=(domain, ready, done))
        subscriber.start()
        await loop.run_in_executor(None, ready.wait, 30.0)
        node = Ros2Node(daemon, Ros2Settings(enabled=True, domain_id=domain))
        await node.start()
    # the start-up (a view's or a node's own start stalls the loop once) is not the figure
    await asyncio.sleep(0.2)
    daemon.motion.lateness_s.clear()
    relay = Relay()
    relay_port = await relay.start(site_port)
    parent.send((daemon.dreams_listener.port, relay_port))
    if node is not None:
        node.cpu_s, node.published = 0.0, {}
    dds_pid = getattr(getattr(node, "_bridge", None), "pid", None)
    cpu0, wall0, dds0 = time.process_time(), time.monotonic(), cpu_of(dds_pid)
    while not parent.poll():
        await asyncio.sleep(0.05)
    result = parent.recv()
    cpu = (time.process_time() - cpu0) / (time.monotonic() - wall0)
    dds_cpu = cpu_of(dds_pid) - dds0
    lateness = list(daemon.motion.lateness_s)
    figures = {
        "rate_hz": rate_hz,
        "duration_s": duration_s,
        "sent": result["sent"],
        "received": daemon.stack.received,
        "lost": result["sent"] - daemon.stack.received,
        "sample_to_target_s": _percentiles(list(daemon.teleop.latency_s)),
        "end_to_end_s": _percentiles(_end_to_end(result["steps"], result["telemetry"])),
        "relay_s": _percentiles(result["relay"]),
        "cpu_core_fraction": cpu,
        "lateness_s": _percentiles(lateness),
        "control_period_s": daemon.config.arm.control_period_s,
        "telemetry_period_s": 1.0 / daemon.config.daemon.telemetry_rate_hz,
        "rejected": dict(daemon.state.rejected),
        "jumps": daemon.teleop.counters.jumps,
        "foxglove": foxglove,
        "foxglove_messages": sum(live.published.values()) if live else 0,
        "ros2": ros2,
        "ros2_messages": sum(node.published.values()) if node else 0,
        "ros2_thread_cpu_s": node.cpu_s if node else 0.0,
        "ros2_dds_cpu_s": dds_cpu,
    }
    relay.close()
    await daemon.stop()
    if live is not None:
        live.stop()
    if viewer is not None:
        viewer.join(10)
    if node is not None and subscriber is not None and done is not None:
        node.stop()
        done.set()
        subscriber.join(10)
    child.join(5)
    return figures


def cpu_of(pid: int | None) -> float:
    """CPU time (s) process ``pid`` used so far (Linux /proc; 0 without a pid)."""
    if pid is None:
        return 0.0
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _ms(p: dict[str, float]) -> str:
    return f"p50 {p['p50'] * 1e3:7.3f}  p99 {p['p99'] * 1e3:7.3f}  max {p['max'] * 1e3:7.3f} ms  (n={p['n']})"


def report(f: dict[str, Any]) -> str:
    budget = 3 * f["relay_s"]["p99"] + f["control_period_s"] + f["telemetry_period_s"]
    lines = [
        f"== {f['rate_hz']:g} Hz for {f['duration_s']:g} s, headless"
        + (
            f", live Foxglove view ({f['foxglove_messages']} messages) =="
            if f["foxglove"]
            else f", ROS 2 node ({f['ros2_messages']} messages) =="
            if f["ros2"]
            else " =="
        ),
        f"  sample → Ruckig target   {_ms(f['sample_to_target_s'])}   target p99 < 1 ms",
        f"  site → DREAMS (moving)   {_ms(f['end_to_end_s'])}   budget p99 {budget * 1e3:.3f} ms",
        f"  bare relay               {_ms(f['relay_s'])}",
        f"  control cycle lateness   {_ms(f['lateness_s'])}",
        f"  lines sent {f['sent']}, received {f['received']}, lost {f['lost']}; rejected {f['rejected']}; jumps {f['jumps']}",
        f"  CPU of the daemon's process: {f['cpu_core_fraction'] * 100:.1f} % of one core",
    ]
    if f["ros2"] and f["ros2_messages"]:
        n = f["ros2_messages"]
        lines.append(
            f"  ROS 2 CPU per published message: node thread {f['ros2_thread_cpu_s'] / n * 1e6:.1f}"
            f" µs, DDS process {f['ros2_dds_cpu_s'] / n * 1e6:.1f} µs"
        )
    return "\n".join(lines)


def daemon_without_collision(site_port: int) -> Daemon:
    """The headless daemon as :func:`default_daemon`, with no collision check at all."""
    daemon = default_daemon(site_port)
    daemon.motion.use_collision(None)
    daemon.teleop.use_collision(None)
    return daemon


async def compare_collision(rate: float, duration_s: float, repeat: int) -> None:
    """Sample → target with the collision checks off and on, alternating runs."""
    figures: dict[str, list[dict[str, float]]] = {"off": [], "on": []}
    for _ in range(repeat):
        for label, factory in (("off", daemon_without_collision), ("on", default_daemon)):
            run = await measure(factory, rate, duration_s)
            figures[label].append(run["sample_to_target_s"])
            print(
                f"  {rate:g} Hz, collision checks {label:>3}: sample → target "
                f"{_ms(run['sample_to_target_s'])}; lost {run['lost']}",
                flush=True,
            )
    for stat in ("p50", "p99"):
        off = sorted(f[stat] for f in figures["off"])
        on = sorted(f[stat] for f in figures["on"])
        mid_off, mid_on = off[len(off) // 2], on[len(on) // 2]
        print(
            f"  {rate:g} Hz sample → target {stat}, median of {repeat} runs: off "
            f"{mid_off * 1e3:.3f} ms, on {mid_on * 1e3:.3f} ms, on / off {mid_on / mid_off:.2f}"
            + ("   goal: on < 1 ms" if stat == "p99" else ""),
            flush=True,
        )


async def main(
    rates: list[float],
    duration_s: float,
    foxglove: bool = False,
    ros2: bool = False,
    collision: bool = False,
    repeat: int = 3,
) -> None:
    for rate in rates:
        if collision:
            await compare_collision(rate, duration_s, repeat)
            continue
        without = await measure(default_daemon, rate, duration_s)
        print(report(without), flush=True)
        if ros2:
            with_node = await measure(default_daemon, rate, duration_s, ros2=True)
            print(report(with_node), flush=True)
            ratio = with_node["lateness_s"]["p99"] / without["lateness_s"]["p99"]
            print(
                f"  lateness without / with the ROS 2 node: {_ms(without['lateness_s'])}\n"
                f"                                          {_ms(with_node['lateness_s'])}\n"
                f"  p99 with / without: {ratio:.2f} (goal: within 1.10)",
                flush=True,
            )
        if foxglove:
            with_view = await measure(default_daemon, rate, duration_s, foxglove=True)
            print(report(with_view), flush=True)
            print(
                f"  lateness without / with the live view: {_ms(without['lateness_s'])}\n"
                f"                                        {_ms(with_view['lateness_s'])}",
                flush=True,
            )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--duration", type=float, default=15.0, help="seconds per rate (60 for the full run)"
    )
    parser.add_argument(
        "--rates", type=float, nargs="+", default=[1000.0, 100.0], help="tracker rates, Hz"
    )
    parser.add_argument(
        "--foxglove",
        action="store_true",
        help="run each rate again with the live Foxglove view and a client, side by side",
    )
    parser.add_argument(
        "--ros2",
        action="store_true",
        help="run each rate again with the ROS 2 node and a subscriber, side by side",
    )
    parser.add_argument(
        "--collision",
        action="store_true",
        help="compare sample → target with the collision checks off and on (alternating runs)",
    )
    parser.add_argument("--repeat", type=int, default=3, help="--collision: runs of each")
    args = parser.parse_args()
    if args.duration <= 0 or any(r <= 0 for r in args.rates) or args.repeat <= 0:
        parser.error("duration, rates and repeat must be positive")
    asyncio.run(
        main(args.rates, args.duration, args.foxglove, args.ros2, args.collision, args.repeat)
    )
