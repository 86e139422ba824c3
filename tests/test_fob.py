"""The Flock of Birds driver: record decoding, resynchronisation, and the driver against the
emulated Bird over a real pseudo-terminal, its P1 stream read over TCP on 127.0.0.1."""

from __future__ import annotations

import asyncio
import logging
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rx90tui.drivers.fob import (
    PHASING_BIT,
    FobDriver,
    FobReading,
    RecordFramer,
    decode_record,
    decode_word,
    encode_record,
    resolution,
)
from rx90tui.drivers.stream import P1Stream
from rx90tui.protocols.p1_site import parse_pose_line
from rx90tui.sim.fob_sim import FobEmulator
from tests.conftest import wait_for

readings = st.builds(
    FobReading,
    *[st.floats(-0.9, 0.9) for _ in range(3)],
    *[st.floats(-3.1, 3.1) for _ in range(3)],
)


def test_a_word_is_msb_shifted_9_and_lsb_7_bits_shifted_2() -> None:
    assert decode_word(0x00, 0x00) == 0
    assert decode_word(0x7F, 0x3F) == 0x7FFC  # the largest positive word
    assert decode_word(0x00, 0x40) == -32768
    assert decode_word(0x80 | 0x01, 0x00) == 4  # the phasing bit is not data


@given(readings, st.sampled_from([36, 72, 144]))
def test_decoding_recovers_a_reading_within_the_protocols_resolution(reading, range_in) -> None:
    record = encode_record(reading, range_in)
    assert len(record) == 12 and record[0] & PHASING_BIT
    assert not any(b & PHASING_BIT for b in record[1:])
    got = decode_record(record, range_in)
    step_m, step_rad = resolution(range_in)
    for name in ("x_m", "y_m", "z_m"):
        assert abs(getattr(got, name) - getattr(reading, name)) <= step_m
    for name in ("azimuth_rad", "elevation_rad", "roll_rad"):
        assert abs(getattr(got, name) - getattr(reading, name)) <= step_rad


def test_the_birds_zyx_angles_are_p1s_psi_theta_phi() -> None:
    pose = FobReading(0.1, 0.2, 0.3, 0.4, 0.5, 0.6).pose(7.0)
    assert (pose.site_time, pose.x, pose.psi, pose.theta, pose.phi) == (7.0, 0.1, 0.4, 0.5, 0.6)


def test_a_record_with_a_lost_byte_or_noise_inside_is_dropped_and_the_next_kept() -> None:
    a, b, c = (encode_record(FobReading(0.01 * i, 0, 0, 0, 0, 0)) for i in (1, 2, 3))
    framer = RecordFramer()
    lost = a[:5] + a[6:]  # one byte lost
    noisy = b[:6] + bytes([0x11, 0x22]) + b[6:]  # two stray bytes inside a record
    got = framer.feed(lost + noisy + c + a)
    assert got == [c]  # ``a`` at the end waits for its confirmation
    assert framer.quiet() == a
    assert framer.dropped_records == 2


def test_noise_that_looks_like_a_record_is_not_confirmed_by_what_follows() -> None:
    real = encode_record(FobReading(0.1, 0.1, 0.1, 0, 0, 0))
    fake = bytes([0x80 | 0x05]) + bytes(11)  # 12 bytes, phasing right, then the real tail
    framer = RecordFramer()
    got = framer.feed(real[:3] + fake + real[3:])
    assert got == [] and framer.quiet() is None


def test_an_unknown_range_is_refused() -> None:
    with pytest.raises(ValueError, match="range"):
        FobDriver(P1Stream("fob", "127.0.0.1", 0), "/dev/null", range_in=48)


class Client:
    """A P1 client of the driver, keeping every line."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        self.lines: list[str] = []
        self.task = asyncio.ensure_future(self._read())

    async def _read(self) -> None:
        while line := await self.reader.readline():
            self.lines.append(line.decode("ascii"))

    def close(self) -> None:
        self.task.cancel()
        self.writer.close()


async def start_driver(device: str, **kw) -> tuple[P1Stream, FobDriver, Client]:
    stream = P1Stream("fob", "127.0.0.1", 0)
    await stream.start()
    driver = FobDriver(stream, device, backoff_initial_s=0.05, backoff_max_s=0.2, **kw)
    await driver.start()
    client = Client(*await asyncio.open_connection("127.0.0.1", stream.bound_port))
    return stream, driver, client


async def test_the_driver_sets_the_bird_up_and_streams_what_it_measures(tmp_path: Path) -> None:
    emu = FobEmulator(rate_hz=200.0, range_in=72).start()
    stream, driver, client = await start_driver(emu.path, range_in=72)
    try:
        await wait_for(lambda: len(client.lines) >= 40, timeout=10, what="40 P1 lines")
        # The commands as a Bird parses them: POINT, CHANGE VALUE group mode off, mode, stream.
        assert emu.commands[:4] == ["B", "P 35 0", "Y", "@"]
        assert emu.streaming and emu.group_mode == 0 and emu.unknown == 0
        step_m, step_rad = resolution(72)
        samples = [parse_pose_line(line) for line in client.lines[5:40]]
        sent = [r for _, r in emu.sent]
        for s in samples:  # each streamed pose is one the Bird sent, within the resolution
            assert any(
                abs(s.x - r.x_m) <= step_m
                and abs(s.z - r.z_m) <= step_m
                and abs(s.psi - r.azimuth_rad) <= step_rad
                and abs(s.phi - r.roll_rad) <= step_rad
                for r in sent
            )
        times = [s.site_time for s in samples]
        assert all(b > a for a, b in zip(times, times[1:], strict=False))
    finally:
        await driver.stop()
        client.close()
        await stream.stop()
    # stream mode left on exit (the emulator's thread parses the byte in its own time)
    await wait_for(lambda: emu.commands[-1] == "B", timeout=5, what="POINT sent on exit")
    emu.close()


async def test_lost_byte_noise_and_silence_never_give_a_wrong_pose_and_it_resumes(
    caplog,
) -> None:
    emu = FobEmulator(rate_hz=200.0).start()
    stream, driver, client = await start_driver(emu.path, silent_s=0.3)
    step_m, step_rad = resolution(36)

    def all_true_poses() -> None:
        sent = [r for _, r in emu.sent]
        for line in client.lines:
            s = parse_pose_line(line)
            assert any(
                abs(s.x - r.x_m) <= step_m
                and abs(s.y - r.y_m) <= step_m
                and abs(s.z - r.z_m) <= step_m
                and abs(s.theta - r.elevation_rad) <= step_rad
                for r in sent
            ), f"a pose the Bird never sent: {line!r}"

    try:
        with caplog.at_level(logging.INFO, logger="rx90tui.drivers.fob"):
            await wait_for(lambda: len(client.lines) >= 10, timeout=10)
            for seed in range(5):
                emu.drop_byte()
                emu.noise(30, seed=seed)
                n = len(client.lines)
                await wait_for(lambda n=n: len(client.lines) >= n + 5, timeout=10)
            assert driver.framer.dropped_records + driver.framer.skipped_bytes > 0
            emu.go_silent()
            await wait_for(lambda: stream.lost is not None, timeout=10, what="silence reported")
            assert "silent" in stream.lost
            emu.go_silent(False)
            n = len(client.lines)
            await wait_for(lambda: stream.lost is None and len(client.lines) > n + 5, timeout=10)
            all_true_poses()
        messages = [r.getMessage() for r in caplog.records]
        assert any("silent Bird" in m for m in messages)
        assert any("device back" in m for m in messages)
    finally:
        await driver.stop()
        client.close()
        await stream.stop()
        emu.close()


async def test_a_missing_then_unplugged_device_is_reported_and_reopened(tmp_path: Path) -> None:
    link = tmp_path / "ttyFOB"
    stream, driver, client = await start_driver(str(link))
    try:
        await wait_for(lambda: stream.lost is not None, timeout=10, what="missing reported")
        assert "no such device" in stream.lost
        emu = FobEmulator(rate_hz=200.0, link=link).start()
        await wait_for(lambda: len(client.lines) >= 5, timeout=10, what="lines once plugged")
        emu.close()  # unplugged
        await wait_for(lambda: stream.lost is not None, timeout=10, what="unplug reported")
        emu = FobEmulator(rate_hz=200.0, link=link).start()  # plugged back in
        n = len(client.lines)
        await wait_for(lambda: len(client.lines) >= n + 5, timeout=10, what="lines once back")
        assert driver.opened == 2 and stream.lost is None
        emu.close()
    finally:
        await driver.stop()
        client.close()
        await stream.stop()


def test_the_emulator_parses_parameter_bytes_split_across_writes() -> None:
    emu = FobEmulator()
    try:
        for chunk in (b"P", b"#", b"\x01L\x0c", b"\x00Y@B"):
            emu._handle(chunk)
        assert emu.commands == ["P 35 1", "L 12 0", "Y", "@", "B"]
        assert emu.group_mode == 1 and not emu.streaming
    finally:
        emu.close()


def test_angles_wrap_at_180_degrees() -> None:
    record = encode_record(FobReading(0, 0, 0, math.pi - 1e-4, 0, 0))
    assert abs(decode_record(record).azimuth_rad - (math.pi - 1e-4)) < resolution(36)[1]
