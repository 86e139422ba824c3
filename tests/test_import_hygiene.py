"""The daemon core never imports Textual: the console is one front end among others."""

from __future__ import annotations

import subprocess
import sys

CORE_MODULES = [
    "rx90tui.daemon",
    "rx90tui.core.state",
    "rx90tui.protocols.p3_ihm",
    "rx90tui.net.ihm_server",
    "rx90tui.arm.motion",
    "rx90tui.teleop.pipeline",
    "rx90tui.record.recorder",
    "rx90tui.commands",
]


def test_core_does_not_import_textual() -> None:
    code = (
        "import sys\n"
        f"for m in {CORE_MODULES!r}:\n"
        "    __import__(m)\n"
        "bad = sorted(m for m in sys.modules if m == 'textual' or m.startswith('textual.'))\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip() == "", f"core modules pulled in Textual: {out.stdout}"
