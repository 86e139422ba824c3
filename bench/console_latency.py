"""Does the console hurt the daemon's timing? Control-cycle lateness and sample → target latency,
headless and with each shape of console, in the same run.

One daemon (``--demo``: the simulated Optotrak streams at 100 Hz, teleoperation engaged) runs on
the bridge's thread throughout. Phases, each ``--seconds`` long:

1. ``headless``: no UI;
2. ``console, own process``: the console as ``rx90tui`` runs it — a process of its own at
   ``attach``'s nice 10, on one end of a socket pair the daemon's control server adopts
   (headless driver, 120×40), an operator script switching panels every second, mostly on
   the Telemetry panel (the most expensive redraw: six rows with strip charts, forward
   kinematics, at 10 Hz);
3. ``console, same process``: the same console in the daemon's process (``--same-process``,
   the main thread here), with the console's 0.5 ms GIL switch interval;
4. ``console, GIL switch interval 5 ms``: phase 3 with CPython's default interval — why the
   console shortens it;
5. ``console without the arm picture``: phase 3 without the overview and the Arm panel — what
   drawing the arm costs (issue 13);
6. ``two attached consoles``: two ``rx90tui attach`` consoles (each its own process, the same
   script) over the control socket, at the daemon's priority, then at ``attach``'s nice 10.

With ``--terminal`` phase 3 draws on the real terminal instead (run it inside tmux or an SSH
session: the cost of writing to the terminal is then included).

The machine's load average is printed with the figures: other processes competing for the CPUs
make every phase late (the headless phase shows that floor), so compare phases within one run,
and runs only at a similar load.

Figures: the motion controller's wake-up lateness (``MotionController.lateness_s``, 4 ms
period) and teleoperation's sample-arrival → target latency (``Teleoperation.latency_s``),
p50 / p99 / max in milliseconds. Goal (issue 21): with the console hosting the daemon (phase
2, the shipped shape), lateness p99 ≤ 1.3× headless in the same run; attached consoles ≤ 1.1×.

``--quick``: headless, own process and same process, ``--rounds`` times each (2), interleaved,
with each round's ratios and their medians; with ``--switch-ms 0.2 0.1`` also the console in
the same process at those GIL switch intervals. ``--rt-priority N``: the control thread under
SCHED_FIFO at N (``[arm] control_rt_priority``; needs root or CAP_SYS_NICE).

    PYTHONPATH=. python bench/console_latency.py [--seconds 20] [--terminal] [--quick]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

from rx90tui.commands.attach import ATTACH_NICE
from rx90tui.config import parse_config
from rx90tui.console.app import create_app
from rx90tui.console.bridge import SWITCH_INTERVAL_S, DaemonBridge

#: The operator script changes panel this often (s); each change is a full layout.
SWITCH_EVERY_S = 1.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def percentile(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


@dataclass
class Figures:
    phase: str
    cycles: int
    late_p50_ms: float
    late_p99_ms: float
    late_max_ms: float
    samples: int
    lat_p50_ms: float
    lat_p99_ms: float
    lat_max_ms: float
    cpu_percent: float

    def row(self) -> str:
        return (
            f"{self.phase:<38} {self.cycles:>6} {self.late_p50_ms:>6.3f} {self.late_p99_ms:>6.3f} "
            f"{self.late_max_ms:>7.3f}   {self.samples:>6} {self.lat_p50_ms:>6.3f} {self.lat_p99_ms:>6.3f} "
            f"{self.lat_max_ms:>7.3f}   {self.cpu_percent:>5.1f}"
        )


HEADER = (
    f"{'phase':<38} {'cycles':>6} {'p50':>6} {'p99':>6} {'max':>7}   {'samples':>6} {'p50':>6} "
    f"{'p99':>6} {'max':>7}   {'CPU%':>5}\n"
    f"{'':<38} {'control-cycle lateness, ms':^28}   {'sample → target latency, ms':^30}"
)


class Window:
    """Collects the daemon's own timing records over one phase."""

    def __init__(self, bridge: DaemonBridge, phase: str) -> None:
        self.bridge, self.phase = bridge, phase

    def __enter__(self) -> Window:
        d = self.bridge.daemon
        # Clearing the deques from this thread races one append at most: harmless here.
        d.motion.lateness_s.clear()
        d.teleop.latency_s.clear()
        self.t0, self.cpu0 = time.monotonic(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        d = self.bridge.daemon
        late = [x * 1000 for x in list(d.motion.lateness_s)]
        lat = [x * 1000 for x in list(d.teleop.latency_s)]
        wall, cpu = time.monotonic() - self.t0, time.process_time() - self.cpu0
        self.figures = Figures(
            self.phase,
            len(late),
            percentile(late, 0.5),
            percentile(late, 0.99),
            max(late, default=math.nan),
            len(lat),
            percentile(lat, 0.5),
            percentile(lat, 0.99),
            max(lat, default=math.nan),
            100 * cpu / wall,
        )


async def operator_script(app, seconds: float, arm: bool = True) -> None:
    """Switch panels like an operator would, mostly watching the Telemetry panel (and the Arm
    panel, unless ``arm`` is False)."""
    order = [
        "telemetry",
        "status",
        "telemetry",
        "log",
        "arm",
        "parameters",
        "telemetry",
        "move",
    ]
    if not arm:
        order[4] = "telemetry"
    end = time.monotonic() + seconds
    i = 0
    while time.monotonic() < end:
        app.action_show_panel(order[i % len(order)])
        i += 1
        await asyncio.sleep(SWITCH_EVERY_S)


async def console_phase_headless(
    bridge: DaemonBridge, seconds: float, phase: str, arm: bool = True
) -> Figures:
    """The console at 120x40; ``arm`` False: without the arm picture (no overview, no Arm
    panel), to measure what drawing the arm costs the daemon."""
    app = create_app(bridge, handle_signals=False)
    if not arm:
        app.overview_enabled = False
    async with app.run_test(size=(120, 40)):
        await asyncio.sleep(1.0)  # let it settle: first layout, first snapshot
        with Window(bridge, phase) as w:
            await operator_script(app, seconds, arm)
    return w.figures


def console_phase_terminal(bridge: DaemonBridge, seconds: float, phase: str) -> Figures:
    app = create_app(bridge, handle_signals=False)
    result: list[Figures] = []

    async def script() -> None:
        await asyncio.sleep(1.0)
        with Window(bridge, phase) as w:
            await operator_script(app, seconds)
        result.append(w.figures)
        app.exit(0)

    def on_ready() -> None:
        app.run_worker(script(), exclusive=True)

    app.call_later(on_ready)
    app.run()
    return result[0]


async def idle(bridge: DaemonBridge, seconds: float, phase: str) -> Figures:
    with Window(bridge, phase) as w:
        await asyncio.sleep(seconds)
    return w.figures


async def remote_console(socket_path: str, seconds: float, fd: int | None = None) -> None:
    """One console over the control socket, or (``fd``) the console process of ``rx90tui``
    on its socket pair, running the operator script (each in its own process:
    :func:`attached_phase`, :func:`console_process_phase`)."""
    from rx90tui.console.remote import RemoteBridge

    bridge = RemoteBridge(parse_config({}), socket_path, name="bench", fd=fd)
    await asyncio.to_thread(bridge.start)
    try:
        app = create_app(bridge, handle_signals=False)
        async with app.run_test(size=(120, 40)):
            await operator_script(app, seconds)
    finally:
        bridge.stop("benchmark over")


def _lower(nice: int):
    """The console process's priority: ``nice`` lower, or (``RX90_BENCH_IDLE=1``) SCHED_IDLE."""
    if os.environ.get("RX90_BENCH_IDLE") == "1":
        return lambda: os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    return (lambda: os.nice(nice)) if nice else None


def console_process_phase(
    bridge: DaemonBridge, seconds: float, phase: str, nice: int = ATTACH_NICE
) -> Figures:
    """The console as ``rx90tui`` runs it: a process of its own, ``nice`` lower, on one end of
    a socket pair that the daemon's control server adopts (``run_console``)."""
    control = bridge.session.control
    before = len(control.consoles)
    ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
    bridge.submit(control.adopt, ours).result(5)
    child = subprocess.Popen(
        [sys.executable, __file__, "--hosted", str(theirs.fileno()), f"{seconds + 3:g}"],
        pass_fds=(theirs.fileno(),),
        preexec_fn=_lower(nice),
    )
    theirs.close()
    try:
        deadline = time.monotonic() + 30
        while len(control.consoles) <= before and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # its first layout
        with Window(bridge, phase) as w:
            time.sleep(seconds)
    finally:
        child.wait(30)
    return w.figures


def attached_phase(bridge: DaemonBridge, seconds: float, phase: str, nice: int = 0) -> Figures:
    """Two attached consoles in their own processes, redrawing, while the window is open;
    ``nice``: how much lower their CPU priority is than the daemon's (as ``rx90tui attach
    --nice``)."""
    path = str(bridge.config.control.socket_path())
    consoles = [
        subprocess.Popen(
            [sys.executable, __file__, "--attached", path, f"{seconds + 3:g}"],
            preexec_fn=(lambda: os.nice(nice)) if nice else None,
        )
        for _ in range(2)
    ]
    try:
        deadline = time.monotonic() + 30
        control = bridge.session.control
        while len(control.consoles) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # their first layout
        with Window(bridge, phase) as w:
            time.sleep(seconds)
    finally:
        for console in consoles:
            console.wait(30)
    return w.figures


def main(argv: list[str] | None = None) -> int:
    if argv is None and len(sys.argv) == 4 and sys.argv[1] == "--attached":
        asyncio.run(remote_console(sys.argv[2], float(sys.argv[3])))
        return 0
    if argv is None and len(sys.argv) == 4 and sys.argv[1] == "--hosted":
        asyncio.run(remote_console("", float(sys.argv[3]), fd=int(sys.argv[2])))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--seconds", type=float, default=20.0, help="length of each phase (default 20)"
    )
    parser.add_argument("--terminal", action="store_true", help="draw the console on this terminal")
    parser.add_argument(
        "--quick",
        action="store_true",
        help="only the headless and the hosting-console phases (twice each, interleaved)",
    )
    parser.add_argument(
        "--switch-ms",
        type=float,
        nargs="*",
        default=[],
        help="with --quick: also a console phase at each of these GIL switch intervals (ms)",
    )
    parser.add_argument("--rounds", type=int, default=2, help="with --quick: pairs of phases")
    parser.add_argument(
        "--rt-priority", type=int, default=0, help="the control thread's SCHED_FIFO priority"
    )
    args = parser.parse_args(argv)

    config = parse_config(
        {
            "arm": {"control_rt_priority": args.rt_priority},
            "platforms": {
                name: {"port": free_port()} for name in ("opto", "fob", "souris", "ihm", "dreams")
            },
            "igrip": {"port": free_port()},
            "control": {"socket": f"{tempfile.mkdtemp(prefix='rx90-bench-')}/control.sock"},
        }
    )
    bridge = DaemonBridge(config, demo=True)
    bridge.start()
    results: list[Figures] = []
    try:
        deadline = time.monotonic() + 15
        while bridge.daemon.teleop.counters.applied < 50 and time.monotonic() < deadline:
            time.sleep(0.05)  # wait for teleoperation to engage on the simulated site
        if args.quick:
            results += quick_phases(bridge, args.seconds, args.switch_ms, args.rounds)
            return _print(config, args, results)
        results.append(asyncio.run(idle(bridge, args.seconds, "headless (daemon thread, no UI)")))
        results.append(
            console_process_phase(
                bridge, args.seconds, f"console, own process (nice {ATTACH_NICE})"
            )
        )
        if args.terminal:
            results.append(console_phase_terminal(bridge, args.seconds, "console on the terminal"))
        else:
            results.append(
                asyncio.run(
                    console_phase_headless(
                        bridge, args.seconds, "console, same process (--same-process)"
                    )
                )
            )
        sys.setswitchinterval(0.005)
        try:
            if args.terminal:
                results.append(
                    console_phase_terminal(
                        bridge, args.seconds, "console, GIL switch interval 5 ms"
                    )
                )
            else:
                results.append(
                    asyncio.run(
                        console_phase_headless(
                            bridge, args.seconds, "console, GIL switch interval 5 ms"
                        )
                    )
                )
        finally:
            sys.setswitchinterval(SWITCH_INTERVAL_S)
        if not args.terminal:
            results.append(
                asyncio.run(
                    console_phase_headless(
                        bridge, args.seconds, "console without the arm picture", arm=False
                    )
                )
            )
        results.append(
            attached_phase(bridge, args.seconds, "two attached consoles (own processes)")
        )
        results.append(
            attached_phase(
                bridge,
                args.seconds,
                f"two attached consoles at nice {ATTACH_NICE} (attach)",
                nice=ATTACH_NICE,
            )
        )
    finally:
        bridge.stop("benchmark over")
    return _print(config, args, results)


def quick_phases(
    bridge: DaemonBridge, seconds: float, switch_ms: list[float], rounds: int = 2
) -> list[Figures]:
    """Headless and hosting console, twice each and interleaved (a load that changes during
    the run shows as a difference between the two of a kind), then one console phase per
    extra switch interval."""
    out: list[Figures] = []
    for round_ in range(1, rounds + 1):
        out.append(asyncio.run(idle(bridge, seconds, f"headless ({round_})")))
        out.append(console_process_phase(bridge, seconds, f"console, own process ({round_})"))
        out.append(
            asyncio.run(
                console_phase_headless(bridge, seconds, f"console, same process ({round_})")
            )
        )
    for ms in switch_ms:
        previous = sys.getswitchinterval()
        sys.setswitchinterval(ms / 1000)
        try:
            out.append(
                asyncio.run(console_phase_headless(bridge, seconds, f"console, switch {ms:g} ms"))
            )
        finally:
            sys.setswitchinterval(previous)
    return out


def _print(config, args, results: list[Figures]) -> int:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(
        f"control period {config.arm.control_period_s * 1000:g} ms; console switch interval "
        f"{SWITCH_INTERVAL_S * 1000:g} ms; {args.seconds:g} s per phase; simulated site at "
        f"{config.demo.rate_hz:g} Hz; load average {load} on {os.cpu_count()} CPUs"
    )
    print(HEADER)
    for figures in results:
        print(figures.row())
    headless, console = results[0], results[1]
    ratio = console.late_p99_ms / headless.late_p99_ms
    verdict = "meets" if ratio <= 1.3 else "misses"
    print(
        f"\nwith the console ({console.phase}): lateness p99 {console.late_p99_ms:.3f} ms, "
        f"{ratio:.2f}× headless ({verdict} the 1.3× goal of issue 21); sample → target p99 "
        f"{console.lat_p99_ms:.3f} ms, {console.lat_p99_ms / headless.lat_p99_ms:.2f}× headless"
    )
    if args.quick:
        for kind in ("console, own process", "console, same process"):
            ratios = sorted(
                c.late_p99_ms / h.late_p99_ms
                for h, c in zip(
                    results[0::3], results[1::3] if "own" in kind else results[2::3], strict=False
                )
                if h.phase.startswith("headless") and c.phase.startswith(kind)
            )
            print(
                f"{kind}, per round: {', '.join(f'{r:.2f}' for r in ratios)}; median {_median(ratios):.2f}×"
            )
    return 0


def _median(values: list[float]) -> float:
    n = len(values)
    if not n:
        return math.nan
    return values[n // 2] if n % 2 else (values[n // 2 - 1] + values[n // 2]) / 2


if __name__ == "__main__":
    sys.exit(main())
