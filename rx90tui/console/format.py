"""Pure formatting helpers for the console's panels (no Textual, so they test on their own)."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from rx90tui.core.platforms import age_text
from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.ihm_param import SITE_NAMES
from rx90tui.protocols.numbers import parse_real

if TYPE_CHECKING:
    from rx90tui.control.feed import Snapshot

#: Block characters for the joint plot, lowest first.
BLOCKS = "▁▂▃▄▅▆▇█"


def state_glyph(value: int | float) -> tuple[str, str]:
    """A state (``0`` off, ``1`` on, ``-1`` fault) as (glyph and word, Rich style)."""
    if value == 1:
        return "● on", "bold green"
    if value == -1:
        return "✖ fault", "bold red"
    return "○ off", "dim"


#: A selected site whose last sample is older than this (s) is shown silent, with its age:
#: ten times the default watchdog, well past a network hiccup.
SILENT_AFTER_S = 1.0


def site_silence(snap: Snapshot) -> str | None:
    """``FoB: no sample 12.3 s``: the selected site's silence, once its last sample (or its
    connection, before one) is older than :data:`SILENT_AFTER_S`, else None."""
    age = snap.site_age_s
    if age is None or age < SILENT_AFTER_S:
        return None
    site = SITE_NAMES.get(int(snap.fields["SiteM"]), "?")
    return f"{site}: no sample {age_text(age)}"


def sample_age(snap: Snapshot) -> str | None:
    """``last sample 40 ms ago``, and how long the pose has not changed when that is long
    (a 3D mouse streams its held pose even unplugged: its samples stay fresh), or None."""
    age = snap.site_age_s
    if age is None:
        return None
    text = f"last sample {age_text(age)} ago"
    still = snap.site_still_s
    if still is not None and still >= SILENT_AFTER_S and age < SILENT_AFTER_S:
        text += f", pose unchanged {age_text(still)}"
    return text


def clock_time(wall: float) -> str:
    """Wall-clock seconds as local ``HH:MM:SS``."""
    return time.strftime("%H:%M:%S", time.localtime(wall))


def human_bytes(n: int) -> str:
    """A byte count for people: ``812 B``, ``12.3 kB``, ``4.56 MB``."""
    if n < 1000:
        return f"{n} B"
    for unit in ("kB", "MB", "GB", "TB"):
        n /= 1000.0
        if n < 1000 or unit == "TB":
            return f"{n:.3g} {unit}" if n < 100 else f"{n:.0f} {unit}"
    raise AssertionError("unreachable")


def parse_number(text: str, what: str) -> float:
    """A number typed by the operator, with the protocols' grammar (no nan/inf/hex).

    Raises ValueError naming ``what`` when the text is not a number.
    """
    try:
        return parse_real(text.strip())
    except BadLine:
        raise ValueError(f"{what}: {text.strip()!r} is not a number") from None


def range_bar(value: float, lo: float, hi: float, width: int) -> str:
    """Where ``value`` stands inside ``[lo, hi]``: ``├───●──────┤`` of ``width`` characters."""
    inner = max(1, width - 2)
    if hi <= lo or not math.isfinite(value):
        return "├" + "?" * inner + "┤"
    frac = min(1.0, max(0.0, (value - lo) / (hi - lo)))
    pos = min(inner - 1, int(round(frac * (inner - 1))))
    return "├" + "─" * pos + "●" + "─" * (inner - 1 - pos) + "┤"


def strip_chart(values: Sequence[float], width: int, min_span: float) -> str:
    """The last ``width`` buckets of ``values`` as block characters, one per column.

    The scale is the data's own range, widened to at least ``min_span`` around its middle so
    that an arm at rest shows a flat line, not its round-off noise. Left-padded with spaces.
    """
    if width <= 0:
        return ""
    if not values:
        return " " * width
    n = len(values)
    if n > width:
        # the mean of each bucket, newest bucket last
        buckets = []
        for i in range(width):
            a, b = (i * n) // width, ((i + 1) * n) // width
            chunk = values[a:b] or values[a : a + 1]
            buckets.append(sum(chunk) / len(chunk))
    else:
        buckets = list(values)
    lo, hi = min(buckets), max(buckets)
    if hi - lo < min_span:
        mid = (hi + lo) / 2
        lo, hi = mid - min_span / 2, mid + min_span / 2
    top = len(BLOCKS) - 1
    chars = [BLOCKS[min(top, max(0, int((v - lo) / (hi - lo) * top + 0.5)))] for v in buckets]
    return " " * (width - len(chars)) + "".join(chars)


def display_deg(angle_rad: float, decimals: int = 2) -> float:
    """An angle (rad) in degrees for display, in (-180, 180] once rounded to ``decimals``:
    the half-turn prints 180.0, not -180.0 (roll and yaw of an arm pointing back sit exactly
    on the wrap, where the rotation's conversion may return either sign)."""
    deg = round(math.degrees(angle_rad), decimals)
    deg = (deg + 180.0) % 360.0 - 180.0  # [-180, 180)
    return 180.0 if deg <= -180.0 else round(deg, decimals) + 0.0  # + 0.0: no "-0.00"
