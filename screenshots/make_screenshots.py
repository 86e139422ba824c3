"""Screenshots of the real console for the README: every panel at 80×24 and at 120×40, and the
overview (the first screen of a big terminal: panels, arm, joints, log) at 120×40 and 160×50.

Drives the real app headless (Textual's ``run_test``) over a real daemon in demo mode (the
simulated Optotrak streaming, the arm following it) and writes SVGs beside this script.
Regenerate them whenever the UI changes:

    PYTHONPATH=. python screenshots/make_screenshots.py
"""

from __future__ import annotations

import asyncio
import socket
import sys
import time
from pathlib import Path

from rx90tui.config import parse_config
from rx90tui.console.app import PANELS, create_app
from rx90tui.console.bridge import DaemonBridge

HERE = Path(__file__).resolve().parent
SIZES = ((80, 24), (120, 40))
OVERVIEW_SIZES = ((120, 40), (160, 50))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def shoot(bridge: DaemonBridge, size: tuple[int, int]) -> list[Path]:
    written = []
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=size) as pilot:
        await asyncio.sleep(1.0)
        for spec in PANELS:
            app.action_show_panel(spec.id)
            await asyncio.sleep(0.6)  # a few refreshes: the plot fills, the values settle
            await pilot.pause()
            path = HERE / f"console-{spec.id}-{size[0]}x{size[1]}.svg"
            path.write_text(
                app.export_screenshot(title=f"rx90tui — {spec.title} ({size[0]}×{size[1]})")
            )
            written.append(path)
    return written


async def shoot_overview(bridge: DaemonBridge, size: tuple[int, int]) -> Path:
    app = create_app(bridge, handle_signals=False)
    async with app.run_test(size=size) as pilot:
        await asyncio.sleep(1.5)  # the log and the arm picture fill
        await pilot.pause()
        path = HERE / f"console-overview-{size[0]}x{size[1]}.svg"
        path.write_text(app.export_screenshot(title=f"rx90tui — overview ({size[0]}×{size[1]})"))
    return path


def main() -> int:
    config = parse_config(
        {
            "platforms": {
                name: {"port": free_port()} for name in ("opto", "fob", "souris", "ihm", "dreams")
            },
            "igrip": {"port": free_port()},
            # the delayed and the live hand apart in the pictures (README "The console")
            "params": {"Retard": 0.5},
        }
    )
    bridge = DaemonBridge(config, demo=True)
    bridge.start()
    try:
        deadline = time.monotonic() + 15
        while bridge.daemon.teleop.counters.applied < 300 and time.monotonic() < deadline:
            time.sleep(0.05)  # let the arm follow the simulated hand for a few seconds
        written = [p for size in SIZES for p in asyncio.run(shoot(bridge, size))]
        written += [asyncio.run(shoot_overview(bridge, size)) for size in OVERVIEW_SIZES]
    finally:
        bridge.stop("screenshots taken")
    for path in written:
        print(path.relative_to(HERE.parent))
    return 0


if __name__ == "__main__":
    sys.exit(main())
