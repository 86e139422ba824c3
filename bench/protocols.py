"""Benchmark of the legacy wire protocols: lines per second through each codec.

Run from the repository root::

    python bench/protocols.py [--codecs-only] [-n LINES] [--round-trips N]

``bench_codecs`` is the codec part; ``bench_snapshot`` the control socket's encoding of a
console snapshot (``protocols/control.py`` ``encode``, once per snapshot for every console) beside
the same walk asking ``dataclasses.fields`` of every value, as it did; ``bench_round_trips`` measures the running daemon's IHM
``1000`` round trip on loopback (p50/p99) beside a bare asyncio echo server in the same run —
the ratio is the figure to report.
Wall time is measured here (and only in benchmarks: SPEC §7).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

try:
    import rx90tui  # noqa: F401
except ImportError:  # run as a script from a checkout that is not installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rx90tui.protocols.lines import decode_line
from rx90tui.protocols.p1_site import format_pose_line, parse_pose_line
from rx90tui.protocols.p2_telemetry import TelemetryFormat, format_telemetry, parse_telemetry
from rx90tui.protocols.p3_ihm import format_states_reply, parse_ihm_line

POSE_LINE = "12.504 0.4123 -0.0871 0.3302 0.0132 -0.0241 3.0917 \n"
IHM_LINES = {
    "parse_ihm_line 10 (11 values)": "10 0 1 3 1 0 0 0 0 0 1.0 0.0\n",
    "parse_ihm_line 10 (19 values)": "10 0 1 3 1 0 0 0 0 0 1.0 0.0 1 1 0 0 0 0 0 0\n",
    "parse_ihm_line 100": "100 0 5001 tabasco\n",
    "parse_ihm_line 1000": "1000 \n",
    "parse_ihm_line 10000": "10000 0 0.0 -1.5708 1.5708 0.0 0.5 0.0 2.0\n",
}
Q_RAD = (0.1, -1.0471975511965976, 2.356194490192345, 0.0, 1.0471975511965976, -0.2)


def _rate(call: Callable[[], object], n: int, repeats: int = 3) -> float:
    """Calls per second of ``call``: the best of ``repeats`` runs of ``n`` calls."""
    best = math.inf
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(n):
            call()
        best = min(best, time.perf_counter() - start)
    return n / best


def bench_codecs(n: int = 100_000) -> dict[str, float]:
    """Lines per second through each codec, ``n`` lines per measurement (best of three)."""
    fmt = TelemetryFormat()
    sample = parse_pose_line(POSE_LINE)
    telemetry_line = format_telemetry(fmt, 12.34, Q_RAD)
    raw_pose = POSE_LINE.encode()
    states = (1, 1, 0, 0, 1, 0, 0, 1)
    rates = {
        "decode_line (P1 line)": _rate(lambda: decode_line(raw_pose), n),
        "parse_pose_line": _rate(lambda: parse_pose_line(POSE_LINE), n),
        "format_pose_line": _rate(lambda: format_pose_line(sample), n),
        "format_telemetry": _rate(lambda: format_telemetry(fmt, 12.34, Q_RAD), n),
        "parse_telemetry": _rate(lambda: parse_telemetry(fmt, telemetry_line), n),
        "format_states_reply": _rate(lambda: format_states_reply(states), n),
    }
    for name, line in IHM_LINES.items():
        rates[name] = _rate(lambda line=line: parse_ihm_line(line), n)
    return rates


def bench_snapshot(n: int = 500) -> tuple[int, float, float]:
    """A running demo daemon's console snapshot: its size (bytes) and µs per ``encode``, and
    µs per encode with the former walk (``dataclasses.fields`` of every value), best of three."""
    import dataclasses
    import json
    import socket
    import tempfile

    from rx90tui.config import parse_config
    from rx90tui.console.bridge import DaemonBridge
    from rx90tui.protocols.control import TAG, encode

    def former(value):  # the walk before the field names were kept per class
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            out = {TAG: type(value).__name__}
            for f in dataclasses.fields(value):
                out[f.name] = former(getattr(value, f.name))
            return out
        if isinstance(value, dict):
            return {str(k): former(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [former(v) for v in value]
        if isinstance(value, float) and not math.isfinite(value):
            return None
        return value

    def free_port() -> int:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    sock = f"{tempfile.mkdtemp(prefix='rx90-bench-')}/control.sock"
    names = ("opto", "fob", "souris", "ihm", "dreams")
    config = parse_config(
        {
            "platforms": {k: {"port": free_port()} for k in names},
            "igrip": {"port": free_port()},
            "control": {"socket": sock},
        }
    )
    bridge = DaemonBridge(config, demo=True)
    bridge.start()
    try:
        time.sleep(2.0)  # the demo engaged: a snapshot of a moving cell
        snap = bridge.session.control.feed.snapshot()
        message = {"t": "snapshot", "snapshot": snap}
        size = len(encode(message))
        now = 1e6 / _rate(lambda: encode(message), n)
        before = 1e6 / _rate(
            lambda: json.dumps(former(message), separators=(",", ":"), allow_nan=False), n
        )
    finally:
        bridge.stop("benchmark over")
    return size, now, before


async def _round_trips(port: int, line: bytes, n: int) -> list[float]:
    import asyncio

    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        writer.write(line)
        await reader.readline()
        times.append(time.perf_counter() - t0)
    writer.close()
    return times


def _percentile(values: list[float], p: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, math.ceil(p / 100 * len(ordered)) - 1)]


def bench_round_trips(n: int = 5000) -> dict[str, tuple[float, float]]:
    """p50/p99 (s) of a ``1000`` round trip to the real daemon and of a bare echo server."""
    import asyncio

    from rx90tui.config import parse_config
    from rx90tui.daemon import Daemon

    async def run() -> dict[str, tuple[float, float]]:
        async def echo(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            while line := await reader.readline():
                writer.write(line)

        echo_server = await asyncio.start_server(echo, "127.0.0.1", 0)
        daemon = Daemon(parse_config({"platforms": {"ihm": {"port": 0}, "dreams": {"port": 0}}}))
        await daemon.start()
        try:
            out = {}
            for name, port, line in (
                ("bare asyncio echo", echo_server.sockets[0].getsockname()[1], b"1000\n"),
                ("daemon IHM 1000", daemon.ihm_listener.port, b"1000\n"),
            ):
                await _round_trips(port, line, 200)  # warm-up
                times = await _round_trips(port, line, n)
                out[name] = (_percentile(times, 50), _percentile(times, 99))
            return out
        finally:
            await daemon.stop()
            echo_server.close()

    return asyncio.run(run())


def _print_rates(title: str, rates: dict[str, float]) -> None:
    print(title)
    width = max(map(len, rates))
    for name, rate in rates.items():
        print(f"  {name:<{width}}  {rate:>12,.0f} lines/s  ({1e6 / rate:6.2f} us/line)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--codecs-only", action="store_true", help="measure the codecs only, no sockets"
    )
    parser.add_argument("-n", type=int, default=100_000, help="lines per measurement")
    parser.add_argument("--round-trips", type=int, default=5000, help="1000 round trips per server")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error("-n must be at least 1")
    _print_rates(
        f"codecs ({sys.implementation.name} {sys.version.split()[0]})", bench_codecs(args.n)
    )
    if not args.codecs_only:
        rtt = bench_round_trips(args.round_trips)
        print(f"round trips on 127.0.0.1 ({args.round_trips} each)")
        for name, (p50, p99) in rtt.items():
            print(f"  {name:<20} p50 {p50 * 1e6:8.1f} us   p99 {p99 * 1e6:8.1f} us")
        (b50, b99), (d50, d99) = rtt["bare asyncio echo"], rtt["daemon IHM 1000"]
        print(f"  ratio daemon/echo    p50 {d50 / b50:8.2f}x     p99 {d99 / b99:8.2f}x")
        size, now, before = bench_snapshot()
        print(
            f"console snapshot ({size} bytes): encode {now:.0f} us, the former walk {before:.0f} us "
            f"({before / now:.2f}x)"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
