"""Stop time: SIGTERM to a headless daemon whose arm follows a simulated tracker.

Runs the issue 9 reproduction N times — ``rx90tui site-sim opto`` and ``rx90tui daemon
--record``, teleoperation engaged and the arm moving — sends SIGTERM, and reports, from the
recording and the process: the time from the signal to the last joint sample that moved
(the arm at rest), the largest joint travel after the hold, whether any
joint turned round (a new target applied), and the time from the signal to the process's exit.
Before the stop order (1259e7c) the same run gave: 250 samples after the signal, excursions of
14° and 33°, exit ~6.6 s after the signal.

    PYTHONPATH=. python bench/shutdown.py [--runs 5] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from rx90tui.core.events import JointsSampled
from rx90tui.record.format import read_session


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(checkout: Path, *args: str) -> subprocess.Popen:
    """``python -m rx90tui ARGS`` from ``checkout`` (this one, or a baseline's)."""
    return subprocess.Popen(
        [sys.executable, "-m", "rx90tui", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=checkout,
        env={**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(checkout)},
    )


def wait_for_line(proc: subprocess.Popen, text: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    assert proc.stderr is not None
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if text in line:
            return
        if not line and proc.poll() is not None:
            break
    raise RuntimeError(f"no {text!r} from {proc.args}")


def moving_speed(record: Path) -> float:
    if not record.exists():
        return 0.0
    joints = [
        e.payload for e in read_session(record).events if isinstance(e.payload, JointsSampled)
    ]
    if len(joints) < 2:
        return 0.0
    a, b = joints[-2], joints[-1]
    return float(
        np.max(np.abs(np.subtract(b.commanded_rad, a.commanded_rad))) / (b.tick_t_s - a.tick_t_s)
    )


def one_run(folder: Path, checkout: Path) -> dict[str, float]:
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = folder / "cell.toml"
    cfg.write_text(
        "[params]\nSiteM = 0\nRobotRX90 = 1\n"
        + "".join(f"[platforms.{n}]\nport = {p}\n" for n, p in ports.items())
    )
    record = folder / f"s-{ports['opto']}.jsonl"
    site = start(checkout, "site-sim", "opto", "--port", str(ports["opto"]))
    daemon = start(checkout, "daemon", "--config", str(cfg), "--record", str(record))
    try:
        wait_for_line(site, "simulated master site")
        wait_for_line(daemon, "teleoperation engaged")
        deadline = time.monotonic() + 20
        while moving_speed(record) < 0.05:  # mid-motion, as the recording shows it
            if time.monotonic() > deadline:
                raise RuntimeError("the arm never moved")
            time.sleep(0.02)
        sent, sent_wall = time.monotonic(), time.time()
        daemon.send_signal(signal.SIGTERM)
        daemon.wait(30)
        exit_s = time.monotonic() - sent
    finally:
        for proc in (daemon, site):
            if proc.poll() is None:
                proc.kill()
            proc.wait(10)
            assert proc.stderr is not None
            proc.stderr.close()
    # from the signal on, by wall time (the same for this checkout and a baseline's, which
    # has no shutdown hold); the recording's format is the same on both
    joints = [
        e
        for e in read_session(record).events
        if isinstance(e.payload, JointsSampled) and e.wall >= sent_wall
    ]
    q = np.array([e.payload.commanded_rad for e in joints])
    t = np.array([e.payload.tick_t_s for e in joints])
    walls = np.array([e.wall for e in joints])
    dq = np.diff(q, axis=0)
    moved = np.flatnonzero(np.abs(dq).max(axis=1) > 1e-12)
    rest_s = float(walls[moved[-1] + 1] - sent_wall) if moved.size else 0.0
    v = dq / np.diff(t)[:, None]
    turned = any(
        not (np.all(col[np.abs(col) > 1e-6] > 0) or np.all(col[np.abs(col) > 1e-6] < 0))
        for col in v.T
    )
    return {
        "rest_s": rest_s,
        "travel_deg": math.degrees(float(np.max(np.abs(q[-1] - q[0])))),
        "turned": float(turned),
        "exit_s": exit_s,
        "samples_after": float(len(joints)),
    }


def series(checkout: Path, runs: int, name: str) -> list[dict[str, float]]:
    print(f"== {name} ({checkout})", flush=True)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(runs):
            r = one_run(Path(tmp), checkout)
            results.append(r)
            print(
                f"run {i + 1}: at rest {r['rest_s'] * 1e3:.0f} ms after the signal, largest travel "
                f"{r['travel_deg']:.2f}°, turned round: {'yes' if r['turned'] else 'no'}, "
                f"{r['samples_after']:.0f} samples after, exit {r['exit_s']:.2f} s after the signal",
                flush=True,
            )
    summarize(results)
    return results


def summarize(results: list[dict[str, float]]) -> None:
    for key, label, scale, unit in (
        ("rest_s", "signal -> at rest", 1e3, "ms"),
        ("exit_s", "signal -> exit", 1.0, "s"),
        ("travel_deg", "largest joint travel", 1.0, "°"),
    ):
        values = [r[key] * scale for r in results]
        print(
            f"{label}: median {statistics.median(values):.2f} {unit}, max {max(values):.2f} {unit}"
        )
    print(
        f"runs where a joint turned round: {sum(int(r['turned']) for r in results)} of {len(results)}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="SIGTERM runs (default 5)")
    parser.add_argument(
        "--baseline",
        type=Path,
        metavar="DIR",
        help="also run a checkout of an earlier commit (e.g. a git worktree of 1259e7c), "
        "same machine, same run, and print the ratios",
    )
    args = parser.parse_args()
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    here = Path(__file__).resolve().parents[1]
    ours = series(here, args.runs, "this checkout")
    if args.baseline is not None:
        theirs = series(args.baseline.resolve(), args.runs, "baseline")
        for key, label in (("exit_s", "signal -> exit"), ("travel_deg", "largest joint travel")):
            ratio = statistics.median(r[key] for r in theirs) / statistics.median(
                r[key] for r in ours
            )
            print(f"baseline / this checkout, median {label}: {ratio:.1f}x")


if __name__ == "__main__":
    main()
