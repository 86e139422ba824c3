"""Benchmark: recording a 1 kHz teleoperation session, and what it costs the teleoperation.

A real daemon (simulated arm, real Pinocchio/Ruckig pipeline) follows a simulated master site
streaming 1000 P1 lines a second over loopback, with joint telemetry at the configured rate.
The run alternates phases without and with a recorder subscribed (same process, same run, so
the machine's load affects both alike) and measures, per sample:

- ``handle_sample``: the time ``Daemon.handle_sample`` takes (stack push, the bus — where the
  recorder's callback runs —, the teleoperation pipeline up to the motion controller);
- ``to target``: from the sample's arrival in ``handle_sample`` to the joint target being
  handed to ``daemon.motion.stream_target`` (the teleoperation latency the recorder could add).

It reports events written per second, bytes per minute, events dropped, and p50/p99/max of both
latencies with and without recording. A second, synthetic part measures the writer's ceiling:
events per second a recorder absorbs from a bus publishing as fast as it can.

Run: ``PYTHONPATH=. python bench/recording.py [--seconds 24] [--phase 3] [--rate 1000]``.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rx90tui.clock import MonotonicClock
from rx90tui.config import parse_config
from rx90tui.core.events import EventBus, JointsSampled, SampleReceived
from rx90tui.daemon import Daemon
from rx90tui.record.recorder import Recorder, RecordingSource
from rx90tui.sim.site_sim import HandMotion, SiteSimulator


def percentiles(values_s: list[float]) -> str:
    if not values_s:
        return "no samples"
    us = np.asarray(values_s) * 1e6
    return f"p50 {np.percentile(us, 50):7.1f} µs  p99 {np.percentile(us, 99):7.1f} µs  max {us.max():8.1f} µs  (n={len(us)})"


async def teleoperation_run(
    seconds: float, phase_s: float, rate_hz: float, telemetry_hz: float, folder: Path
) -> None:
    sim = SiteSimulator("127.0.0.1", 0, rate_hz, HandMotion(amplitude_m=0.03, period_s=8.0))
    await sim.start()
    config = parse_config(
        {
            "platforms": {
                "ihm": {"port": 0},
                "dreams": {"port": 0},
                "opto": {"port": sim.bound_port},
            },
            "params": {"SiteM": 0, "RobotRX90": 1},
            "daemon": {"telemetry_rate_hz": telemetry_hz},
        }
    )
    daemon = Daemon(config, quiet_gc=True)  # as `rx90tui daemon` runs it
    recording = False
    durations: dict[bool, list[float]] = {False: [], True: []}
    to_target: dict[bool, list[float]] = {False: [], True: []}
    arrival: list[float | None] = [None]

    original_handle = daemon.handle_sample
    original_stream = daemon.motion.stream_target

    def timed_handle(site, sample, raw):  # instance attribute: the site client is given this one
        start = time.perf_counter()
        arrival[0] = start
        original_handle(site, sample, raw)
        arrival[0] = None
        durations[recording].append(time.perf_counter() - start)

    def timed_stream(q_target):
        if arrival[0] is not None:
            to_target[recording].append(time.perf_counter() - arrival[0])
        return original_stream(q_target)

    daemon.handle_sample = timed_handle
    daemon.motion.stream_target = timed_stream
    await daemon.start()
    await asyncio.sleep(1.0)  # connect and engage before measuring
    for v in (durations, to_target):
        v[False].clear()
        v[True].clear()
    written = bytes_ = dropped = 0
    on_time = 0.0
    phase = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        phase += 1
        recorder = None
        if phase % 2 == 0:
            recorder = Recorder(daemon.recording_source(), folder / f"bench-{phase}.jsonl")
            recorder.start()
        recording = recorder is not None
        t0 = time.monotonic()
        await asyncio.sleep(phase_s)
        recording = False
        if recorder is not None:
            recorder.stop()
            status = recorder.status()
            assert status.error is None, status.error
            on_time += time.monotonic() - t0
            written += status.events_written
            bytes_ += status.bytes_written
            dropped += status.events_dropped
    teleop = daemon.teleop.engaged
    await daemon.stop()
    await sim.stop()
    received = len(durations[False]) + len(durations[True])
    print(
        f"teleoperation run: {seconds:.0f} s, phases of {phase_s:g} s alternating off/on recording"
    )
    print(
        f"  site rate {rate_hz:g} Hz (received {received / seconds:.0f} samples/s), telemetry {telemetry_hz:g} Hz"
    )
    print(
        f"  engaged at the end: {teleop}; motion targets handed over: {len(to_target[False]) + len(to_target[True])}"
    )
    print(
        f"  recording: {written / on_time:.0f} events written/s, {bytes_ / on_time * 60 / 1e6:.1f} MB/min, {dropped} dropped"
    )
    print(f"  handle_sample, without recording: {percentiles(durations[False])}")
    print(f"  handle_sample, with recording:    {percentiles(durations[True])}")
    print(f"  arrival -> motion target, without: {percentiles(to_target[False])}")
    print(f"  arrival -> motion target, with:    {percentiles(to_target[True])}")


class _BusOnly:
    def __init__(self) -> None:
        self.clock = MonotonicClock()
        self.bus = EventBus(self.clock)
        self.config = parse_config({})

    def call_soon(self, fn, *args) -> None:
        raise RuntimeError("no loop")

    def recording_source(self) -> RecordingSource:
        return RecordingSource(
            self.bus, self.clock, None, self.config.to_mapping, self.config.record, self.call_soon
        )


def writer_ceiling(events: int, folder: Path) -> None:
    daemon = _BusOnly()
    recorder = Recorder(daemon.recording_source(), folder / "ceiling.jsonl")
    recorder.start()
    values = (0.001, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
    raw = "0.001 0.1 0.2 0.3 0.01 0.02 0.03"
    start = time.perf_counter()
    for i in range(events):
        daemon.bus.publish(SampleReceived(0, raw, values), "site 0")
        if i % 20 == 0:
            daemon.bus.publish(JointsSampled(daemon.clock.now(), values[:6], values[:6]), "arm")
    published = time.perf_counter() - start
    recorder.stop()
    total = time.perf_counter() - start
    status = recorder.status()
    print(
        f"writer ceiling: {status.events_written} events in {total:.2f} s = {status.events_written / total:.0f} events/s "
        f"written ({published / (events * 1.05) * 1e6:.1f} µs per publish on the bus side), "
        f"{status.events_dropped} dropped, {status.bytes_written / status.events_written:.0f} bytes/event"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--seconds", type=float, default=24.0, help="length of the teleoperation run (s)"
    )
    parser.add_argument("--phase", type=float, default=3.0, help="length of each off/on phase (s)")
    parser.add_argument("--rate", type=float, default=1000.0, help="master-site rate (Hz)")
    parser.add_argument("--telemetry", type=float, default=50.0, help="telemetry rate (Hz)")
    parser.add_argument(
        "--ceiling-events", type=int, default=200_000, help="events for the writer-ceiling part"
    )
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        asyncio.run(teleoperation_run(args.seconds, args.phase, args.rate, args.telemetry, folder))
        writer_ceiling(args.ceiling_events, folder)
    return 0


if __name__ == "__main__":
    sys.exit(main())
