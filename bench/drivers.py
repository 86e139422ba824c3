"""The tracker drivers' added latency and sustained rate.

- FoB: the emulated Bird writes records on a pty at RATE Hz; the driver reads, confirms,
  decodes and streams them; a TCP client on 127.0.0.1 stamps each P1 line. Latency = line
  received − record written (the emulator's write time), p50/p99; rate = lines/s.
- spacenavd: the stand-in writes a motion event; latency = the first P1 line reflecting it −
  the write (the stream runs at its steady rate, so this includes up to one stream period);
  rate = lines/s of the steady stream.

Run: ``PYTHONPATH=. python bench/drivers.py`` (wall time; tests never measure it).
"""

from __future__ import annotations

import asyncio
import bisect
import statistics
import tempfile
import time
from pathlib import Path

from rx90tui.drivers.fob import FobDriver, resolution
from rx90tui.drivers.spacemouse import Motion, SpaceMouseDriver
from rx90tui.drivers.stream import P1Stream
from rx90tui.protocols.p1_site import parse_pose_line
from rx90tui.sim.fob_sim import FobEmulator
from rx90tui.sim.site_sim import HandMotion
from rx90tui.sim.spnav_sim import SpnavServer


def pct(values: list[float], q: float) -> float:
    return statistics.quantiles(values, n=100)[q - 1] if len(values) > 1 else values[0]


async def bench_fob(rate_hz: float, seconds: float) -> None:
    # A fast motion (about 2 m/s peak, within the driver's 3 m/s plausibility limit), so that
    # successive records differ by far more than the resolution and each line is matched to
    # its own record.
    motion = HandMotion(centre_m=(0.3, 0.0, 0.1), amplitude_m=0.2, period_s=0.8)
    emu = FobEmulator(rate_hz=rate_hz, motion=motion).start()
    stream = P1Stream("fob", "127.0.0.1", 0)
    await stream.start()
    driver = FobDriver(stream, emu.path)
    await driver.start()
    reader, writer = await asyncio.open_connection("127.0.0.1", stream.bound_port)
    step = resolution(36)[0]
    received: list[float] = []
    latencies: list[float] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        line = await reader.readline()
        t = time.monotonic()
        received.append(t)
        if len(received) > 10:  # skip the start-up
            # The record this line carries: the latest written before it arrived whose pose
            # it is (the line after a record may arrive once the next one is written).
            sample = parse_pose_line(line.decode())
            i = bisect.bisect_right(emu.sent, t, key=lambda e: e[0])
            for written, reading in reversed(emu.sent[max(0, i - 5) : i]):
                if abs(reading.y_m - sample.y) <= step:
                    latencies.append(t - written)
                    break
    writer.close()
    await driver.stop()
    await stream.stop()
    emu.close()
    span = received[-1] - received[10]
    print(
        f"FoB {rate_hz:g} Hz over a pty: byte in → P1 line out p50 {1e3 * pct(latencies, 50):.2f} ms,"
        f" p99 {1e3 * pct(latencies, 99):.2f} ms; sustained {(len(received) - 11) / span:.1f} lines/s;"
        f" records dropped {driver.framer.dropped_records}, rejected {driver.report.rejected}"
    )


async def bench_spnav(rate_hz: float, trials: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        sock = Path(tmp) / "spnav.sock"
        server = await SpnavServer(sock).start()
        stream = P1Stream("spacemouse", "127.0.0.1", 0)
        await stream.start()
        driver = SpaceMouseDriver(stream, spnav=str(sock), rate_hz=rate_hz)
        await driver.start()
        reader, writer = await asyncio.open_connection("127.0.0.1", stream.bound_port)
        while driver.stale is not None:
            await reader.readline()
        latencies: list[float] = []
        t_start, sent_start = time.monotonic(), stream.sent
        for i in range(trials):
            sign = 1 if i % 2 == 0 else -1
            before = parse_pose_line((await reader.readline()).decode()).x
            t0 = time.monotonic()
            server.send(Motion((sign * 350, 0, 0, 0, 0, 0)))
            while True:
                x = parse_pose_line((await reader.readline()).decode()).x
                if (x - before) * sign > 0:
                    latencies.append(time.monotonic() - t0)
                    break
            server.send(Motion((0, 0, 0, 0, 0, 0)))
            for _ in range(3):
                await reader.readline()
        span = time.monotonic() - t_start
        writer.close()
        await driver.stop()
        await stream.stop()
        await server.close()
    print(
        f"spacemouse {rate_hz:g} Hz over spacenavd's socket: event in → P1 line moved"
        f" p50 {1e3 * pct(latencies, 50):.2f} ms, p99 {1e3 * pct(latencies, 99):.2f} ms"
        f" (includes up to one period, {1e3 / rate_hz:.0f} ms); sustained {(stream.sent - sent_start) / span:.1f} lines/s"
    )


async def main() -> None:
    await bench_fob(100.0, 10.0)
    await bench_fob(500.0, 5.0)
    await bench_spnav(100.0, 300)
    await bench_spnav(500.0, 300)


if __name__ == "__main__":
    asyncio.run(main())
