"""The serving side shared by the master-site drivers: every client gets every line, the save
file holds what was streamed, and a lost device is said once (real sockets on 127.0.0.1)."""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path

import pytest

from rx90tui.drivers.stream import P1Stream
from rx90tui.protocols.p1_site import PoseSample, parse_pose_line
from tests.conftest import wait_for


async def test_every_client_gets_the_lines_and_the_save_file_holds_them(tmp_path: Path) -> None:
    save = tmp_path / "fob.p1"
    stream = P1Stream("fob", "127.0.0.1", 0, save=save)
    await stream.start()
    try:
        clients = [await asyncio.open_connection("127.0.0.1", stream.bound_port) for _ in range(2)]
        await wait_for(lambda: len(stream.server.outbox.clients) == 2)
        samples = [PoseSample(0.01 * i, 0.1, -0.2, 0.3, 0.01, 0.02, i * 0.1) for i in range(5)]
        for s in samples:
            assert stream.send(s) == 2
        for reader, _ in clients:
            got = [parse_pose_line((await reader.readline()).decode()) for _ in samples]
            assert got == samples
        for _, writer in clients:
            writer.close()
    finally:
        await stream.stop()
    assert [parse_pose_line(x) for x in save.read_text().splitlines()] == samples


async def test_an_existing_save_file_is_never_overwritten(tmp_path: Path) -> None:
    save = tmp_path / "kept.p1"
    save.write_text("a previous session\n")
    with pytest.raises(FileExistsError):
        await P1Stream("fob", "127.0.0.1", 0, save=save).start()
    assert save.read_text() == "a previous session\n"


async def test_a_lost_device_is_said_once_until_it_changes(caplog) -> None:
    stream = P1Stream("fob", "127.0.0.1", 0)
    await stream.start()
    try:
        with caplog.at_level(logging.INFO, logger="rx90tui.drivers.fob"):
            for _ in range(50):
                stream.device_lost("no record for 1.0 s (silent device)")
            stream.device_lost("unplugged: [Errno 5] Input/output error")
            stream.send(PoseSample(1.0, 0, 0, 0, 0, 0, 0))
        warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        assert len(warnings) == 2 and "silent" in warnings[0] and "unplugged" in warnings[1]
        assert stream.lost is None and stream.lost_episodes == 1
        assert any("device back" in r.getMessage() for r in caplog.records)
    finally:
        await stream.stop()


async def test_a_non_finite_sample_is_never_sent() -> None:
    stream = P1Stream("fob", "127.0.0.1", 0)
    await stream.start()
    try:
        with pytest.raises(ValueError):
            stream.send(PoseSample(1.0, float("nan"), 0, 0, 0, 0, 0))
        assert stream.sent == 0
    finally:
        await stream.stop()
