"""``rx90tui replay``: a recorded session re-run through a second daemon moves the arm the same way."""

from __future__ import annotations

import argparse
import asyncio
import time

import numpy as np

from rx90tui.clock import SimulatedClock
from rx90tui.commands import session as record_cli
from rx90tui.core.events import Event, JointsSampled, ParamChanged, SafetyActed, SampleReceived
from rx90tui.record.format import encode_event, encode_header, read_session
from rx90tui.record.recorder import Recorder
from rx90tui.record.replay import ReplayServer, load_samples
from rx90tui.sim.site_sim import HandMotion, SiteSimulator
from tests.conftest import make_config, stop_daemon, wait_for


def write_session(path, events) -> None:
    config = {"platforms": {"opto": {"host": "127.0.0.1", "port": 5999}}}
    path.write_bytes(
        encode_header(part=0, t=0.0, wall=1.7e9, config=config, project_version="x")
        + b"".join(encode_event(e) for e in events)
    )


def sample_event(t: float, site: int, raw: str) -> Event:
    return Event(t, 1.7e9 + t, f"site {site}", SampleReceived(site, raw, ()))


async def read_all(port: int, count: int) -> tuple[list[str], float]:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    start = time.monotonic()
    lines = [(await asyncio.wait_for(reader.readline(), 5)).decode("ascii") for _ in range(count)]
    elapsed = time.monotonic() - start
    writer.close()
    return lines, elapsed


async def test_replay_serves_the_recorded_lines_byte_for_byte_at_the_scaled_timing(tmp_path):
    path = tmp_path / "s.jsonl"
    raws = [f"{i * 0.1!r} 0.1 0.2 0.3 0 0 0.5" for i in range(9)]
    events = [sample_event(5.0 + i * 0.05, 0, raw) for i, raw in enumerate(raws)]  # 0.4 s recorded
    events.insert(3, Event(5.12, 1.7e9, "console", ParamChanged("Susp", 0, 1)))
    events.append(sample_event(5.5, 1, "ignored 1 2 3 4 5 6"))
    write_session(path, events)
    samples = load_samples(path, site=0)
    assert (
        samples.site == 0
        and samples.recorded_port() == 5999
        and abs(samples.duration_s - 0.4) < 1e-9
    )
    server = ReplayServer(samples.lines, speed=2.0)
    await server.start()
    try:
        lines, elapsed = await read_all(server.bound_port, len(raws))
        await wait_for(server.finished.is_set, 2.0, "the end of the replay")
    finally:
        await server.stop()
    assert lines == [raw + "\n" for raw in raws]
    assert elapsed >= 0.4 / 2.0 - 0.01  # the last line is not sent before its (scaled) time
    assert server.sent == len(raws)


async def test_the_replay_command_refuses_bad_arguments_and_empty_sessions(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    record_cli.add_parsers(parser.add_subparsers())
    empty = tmp_path / "empty.jsonl"
    write_session(empty, [Event(1.0, 1.7e9, "console", ParamChanged("Susp", 0, 1))])
    args = parser.parse_args(["replay", str(empty), "--speed", "0"])
    assert await asyncio.to_thread(args.func, args) == 2
    args = parser.parse_args(["replay", str(empty)])
    assert await asyncio.to_thread(args.func, args) == 1
    assert "no master-site samples" in capsys.readouterr().err
    args = parser.parse_args(["replay", str(tmp_path / "missing.jsonl")])
    assert await asyncio.to_thread(args.func, args) == 1


def trajectory(events: list[Event]) -> tuple[np.ndarray, np.ndarray]:
    """Measured joints (N, 6) against seconds since the daemon received its first sample."""
    first = next(e.t for e in events if isinstance(e.payload, SampleReceived))
    joints = [e for e in events if isinstance(e.payload, JointsSampled) and e.t >= first]
    return np.array([e.t - first for e in joints]), np.array(
        [e.payload.measured_rad for e in joints], dtype=float
    )


async def test_a_recorded_session_replays_into_the_same_arm_trajectory(tmp_path, daemon_factory):
    # Each run on a simulated clock shared by its site and its daemon (real sockets between
    # them): the machine's load never stretches one run's timing and not the other's.
    # 1. record: a simulated hand (a gentle figure, well inside the workspace) drives daemon A
    clock_a = SimulatedClock()
    sim = SiteSimulator(
        "127.0.0.1", 0, 100.0, HandMotion(amplitude_m=0.08, period_s=3.0), clock=clock_a
    )
    await sim.start()
    params = {"SiteM": 0, "RobotRX90": 1}
    recording = await daemon_factory(
        make_config(params=params, site_ports={"opto": sim.bound_port}), clock=clock_a
    )
    path = tmp_path / "session.jsonl"
    recorder = Recorder(recording.recording_source(), path)
    recorder.start()
    samples_seen: list[Event] = []
    recording.bus.subscribe(samples_seen.append, {SampleReceived})
    assert await clock_a.run_until(lambda: len(samples_seen) >= 200, 10.0, 0.004)
    await stop_daemon(recording)
    recorder.stop()
    await sim.stop()
    recorded = read_session(path)
    assert recorded.problems == []

    # 2. replay the file into daemon B, a fresh daemon from the same start pose
    clock_b = SimulatedClock()
    samples = load_samples(path)
    server = ReplayServer(samples.lines, clock=clock_b)
    await server.start()
    replayed: list[Event] = []
    replaying_daemon = await daemon_factory(
        make_config(params=params, site_ports={"opto": server.bound_port}), clock=clock_b
    )
    replaying_daemon.bus.subscribe(replayed.append, {SampleReceived, JointsSampled, SafetyActed})
    assert await clock_b.run_until(server.finished.is_set, 10.0, 0.004)
    last = len(replayed)
    assert await clock_b.run_until(lambda: len(replayed) > last + 3, 2.0, 0.004)
    await stop_daemon(replaying_daemon)  # before the site goes away: no reconnection left
    await server.stop()

    # 3. the arm followed the same path: B received the same lines and its joints match A's
    assert [e.payload.raw for e in replayed if isinstance(e.payload, SampleReceived)] == [
        line.raw.decode()[:-1] for line in samples.lines
    ]
    t_a, q_a = trajectory(recorded.events)
    t_b, q_b = trajectory(replayed)
    end = min(t_a[-1], t_b[-1], samples.duration_s)
    path_a, path_b = q_a[t_a <= end], q_b[t_b <= end]
    excursion = np.ptp(path_a, axis=0)
    # The arm must have gone the same way: every point of each run's joint path lies near the
    # other run's path (the largest nearest-point distance, each joint, both ways).
    # Tolerance: a line crosses the socket within a clock step or the next (4 ms), and the
    # 50 Hz telemetry samples each path at its own points; comparing paths rather than
    # time-aligned values keeps that out, leaving about half a telemetry step (< 0.005 rad at
    # these joint speeds). 0.01 rad (0.6°) allows for it and is a small fraction of how far
    # the joints moved (checked below), so a replay that lost, reordered or altered samples
    # would fail.
    gaps = np.abs(path_a[:, None, :] - path_b[None, :, :]).max(axis=2)  # (Na, Nb), rad
    worst_rad = max(gaps.min(axis=1).max(), gaps.min(axis=0).max())
    tolerance_rad = 0.01
    assert excursion.max() > 8 * tolerance_rad, excursion
    safety_a = [e.payload.name for e in recorded.events if isinstance(e.payload, SafetyActed)]
    safety_b = [e.payload.name for e in replayed if isinstance(e.payload, SafetyActed)]
    assert worst_rad < tolerance_rad, (worst_rad, excursion, safety_a, safety_b)
    assert abs(t_b[-1] - t_a[-1]) < 0.5  # and it took about as long
