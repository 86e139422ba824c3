"""Benchmark: the Optotrak driver (issue 11).

Run from the repository root:  PYTHONPATH=. python bench/optotrak.py [--frames 3000]

Reported:

- the rigid-body fit's time per frame against the number of markers visible (the sphere
  layout, 20 markers, 3 … 20 visible), p50/p99 in µs (``fit_body``: mask, collinearity check,
  Kabsch SVD, residual);
- the driver's added latency, marker line in → P1 line out: a marker line handed to the
  driver (parsed, fitted, formatted, sent) until a client on 127.0.0.1 has read its P1 line,
  at 100 Hz, p50/p99/max in µs (in one process, the client included);
- the sustained rate of ``rx90tui optotrak --replay FILE --rate 0`` (the real program, as
  fast as it goes) read by one client over loopback, in frames per second; then the same
  with ``--save-markers`` (every frame also written to a file), and the ratio of the two.
"""

from __future__ import annotations

import argparse
import asyncio
import subprocess
import sys
import tempfile
import time
from collections.abc import AsyncIterator
from pathlib import Path

import numpy as np

from rx90tui.drivers.optotrak import (
    MarkerFrame,
    MarkerLineError,
    OptotrakDriver,
    fit_body,
    load_layout_file,
    parse_marker_line,
)
from rx90tui.drivers.stream import P1Stream

SPHERE = Path(__file__).resolve().parent.parent / "config" / "optotrak_sphere.toml"


def percentiles(values_s: list[float]) -> str:
    us = np.array(values_s) * 1e6
    return f"p50 {np.percentile(us, 50):7.1f}  p99 {np.percentile(us, 99):7.1f}  max {us.max():8.1f} µs"


def bench_fit(frames: int) -> None:
    layout = load_layout_file(SPHERE)
    model = np.asarray(layout.markers_mm)
    rng = np.random.default_rng(1)
    print(f"fit time per frame ({layout.count}-marker sphere):")
    for visible in (3, 4, 6, 10, 15, 20):
        times = []
        for _ in range(frames):
            markers = model + rng.normal(0, 0.1, model.shape) + [0, 0, -1500]
            hidden = rng.permutation(layout.count)[: layout.count - visible]
            markers[hidden] = -3.697e28
            t0 = time.perf_counter()
            fit_body(layout, markers)
            times.append(time.perf_counter() - t0)
        print(f"  {visible:2d} visible: {percentiles(times)}")


class QueueSource:
    """Marker lines handed over by the benchmark, parsed as the replay parses them."""

    def __init__(self, n_markers: int) -> None:
        self.queue: asyncio.Queue[str | None] = asyncio.Queue()
        self.n = n_markers

    async def frames(self) -> AsyncIterator[MarkerFrame | MarkerLineError]:
        while (line := await self.queue.get()) is not None:
            yield parse_marker_line(line, self.n)


async def bench_latency(frames: int) -> None:
    layout = load_layout_file(SPHERE)
    model = np.asarray(layout.markers_mm)
    source = QueueSource(layout.count)
    stream = P1Stream("optotrak", "127.0.0.1", 0)
    await stream.start()
    driver = OptotrakDriver(layout, source, stream)
    task = asyncio.ensure_future(driver.run())
    reader, writer = await asyncio.open_connection("127.0.0.1", stream.bound_port)
    await stream.server.first_client.wait()
    rng = np.random.default_rng(2)
    latencies = []
    for i in range(frames):
        markers = model + rng.normal(0, 0.1, model.shape) + [i * 0.01, 0, -1500]
        line = " ".join([f"{i / 100:.2f}"] + [f"{v:.4f}" for v in markers.ravel()])
        t0 = time.perf_counter()
        source.queue.put_nowait(line)
        await reader.readline()
        latencies.append(time.perf_counter() - t0)
        await asyncio.sleep(0.01)
    source.queue.put_nowait(None)
    await task
    writer.close()
    await stream.stop()
    print(f"added latency, marker line in -> P1 line read by a client: {percentiles(latencies)}")


def bench_rate(frames: int, save_markers: bool = False) -> float:
    layout = load_layout_file(SPHERE)
    model = np.asarray(layout.markers_mm)
    rng = np.random.default_rng(3)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "markers.txt"
        with open(path, "w") as f:
            for i in range(frames):
                markers = model + rng.normal(0, 0.1, model.shape) + [0, 0, -1500]
                f.write(" ".join([f"{i / 100:.2f}"] + [f"{v:.4f}" for v in markers.ravel()]))
                f.write("\n")
        import socket

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        saving = ["--save-markers", str(Path(tmp) / "saved.markers")] if save_markers else []
        proc = subprocess.Popen(
            [sys.executable, "-m", "rx90tui", "optotrak", "--replay", str(path), "--rate", "0",
             "--layout", str(SPHERE), "--port", str(port), *saving],
            stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        assert proc.stderr is not None
        for line in proc.stderr:
            if "first client" in line:
                break
        with socket.create_connection(("127.0.0.1", port)) as client:
            stream = client.makefile("rb")
            stream.readline()
            t0 = time.perf_counter()
            got = 1
            for _ in stream:
                got += 1
            elapsed = time.perf_counter() - t0
        proc.wait(30)
    print(
        f"sustained rate, rx90tui optotrak --replay --rate 0 ({layout.count} markers)"
        f"{' --save-markers' if save_markers else ''}: "
        f"{got} of {frames} frames in {elapsed:.2f} s = {got / elapsed:,.0f} frames/s"
    )
    return got / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=3000)
    args = parser.parse_args()
    bench_fit(args.frames)
    asyncio.run(bench_latency(args.frames))
    plain = bench_rate(max(args.frames * 10, 10000))
    saving = bench_rate(max(args.frames * 10, 10000), save_markers=True)
    print(f"--save-markers / plain: {saving / plain:.2f} of the rate")


if __name__ == "__main__":
    main()
