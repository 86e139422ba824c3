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
    BirdLimits,
    FobDriver,
    FobReading,
    PlausibilityCheck,
    RecordFramer,
    decode_record,
    decode_word,
    encode_record,
    resolution,
)
from rx90tui.drivers.plausible import RejectionReport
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


def test_a_record_with_a_lost_byte_or_noise_inside_is_dropped_and_so_is_the_next() -> None:
    a, b, c, d = (encode_record(FobReading(0.01 * i, 0, 0, 0, 0, 0)) for i in (1, 2, 3, 4))
    framer = RecordFramer()
    lost = a[:5] + a[6:]  # one byte lost
    noisy = b[:6] + bytes([0x11, 0x22]) + b[6:]  # two stray bytes inside a record
    # ``c`` is whole but follows noise: it only resynchronises; ``a`` sits between two whole
    # records and is kept; ``b`` waits for the next phasing byte
    got = framer.feed(lost + noisy + c + a + b)
    assert got == [a] and framer.pending
    assert framer.dropped_records == 3
    assert framer.feed(d[:1]) == [b]


def test_noise_that_looks_like_a_record_is_never_handed_out() -> None:
    """Issue 18 point 3: a phasing byte inside a noise burst followed by eleven non-phasing
    bytes was a "record", confirmed by the next real one (or by quiet)."""
    real = [encode_record(FobReading(0.1, 0.1, 0.01 * i, 0, 0, 0)) for i in range(4)]
    fake = bytes([0x80 | 0x05]) + bytes(11)  # 12 bytes, phasing right
    framer = RecordFramer()
    # noise, then the fake, then real records: the fake follows no whole record
    assert framer.feed(real[0] + b"\x13\x27" + fake + real[1]) == []
    # the fake cut into a record and followed by the record's tail (``real[1]``, between two
    # records, is handed out when the next phasing byte comes)
    assert framer.feed(real[2][:3] + fake + real[2][3:] + real[3]) == [real[1]]
    # ``real[3]`` followed noise: it resynchronises; ``real[0]`` is between two records
    assert framer.feed(real[0] + real[1]) == [real[0]]


def test_a_record_a_hand_cannot_have_made_is_implausible() -> None:
    check = PlausibilityCheck(BirdLimits(range_m=0.9144))
    assert check.check(FobReading(0.3, 0.0, 0.1, 0.0, 0.0, 0.0), 0.0) is None
    # beyond the range (the words say up to 1.58 m at a corner)
    assert "beyond its 0.91 m range" in check.check(FobReading(0.9, 0.9, 0.0, 0, 0, 0), 0.01)
    assert "beyond ±90°" in check.check(FobReading(0.3, 0.0, 0.1, 0, 2.6, 0), 0.01)
    # 50 mm in 10 ms is 5 m/s: too fast; 20 mm is 2 m/s
    assert "over 3 m/s" in check.check(FobReading(0.35, 0.0, 0.1, 0, 0, 0), 0.01)
    assert check.check(FobReading(0.32, 0.0, 0.1, 0, 0, 0), 0.01) is None
    # a turn of 0.3 rad in 10 ms is 30 rad/s; a record checked after the reference counts
    # at least 10 ms after it, even read at once
    assert "over 20 rad/s" in check.check(FobReading(0.32, 0.0, 0.1, 0.3, 0, 0), 0.02)
    assert check.check(FobReading(0.32, 0.0, 0.1, 0.1, 0, 0), 0.01) is None
    # the allowance grows with the time since the last accepted record
    assert check.check(FobReading(0.62, 0.0, 0.1, 0.1, 0, 0), 0.2) is None
    # at elevation 90°, azimuth and roll trade: a big change of both is no turn at all
    check = PlausibilityCheck(BirdLimits())
    assert check.check(FobReading(0.3, 0, 0, 0.5, math.pi / 2, 0.5), 0.0) is None
    assert check.check(FobReading(0.3, 0, 0, 1.5, math.pi / 2, 1.5), 0.007) is None
    with pytest.raises(ValueError, match="max_speed_m_s must be a positive number"):
        BirdLimits(max_speed_m_s=0)


def test_rejections_are_shown_at_the_1st_10th_100th_and_a_burst_as_a_noisy_line(caplog) -> None:
    report = RejectionReport(logging.getLogger("test.fob"), "record")
    with caplog.at_level(logging.INFO, logger="test.fob"):
        for n in range(120):
            report.reject("moved", t=n * 0.5)  # two a second: no burst
        shown = [r.getMessage() for r in caplog.records]
        assert [m.split("(")[1].split()[0] for m in shown] == ["1", "10", "100"]
        caplog.clear()
        for n in range(6):
            report.reject("moved", t=100 + n * 0.01)
        report.tick(100.5)  # still within the burst's second
        report.tick(101.5)
        messages = [r.getMessage() for r in caplog.records]
    assert report.rejected == 126
    assert [m for m in messages if m.startswith("noisy line")] == [
        "noisy line: 5 records rejected within 1 s (bad cable, ground loop, or another "
        "device on the line?)"
    ]
    assert messages[-1] == "line clean again: 6 records rejected in that burst"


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


async def test_the_noise_mode_streams_no_pose_that_was_not_sent(caplog) -> None:
    """Issue 18 point 3 ("done when"): 10,000 records from the emulator, one in ten with a
    20-byte noise burst before or inside it; every pose the driver streams is one the Bird
    sent, in order, within the protocol's resolution. (Before: 3 wrong poses in 200 bursts
    between records; 545 of 1,134 with noise inside every record.)"""
    emu = FobEmulator(rate_hz=1000.0, noise_every=10, seed=18).start()
    stream, driver, client = await start_driver(emu.path, rate_hz=1000.0)
    step_m, step_rad = resolution(36)
    try:
        with caplog.at_level(logging.INFO, logger="rx90tui.drivers.fob"):
            await wait_for(lambda: len(emu.sent) >= 10_000, timeout=120, what="10,000 records")
            emu.noise_every = 0
            n = len(emu.sent)
            # the last records sent before the noise stopped are streamed too
            await wait_for(lambda: len(emu.sent) >= n + 20, timeout=10)
            await wait_for(
                lambda: (
                    client.lines
                    and parse_pose_line(client.lines[-1]).site_time > emu.sent[n][0] - 1.0
                ),
                timeout=10,
            )
        sent = [r for _, r in emu.sent]
        k = 0
        for line in client.lines:
            s = parse_pose_line(line)
            while k < len(sent) and not (
                abs(s.x - sent[k].x_m) <= step_m
                and abs(s.y - sent[k].y_m) <= step_m
                and abs(s.z - sent[k].z_m) <= step_m
                and abs(s.psi - sent[k].azimuth_rad) <= step_rad
                and abs(s.theta - sent[k].elevation_rad) <= step_rad
                and abs(s.phi - sent[k].roll_rad) <= step_rad
            ):
                k += 1
            assert k < len(sent), f"a pose the Bird never sent: {line!r}"
        assert emu.bursts >= 800 and len(client.lines) >= 0.5 * n
        assert driver.report.rejected >= emu.bursts
        messages = [r.getMessage() for r in caplog.records]
        assert any(m.startswith("noisy line: ") for m in messages)
        assert any("(1 rejected so far" in m for m in messages)
        assert any("(1000 rejected so far" in m for m in messages)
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
        assert "No such file or directory (not there" in stream.lost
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
