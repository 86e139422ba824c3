"""Issue 21, fault 1: stopping a recording never blocks the daemon's loop.

``Recorder.stop`` joined the writer and gzip threads on the daemon's loop, reached through
``Session.stop_recording`` from a console or the control socket while the arm may move:
12–31 ms in demo mode, once 432 ms, which tripped the 100 ms teleoperation watchdog (the control
period is 4 ms). Now the join runs on a worker thread and the front end's answer waits for it.

The test makes the disk stall (the writer's writes wait for the test's release), stops the
recording through the control socket while the arm follows a tracker, and goes on following on
the simulated clock: every control cycle runs on time and no watchdog hold comes while the stop
waits for the disk; released, the stop answers and the file holds everything, closed cleanly.
"""

from __future__ import annotations

import asyncio
import json
import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import rx90tui.record.recorder as recorder_module
from rx90tui.clock import SimulatedClock
from rx90tui.core.events import Event, HoldChanged, RecorderReported, SafetyActed, SampleReceived
from rx90tui.core.holds import WATCHDOG
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.record.format import read_session
from rx90tui.runtime import Session
from tests.conftest import make_config

#: How long a stalled write waits for the release at most (s, real time), so that a loop that
#: blocks on the stop (the fault) fails the test instead of hanging it.
STALL_LIMIT_S = 5.0


class StallingFile:
    """A session file whose writes wait, once :meth:`stall` is called, until :attr:`release`."""

    def __init__(self, file: Any) -> None:
        self.file = file
        self.release = threading.Event()
        self.stalled = threading.Event()  # a write is waiting
        self._stalling = False

    def stall(self) -> None:
        self._stalling = True

    def write(self, data: Any) -> int | None:
        if self._stalling:
            self.stalled.set()
            self.release.wait(STALL_LIMIT_S)
        return self.file.write(data)

    def fileno(self) -> int:
        return self.file.fileno()

    def close(self) -> None:
        self.file.close()


class Control:
    """A client of the control socket (real UNIX socket), as an attached console is; a task
    keeps every message it receives."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        self.messages: list[dict[str, Any]] = []
        self._reading = asyncio.ensure_future(self._read())

    @classmethod
    async def attach(cls, path: Path, clock: SimulatedClock) -> Control:
        reader, writer = await asyncio.open_unix_connection(str(path), limit=1 << 24)
        control = cls(reader, writer)
        control.send({"t": "hello", "name": "test", "read_only": False})
        assert await clock.run_until(lambda: control.received("welcome"), 5.0)
        return control

    async def _read(self) -> None:
        while line := await self.reader.readline():
            self.messages.append(json.loads(line))

    def send(self, message: dict[str, Any]) -> None:
        self.writer.write(json.dumps(message).encode() + b"\n")

    def received(self, kind: str) -> dict[str, Any] | None:
        """The first message of that type received so far."""
        return next((m for m in self.messages if m["t"] == kind), None)

    def close(self) -> None:
        self._reading.cancel()
        self.writer.close()


async def follow(session: Session, clock: SimulatedClock, t_hand: float, seconds: float) -> float:
    """A hand swaying along x at 100 Hz, fed to the daemon; the clock moves with it."""
    for _ in range(round(seconds * 100)):
        t_hand += 0.01
        x = 0.05 * math.sin(2.0 * math.pi * t_hand / 1.5)
        session.daemon.handle_sample(0, PoseSample(t_hand, x, 0.0, 0.0, 0.0, 0.0, 0.0), "")
        await clock.advance(0.01)
    return t_hand


async def test_stopping_a_recording_while_following_never_blocks_the_control_loop(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    files: list[StallingFile] = []
    open_exclusive = recorder_module.open_exclusive

    def stalling_opener(path: Path) -> StallingFile:
        files.append(StallingFile(open_exclusive(path)))
        return files[-1]

    monkeypatch.setattr(recorder_module, "open_exclusive", stalling_opener)
    clock = SimulatedClock()
    session = Session(make_config(params={"SiteM": 0, "RobotRX90": 1}), clock=clock)
    await session.start()
    d = session.daemon
    events: list[Event] = []
    d.bus.subscribe(events.append)
    control: Control | None = None
    try:
        path = tmp_path / "s.jsonl"
        await session.start_recording(path)
        t_hand = await follow(session, clock, 0.0, 1.0)
        assert d.teleop.engaged and np.max(np.abs(d.motion.commanded.v)) > 0.05, "not following"
        assert session.control is not None
        control = await Control.attach(session.control.path, clock)

        files[0].stall()
        control.send({"t": "do", "id": 1, "op": "stop_recording", "args": {}})
        first_event, cycles, lateness = len(events), d.motion.cycles, len(d.motion.lateness_s)
        samples_before = sum(isinstance(e.payload, SampleReceived) for e in events)
        t_hand = await follow(session, clock, t_hand, 0.5)  # the hand goes on; the disk is stuck

        assert files[0].stalled.is_set(), "the writer never waited for the disk"
        assert control.received("done") is None, (
            "the stop was over before the disk came back: the loop waited for it"
        )
        assert d.motion.cycles - cycles >= 124, "the control loop did not run during the stop"
        late = list(d.motion.lateness_s)[lateness:]
        assert late and max(late) <= 0.005, f"a control cycle {max(late) * 1e3:.1f} ms late"
        during = events[first_event:]
        assert not [
            e for e in during if isinstance(e.payload, HoldChanged) and e.payload.name == WATCHDOG
        ], "the watchdog held the arm during the stop"
        assert not [e for e in during if isinstance(e.payload, SafetyActed)]
        assert d.teleop.engaged

        files[0].release.set()  # the disk comes back: the stop ends, and says so
        done = None
        async with asyncio.timeout(10):
            while done is None:
                await asyncio.sleep(0.01)  # real time: the writer thread finishes the file
                done = control.received("done")
        assert done["ok"] and done["result"] == str(path)
        assert session.recorder is not None and not session.recorder.status().active

        recorded = read_session(path)
        assert not recorded.problems, recorded.problems
        kinds = [e.payload for e in recorded.events]
        assert isinstance(kinds[-1], RecorderReported) and kinds[-1].event == "stopped"
        # every sample the daemon took before the stop was asked for is in the file
        samples = sum(isinstance(p, SampleReceived) for p in kinds)
        assert samples >= samples_before
    finally:
        if control is not None:
            control.close()
        for file in files:
            file.release.set()
        stopping = asyncio.ensure_future(session.stop())
        while not stopping.done():
            await clock.advance(0.004)
        await stopping
