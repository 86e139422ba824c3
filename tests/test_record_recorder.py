"""The recorder's guarantees: everything written, nothing important dropped, failures reported."""

from __future__ import annotations

import asyncio
import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

from rx90tui import __version__
from rx90tui.clock import MonotonicClock
from rx90tui.config import parse_config
from rx90tui.core.events import (
    EventBus,
    JointsSampled,
    LogNoted,
    ParamChanged,
    RecorderReported,
    SafetyActed,
    SampleReceived,
)
from rx90tui.core.state import DaemonState
from rx90tui.record.format import FORMAT_NAME, RECORDER_KIND, read_session
from rx90tui.record.recorder import Recorder, RecordingSource, open_exclusive
from rx90tui.record.settings import RecordSettings
from tests.conftest import LineClient, make_config, wait_for

MAIN = Path(__file__).resolve().parents[1]


class BusDaemon:
    """What the recorder uses of a Daemon — bus, clock, config, state, call_soon — no sockets."""

    def __init__(self, loop: asyncio.AbstractEventLoop | None = None) -> None:
        self.clock = MonotonicClock()
        self.bus = EventBus(self.clock)
        self.config = parse_config({})
        self.state = DaemonState(self.bus)
        self._event_loop = loop

    def call_soon(self, fn, *args) -> None:
        if self._event_loop is None:
            raise RuntimeError("daemon not started")
        self._event_loop.call_soon_threadsafe(fn, *args)

    def recording_source(self) -> RecordingSource:
        return RecordingSource(
            self.bus,
            self.clock,
            self.state,
            self.config.to_mapping,
            self.config.record,
            self.call_soon,
        )

    def sample(self, i: int) -> None:
        raw = f"{i * 0.001!r} 0.1 0.2 0.3 0.01 0.02 0.03"
        values = (i * 0.001, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
        self.bus.publish(SampleReceived(0, raw, values), "site 0")


class GatedFile:
    """A session file whose writes (after the header) block until ``gate`` is set."""

    def __init__(self, path: Path) -> None:
        self.file = open_exclusive(path)
        self.gate = threading.Event()
        self.blocked = threading.Event()
        self.writes = 0

    def write(self, data) -> int:
        self.writes += 1
        if self.writes > 1:
            self.blocked.set()
            assert self.gate.wait(10), "the test never opened the gate"
        return self.file.write(data)

    def fileno(self) -> int:
        return self.file.fileno()

    def close(self) -> None:
        self.file.close()


def logs(bus: EventBus, level: str) -> list[str]:
    messages: list[str] = []
    bus.subscribe(
        lambda e: messages.append(e.payload.message) if e.payload.level == level else None,
        {LogNoted},
    )
    return messages


async def test_every_event_is_recorded_in_order_after_a_header_with_the_configuration(tmp_path):
    daemon = BusDaemon(asyncio.get_running_loop())
    path = tmp_path / "s.jsonl"
    recorder = Recorder(daemon.recording_source(), path)
    recorder.start()
    daemon.state.set_params({"CoefDem": 0.5}, "ihm 127.0.0.1:4000")
    daemon.sample(1)
    daemon.bus.publish(JointsSampled(1.0, (0.0,) * 6, (0.1,) * 6), "arm")
    daemon.state.add_hold("operator_stop", "latched", "stop requested from console", "console")
    recorder.stop()
    recorder.stop()  # idempotent
    session = read_session(path)
    header = session.header
    assert header["format"] == FORMAT_NAME and header["rx90tui_version"] == __version__
    assert header["config"] == json.loads(json.dumps(daemon.config.to_mapping()))
    assert header["initial"]["fields"]["CoefDem"] == 1.0  # before the change below
    kinds = [(e.kind, e.source) for e in session.events]
    assert kinds == [
        ("param", "ihm 127.0.0.1:4000"),
        ("sample", "site 0"),
        ("joints", "arm"),
        ("hold", "console"),
        (RECORDER_KIND, "recorder"),
    ]
    assert session.events[0].payload == ParamChanged("CoefDem", 1.0, 0.5)
    assert session.events[2].payload.measured_rad == (0.1,) * 6
    assert all(e.wall > 1e9 and e.t > 0 for e in session.events)
    status = recorder.status()
    assert status.events_written == 5 and status.events_dropped == 0 and not status.active
    assert status.bytes_written == path.stat().st_size and status.error is None


async def test_events_reach_the_file_while_recording_not_only_at_stop(tmp_path):
    daemon = BusDaemon(asyncio.get_running_loop())
    path = tmp_path / "s.jsonl"
    recorder = Recorder(daemon.recording_source(), path)
    recorder.start()
    assert recorder.status().active
    daemon.sample(42)
    await wait_for(lambda: b'"raw":"0.042 ' in path.read_bytes(), 2.0, "the sample in the file")
    daemon.bus.publish(SafetyActed("watchdog", "no sample for 100 ms"), "teleop")
    await wait_for(lambda: b'"watchdog"' in path.read_bytes(), 2.0, "the safety event in the file")
    # the writer thread counts a batch just after writing it: wait for the count, then see
    # that it counted each event once
    await wait_for(lambda: recorder.status().events_written >= 2, 2.0, "both events counted")
    assert recorder.status().events_written == 2
    recorder.stop()


async def test_the_default_queue_holds_ten_seconds_of_1khz_samples_without_dropping_any(tmp_path):
    daemon = BusDaemon(asyncio.get_running_loop())
    gated: list[GatedFile] = []
    recorder = Recorder(
        daemon.recording_source(),
        tmp_path / "s.jsonl",
        opener=lambda p: gated.append(GatedFile(p)) or gated[0],
    )
    recorder.start()
    daemon.sample(0)
    assert gated[0].blocked.wait(5)  # the writer is stuck in a write: everything queues
    for i in range(1, 10_001):
        daemon.sample(i)
        if i % 20 == 0:
            daemon.bus.publish(JointsSampled(i, (0.0,) * 6, (0.0,) * 6), "arm")
    assert recorder.status().events_dropped == 0
    gated[0].gate.set()
    recorder.stop()
    assert recorder.status().events_written == 10_001 + 500 + 1


async def test_on_overflow_samples_are_decimated_and_nothing_else_is_lost(tmp_path):
    daemon = BusDaemon(asyncio.get_running_loop())
    warnings = logs(daemon.bus, "warning")
    gated: list[GatedFile] = []
    path = tmp_path / "s.jsonl"
    settings = RecordSettings(queue_events=1000)
    recorder = Recorder(
        daemon.recording_source(),
        path,
        settings,
        opener=lambda p: gated.append(GatedFile(p)) or gated[0],
    )
    recorder.start()
    daemon.sample(0)
    assert gated[0].blocked.wait(5)
    for i in range(1, 3001):
        daemon.sample(i)
        if i % 10 == 0:
            daemon.bus.publish(ParamChanged("CoefDem", i, i + 1), "console")
            daemon.bus.publish(SafetyActed("jump", str(i)), "teleop")
    dropped = recorder.status().events_dropped
    assert dropped > 1500  # far more than the queue holds were offered
    gated[0].gate.set()
    await wait_for(lambda: warnings, 5.0, "the overflow warning on the bus")
    recorder.stop()
    session = read_session(path)
    params = [e.payload.old for e in session.events if isinstance(e.payload, ParamChanged)]
    assert params == list(range(10, 3001, 10))  # every one, in order
    assert [e.payload.detail for e in session.events if isinstance(e.payload, SafetyActed)] == [
        str(i) for i in range(10, 3001, 10)
    ]
    samples = [e for e in session.events if isinstance(e.payload, SampleReceived)]
    assert len(samples) + dropped == 3001
    # below half the queue (500 entries, 5 of 6 of them samples) every sample fits: about 417;
    # past it, one in ten was still kept; past the capacity, none
    assert 420 < len(samples) < 1000
    overflow = [
        e.payload
        for e in session.events
        if isinstance(e.payload, RecorderReported) and e.payload.event == "overflow"
    ]
    assert overflow and sum(overflow[-1].dropped.values()) == dropped
    assert "overflowed" in warnings[0] and recorder.status().events_dropped == dropped


async def test_an_unwritable_path_is_reported_at_once_and_recording_nothing_harms_nothing(tmp_path):
    daemon = BusDaemon(asyncio.get_running_loop())
    errors = logs(daemon.bus, "error")
    (tmp_path / "plain-file").write_text("x")
    # a file is no directory
    recorder = Recorder(daemon.recording_source(), tmp_path / "plain-file" / "s.jsonl")
    recorder.start()
    status = recorder.status()
    assert not status.active and "cannot create" in (status.error or "")
    await wait_for(lambda: errors, 2.0, "the error on the bus")
    assert "recording stopped" in errors[0]
    daemon.sample(1)  # the bus still works; the recorder ignores it
    recorder.stop()


async def test_an_existing_session_is_never_overwritten(tmp_path):
    daemon = BusDaemon(asyncio.get_running_loop())
    path = tmp_path / "s.jsonl"
    path.write_text("precious\n")
    recorder = Recorder(daemon.recording_source(), path)
    recorder.start()
    assert "already exists" in (recorder.status().error or "")
    recorder.stop()
    assert path.read_text() == "precious\n"


class FullDisk:
    """A session file on a disk that fills up after the header and one batch."""

    def __init__(self, path: Path) -> None:
        self.file = open_exclusive(path)
        self.writes = 0

    def write(self, data) -> int:
        self.writes += 1
        if self.writes > 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self.file.write(data)

    def fileno(self) -> int:
        return self.file.fileno()

    def close(self) -> None:
        self.file.close()


async def test_a_full_disk_is_reported_and_the_daemon_keeps_running(tmp_path, daemon_factory):
    daemon = await daemon_factory(make_config(params={"SiteM": 3, "RobotRX90": 1}))
    errors = logs(daemon.bus, "error")
    joints: list[object] = []
    daemon.bus.subscribe(joints.append, {JointsSampled})
    recorder = Recorder(daemon.recording_source(), tmp_path / "s.jsonl", opener=FullDisk)
    recorder.start()
    await wait_for(lambda: recorder.status().error, 5.0, "the write failure")
    assert "No space left" in recorder.status().error and not recorder.status().active
    await wait_for(lambda: errors, 2.0, "the error on the bus")
    # the daemon is alive: it answers the legacy IHM and its telemetry goes on
    client = await LineClient.connect(daemon.ihm_listener.port)
    assert len(await client.ask_states()) == 8
    await client.close()
    seen = len(joints)
    await wait_for(lambda: len(joints) > seen + 3, 2.0, "telemetry after the failure")
    assert not any(task.done() for task in daemon._tasks)
    recorder.stop()


def run_script(source: str, timeout: float = 60) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(MAIN)}
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(source)],
        cwd=MAIN,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_a_file_size_limit_is_reported_without_stopping_the_process(tmp_path):
    path = tmp_path / "s.jsonl"
    result = run_script(
        f"""
        import asyncio, json, resource
        from rx90tui.core.events import LogNoted
        from rx90tui.record.recorder import Recorder
        from tests.test_record_recorder import BusDaemon

        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))

        async def main():
            daemon = BusDaemon(asyncio.get_running_loop())
            errors = []
            daemon.bus.subscribe(lambda e: errors.append(e.payload), {{LogNoted}})
            recorder = Recorder(daemon.recording_source(), {str(path)!r})
            recorder.start()
            i = 0
            while not errors and i < 200_000:
                i += 1
                daemon.sample(i)
                if i % 100 == 0:
                    await asyncio.sleep(0.001)
            for j in range(1000):  # publishing goes on after the failure
                daemon.sample(j)
            recorder.stop()
            log = [{{"level": e.level, "message": e.message}} for e in errors[:1]]
            print(json.dumps({{"error": recorder.status().error, "log": log}}))

        asyncio.run(main())
        """
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert "File too large" in report["error"]
    assert report["log"][0]["level"] == "error" and "File too large" in report["log"][0]["message"]
    assert path.stat().st_size <= 100_000
    session = read_session(path)
    assert len(session.events) > 100 and len(session.problems) <= 1


def test_sigkill_during_a_high_rate_session_leaves_a_file_whose_complete_lines_all_parse(tmp_path):
    path = tmp_path / "s.jsonl"
    env = {**os.environ, "PYTHONPATH": str(MAIN)}
    script = textwrap.dedent(
        f"""
        import asyncio
        from rx90tui.core.events import JointsSampled
        from rx90tui.record.recorder import Recorder
        from tests.test_record_recorder import BusDaemon

        async def main():
            daemon = BusDaemon(asyncio.get_running_loop())
            Recorder(daemon.recording_source(), {str(path)!r}).start()
            i = 0
            while True:  # far above any tracker's rate: samples and telemetry
                i += 1
                daemon.sample(i)
                if i % 4 == 0:
                    q = (i * 1e-4,) * 6
                    daemon.bus.publish(JointsSampled(i, q, q), "arm")
                if i % 200 == 0:
                    # a real pause, as the daemon's loop has between samples: with only
                    # sleep(0), the writer thread's share of the GIL depends on the machine
                    await asyncio.sleep(0.0005)

        asyncio.run(main())
        """
    )
    process = subprocess.Popen(
        [sys.executable, "-c", script], cwd=MAIN, env=env, stderr=subprocess.PIPE
    )
    try:
        deadline = time.monotonic() + 30
        while not (path.exists() and path.stat().st_size > 2_000_000):
            assert process.poll() is None, process.stderr.read().decode()
            assert time.monotonic() < deadline, "the recording did not grow"
            time.sleep(0.02)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(10)
    finally:
        if process.poll() is None:
            process.kill()
        process.stderr.close()
    data = path.read_bytes()
    lines = data.split(b"\n")
    complete, tail = lines[:-1], lines[-1]
    for line in complete:
        json.loads(line)  # every complete line parses
    session = read_session(path)
    assert len(session.events) == len(complete) - 1  # all but the header
    assert [p.partial_last_line for p in session.problems] == ([True] if tail else [])
    assert {e.kind for e in session.events} == {"sample", "joints"}


async def test_large_sessions_rotate_and_closed_parts_are_gzipped(tmp_path):
    daemon = BusDaemon(asyncio.get_running_loop())
    path = tmp_path / "s.jsonl"
    recorder = Recorder(
        daemon.recording_source(), path, RecordSettings(rotate_bytes=30_000, compress_rotated=True)
    )
    recorder.start()
    for i in range(1500):
        daemon.sample(i)
        if i % 50 == 49:
            # rotation happens between batches: wait until the writer has taken this one
            deadline = time.monotonic() + 10
            while recorder.status().events_written < i + 1:
                assert time.monotonic() < deadline, "the writer did not keep up"
                await asyncio.sleep(0.001)
    recorder.stop()
    session = read_session(path)
    assert len(session.parts) >= 3
    assert all(p.suffix == ".gz" for p in session.parts[:-1]) and session.parts[-1].suffix != ".gz"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        p.name for p in session.parts
    )  # no leftovers
    samples = [e for e in session.events if isinstance(e.payload, SampleReceived)]
    assert [e.payload.raw for e in samples] == [
        f"{i * 0.001!r} 0.1 0.2 0.3 0.01 0.02 0.03" for i in range(1500)
    ]
    assert session.problems == []
    assert recorder.status().part_path == str(session.parts[-1])
