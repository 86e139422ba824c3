"""The 3D mouse driver: spacenavd events and evdev records decoded, the deflection integrated
into a bounded pose, and the driver against a spacenavd stand-in (a real UNIX socket) and an
evdev FIFO, its P1 stream read over TCP on 127.0.0.1."""

from __future__ import annotations

import asyncio
import logging
import os
import threading
from pathlib import Path

import pytest

from rx90tui.drivers.spacemouse import (
    BTN_0,
    EV_ABS,
    EV_KEY,
    EV_REL,
    EV_SYN,
    Button,
    EvdevDecoder,
    Motion,
    PuckIntegrator,
    PuckSettings,
    SpaceMouseDriver,
    decode_spnav_event,
    encode_input_event,
    encode_spnav_event,
    parse_axis_map,
    settings_from,
)
from rx90tui.drivers.stream import P1Stream
from rx90tui.protocols.p1_site import parse_pose_line
from rx90tui.sim.spnav_sim import SpnavServer
from tests.conftest import wait_for
from tests.test_fob import Client


def test_spacenavd_events_are_eight_native_ints() -> None:
    data = encode_spnav_event(Motion((1, -2, 3, -4, 5, -6)), period_ms=8)
    assert len(data) == 32
    assert decode_spnav_event(data) == Motion((1, -2, 3, -4, 5, -6))
    assert decode_spnav_event(encode_spnav_event(Button(3, True))) == Button(3, True)
    assert decode_spnav_event(encode_spnav_event(Button(3, False))) == Button(3, False)
    with pytest.raises(ValueError, match="type 9"):
        decode_spnav_event(bytes([9]) + bytes(31))


def test_evdev_reports_end_at_syn_and_keep_unreported_axes() -> None:
    dec = EvdevDecoder()
    data = b"".join(
        [
            encode_input_event(EV_REL, 0, 100),
            encode_input_event(EV_ABS, 5, -50),
            encode_input_event(EV_SYN, 0, 0),
            encode_input_event(EV_KEY, BTN_0 + 1, 1),
            encode_input_event(EV_REL, 2, 7),
            encode_input_event(EV_SYN, 0, 0),
        ]
    )
    got = dec.feed(data[:30]) + dec.feed(data[30:])  # split mid-record
    assert got == [Motion((100, 0, 0, 0, 0, -50)), Button(1, True), Motion((100, 0, 7, 0, 0, -50))]


def test_deflection_integrates_into_a_pose_bounded_by_the_box() -> None:
    puck = PuckIntegrator(PuckSettings(translation_m_s=0.1, box_m=0.05, dead_zone=10))
    puck.motion(Motion((350, 0, 5, 0, 0, 0)))  # z within the dead zone
    assert puck.step(0.1)[:3] == pytest.approx((0.01, 0, 0))
    for _ in range(100):
        pose = puck.step(0.1)
    assert pose[0] == pytest.approx(0.05) and pose[2] == 0.0
    puck.motion(Motion((-175, 0, 0, 0, 0, 0)))  # half deflection back
    assert puck.step(0.1)[0] == pytest.approx(0.045)


def test_buttons_recentre_and_switch_between_translation_and_rotation() -> None:
    puck = PuckIntegrator(PuckSettings())
    puck.motion(Motion((350, 0, 0, 0, 0, 350)))
    puck.step(0.1)
    assert puck.button(Button(1, True)) == "mode: translation"
    x, *_, psi = puck.step(0.1)
    assert x == pytest.approx(0.02) and psi == pytest.approx(0.05)  # rotation held
    assert puck.button(Button(1, True)) == "mode: rotation"
    x, *_, psi = puck.step(0.1)
    assert x == pytest.approx(0.02) and psi == pytest.approx(0.10)
    assert puck.button(Button(0, False)) is None  # a release does nothing
    assert puck.button(Button(0, True)) == "re-centred"
    assert puck.pose == [0.0] * 6


def test_the_axis_map_swaps_and_flips() -> None:
    puck = PuckIntegrator(PuckSettings(axis_map=parse_axis_map("-y,x,z,rx,ry,rz")))
    puck.motion(Motion((350, 175, 0, 0, 0, 0)))
    x, y, *_ = puck.step(0.1)
    assert (x, y) == pytest.approx((-0.005, 0.01))
    with pytest.raises(ValueError, match="unknown puck axis"):
        parse_axis_map("x,y,w,rx,ry,rz")
    with pytest.raises(ValueError, match="box"):
        settings_from(0.1, 0.5, 10, "x,y,z,rx,ry,rz", 0.0, 0.5, 350, 0, 1)


async def start(tmp_path: Path, **kw) -> tuple[P1Stream, SpaceMouseDriver, Client]:
    stream = P1Stream("spacemouse", "127.0.0.1", 0)
    await stream.start()
    driver = SpaceMouseDriver(stream, backoff_initial_s=0.05, backoff_max_s=0.2, **kw)
    await driver.start()
    client = Client(*await asyncio.open_connection("127.0.0.1", stream.bound_port))
    return stream, driver, client


async def holds_still(client: Client) -> None:
    """The stream goes on at its rate with x still: from the first line that repeats the one
    before (a line integrated just before the release can still be on its way), twenty more
    at that x."""

    def xs(start: int) -> list[float]:
        return [parse_pose_line(line).x for line in client.lines[start:]]

    def repeats(after: int) -> bool:
        tail = xs(max(after, len(client.lines) - 2))
        return len(tail) == 2 and tail[0] == tail[1]

    n = len(client.lines)
    await wait_for(lambda: repeats(n), timeout=10, what="x still")
    n = len(client.lines)
    await wait_for(lambda: len(client.lines) >= n + 20, timeout=10, what="steady rate")
    assert len(set(xs(n - 1))) == 1


async def test_spacenavd_drives_a_steady_stream_that_holds_while_it_is_away(
    tmp_path: Path, caplog
) -> None:
    sock = tmp_path / "spnav.sock"
    with caplog.at_level(logging.INFO, logger="rx90tui.drivers.spacemouse"):
        stream, driver, client = await start(tmp_path, spnav=str(sock), rate_hz=200)
        try:
            # No spacenavd yet: reported, and the stream keeps its rate at the start pose.
            await wait_for(lambda: len(client.lines) >= 20, timeout=10)
            assert driver.stale is not None and "cannot connect" in driver.stale
            server = await SpnavServer(sock).start()
            # connected on both sides: the driver's connect returns before the stand-in has
            # accepted, and an event sent to no one is lost
            await wait_for(lambda: driver.stale is None and server.writers, timeout=10)
            server.send(Motion((350, 0, 0, 0, 0, 0)))
            await wait_for(
                lambda: client.lines and parse_pose_line(client.lines[-1]).x > 0.01, timeout=10
            )
            server.send(Motion((0, 0, 0, 0, 0, 0)))  # released: then nothing is sent
            await wait_for(lambda: driver.puck.deflection == [0] * 6, timeout=10)
            await holds_still(client)
            server.send(Motion((350, 0, 0, 0, 0, 0)))  # pushed, then spacenavd goes away
            await wait_for(lambda: driver.puck.deflection[0] == 350, timeout=10)
            await server.close()
            await wait_for(lambda: driver.stale is not None, timeout=10, what="gone reported")
            await holds_still(client)  # no drift on a stale value
            server = await SpnavServer(sock).start()
            await wait_for(lambda: driver.stale is None, timeout=10, what="re-opened")
            assert server.received == 0  # protocol v0: the client writes nothing
            await server.close()
        finally:
            await driver.stop()
            client.close()
            await stream.stop()
    messages = [r.getMessage() for r in caplog.records]
    assert any("stale" in m and "went away" in m for m in messages)


async def test_evdev_records_from_a_fifo_move_the_pose_and_its_end_is_reported(
    tmp_path: Path,
) -> None:
    fifo = tmp_path / "event7"
    os.mkfifo(fifo)
    stream, driver, client = await start(tmp_path, evdev=str(fifo), rate_hz=200)
    try:
        writer = await asyncio.to_thread(os.open, fifo, os.O_WRONLY)
        os.write(
            writer,
            encode_input_event(EV_REL, 1, -350)
            + encode_input_event(EV_SYN, 0, 0)
            + encode_input_event(EV_KEY, BTN_0 + 1, 1)  # translation only
            + encode_input_event(EV_SYN, 0, 0),
        )
        await wait_for(
            lambda: client.lines and parse_pose_line(client.lines[-1]).y < -0.01, timeout=10
        )
        assert driver.puck.mode == "translation" and driver.stale is None
        os.close(writer)  # the device ends
        await wait_for(lambda: driver.stale is not None, timeout=10, what="end reported")
        assert driver.puck.deflection == [0] * 6
    finally:
        await driver.stop()
        client.close()
        await stream.stop()
    # The reader thread ends with the driver (it used to stay blocked in open or read).
    assert driver.worker is not None and not driver.worker.alive
    assert not [t for t in threading.enumerate() if t.name.startswith("evdev")]


def test_one_source_exactly() -> None:
    with pytest.raises(ValueError, match="exactly one"):
        SpaceMouseDriver(P1Stream("spacemouse", "127.0.0.1", 0))


def test_a_deflection_no_puck_can_make_is_rejected_not_driven(caplog) -> None:
    """Issue 18 point 3 (the 3D mouse where it applies): a corrupted event beyond twice the
    full scale would drive the pose at full speed; it is rejected, counted and shown."""
    driver = SpaceMouseDriver(P1Stream("spacemouse", "127.0.0.1", 0), spnav="/nonexistent")
    driver._apply(Motion((100, 0, 0, 0, 0, 0)))
    with caplog.at_level(logging.WARNING, logger="rx90tui.drivers.spacemouse"):
        driver._apply(Motion((0, 0, 0, 0, 30000, 0)))
    assert driver.puck.deflection == [100, 0, 0, 0, 0, 0]  # the last plausible one
    assert driver.bad_events == 1 and driver.report.rejected == 1
    assert "event rejected: axis ry at 30000, beyond 2× the full scale" in caplog.text
    driver._apply(Motion((0, 0, 700, 0, 0, 0)))  # at twice the full scale: still a puck's
    assert driver.puck.deflection[2] == 700


def test_the_stand_in_pushes_both_ways_and_the_pose_comes_back_inside_the_box() -> None:
    """Issue 18 point 11: ``spnav-sim`` pushed only one way and the pose saturated at the box
    edge (the arm at its reach limit). Driven by the stand-in's events at its rate, the
    driver's pose stays well inside the box and is back at its start every 12 s."""
    from rx90tui.drivers.spacemouse import PuckIntegrator, PuckSettings
    from rx90tui.sim.spnav_sim import EVENT_RATE_HZ, stand_in_axes

    settings = PuckSettings()
    puck = PuckIntegrator(settings)
    dt = 1 / EVENT_RATE_HZ
    reach = [0.0] * 6
    for n in range(1, round(36 / dt) + 1):  # three rounds both ways
        axes = stand_in_axes(n * dt)
        if axes is not None:
            puck.motion(Motion(axes))
        pose = puck.step(dt)
        reach = [max(r, abs(v)) for r, v in zip(reach, pose, strict=True)]
        if n % round(12 / dt) == 0:
            assert max(abs(v) for v in pose) < 1e-3, (n * dt, pose)
    assert 0.02 < max(reach[:3]) < 0.5 * settings.box_m and reach[2] == 0.0
    assert 0.05 < reach[5] < 0.5 * settings.max_angle_rad
