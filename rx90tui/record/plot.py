"""``rx90tui session plot``: the six joints versus time, as an SVG or a PNG, with no dependency.

One panel a joint: measured angle (solid) and commanded angle (dashed), in degrees in the
configured joint convention (SPEC §6), against seconds since the recording started; safety
events and holds being set are marked by a red tick on every panel's time axis.

The figure is laid out once as a list of primitives (lines, texts, rectangles) in pixels; two
small back ends draw it: SVG text, or a PNG rasterised here (anti-aliasing-free lines, a 3×5
bitmap font for the labels, ``zlib`` for the compression). Long sessions are decimated to the
minimum and maximum of each pixel column, so the plot keeps every excursion.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np

from rx90tui.core.events import HoldChanged, JointsSampled, SafetyActed
from rx90tui.record.format import SessionReader

WIDTH, HEIGHT = 1000, 960
MEASURED_COLOR, COMMANDED_COLOR, SAFETY_COLOR = "#1f77b4", "#ff7f0e", "#d62728"
GRID_COLOR, AXIS_COLOR, TEXT_COLOR = "#dddddd", "#444444", "#222222"


@dataclass(frozen=True)
class JointSeries:
    """The joints of a session: ``t_s`` (N,) seconds since the recording started;
    ``commanded_deg`` and ``measured_deg`` (N, 6) degrees; ``safety_t_s`` when a safety event
    acted or a hold was set."""

    t_s: np.ndarray
    commanded_deg: np.ndarray
    measured_deg: np.ndarray
    safety_t_s: list[float] = field(default_factory=list)


def load_joint_series(path: str | Path) -> JointSeries:
    """The ``joints`` events of session ``path`` (events with fewer than six joints skipped)."""
    reader = SessionReader(path)
    start_t = float(reader.header.get("t", 0.0))
    t: list[float] = []
    commanded: list[list[float]] = []
    measured: list[list[float]] = []
    safety: list[float] = []
    for event in reader:
        match event.payload:
            case JointsSampled(commanded_rad=c, measured_rad=m) if len(c) >= 6 and len(m) >= 6:
                t.append(event.t - start_t)
                commanded.append([_float(v) for v in c[:6]])
                measured.append([_float(v) for v in m[:6]])
            case SafetyActed() | HoldChanged(active=True):
                safety.append(event.t - start_t)
    shape = (len(t), 6)
    return JointSeries(
        np.asarray(t, dtype=float),
        np.degrees(np.asarray(commanded, dtype=float).reshape(shape)),
        np.degrees(np.asarray(measured, dtype=float).reshape(shape)),
        safety,
    )


def _float(value: object) -> float:
    return float(value) if isinstance(value, int | float) else math.nan  # null: a gap


# -- layout --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Line:
    points: list[tuple[float, float]]
    color: str
    width: int = 1
    dashed: bool = False


@dataclass(frozen=True)
class Text:
    x: float
    y: float  # the baseline
    text: str
    anchor: str = "start"  # start | middle | end
    color: str = TEXT_COLOR


@dataclass(frozen=True)
class Rect:
    x: float
    y: float
    w: float
    h: float
    color: str


Primitive = Line | Text | Rect


def nice_ticks(lo: float, hi: float, count: int = 5) -> list[float]:
    """Round tick values (1, 2 or 5 × 10^k apart) covering [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return [lo] if math.isfinite(lo) else [0.0]
    raw = (hi - lo) / max(1, count)
    magnitude = 10 ** math.floor(math.log10(raw))
    step = next(m * magnitude for m in (1, 2, 5, 10) if m * magnitude >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    return [round(first + i * step, 10) for i in range(int((hi - first) / step + 1e-9) + 1)]


def _decimate(x_px: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """At most two points (the min and max) per pixel column, in time order."""
    if len(x_px) <= 2 * columns:
        return x_px, y
    column = np.clip(x_px.astype(int), 0, columns)
    keep = np.zeros(len(y), dtype=bool)
    starts = np.flatnonzero(np.r_[True, column[1:] != column[:-1]])
    for a, b in zip(starts, np.r_[starts[1:], len(y)], strict=True):
        chunk = y[a:b]
        if np.all(np.isnan(chunk)):
            keep[a] = True
            continue
        keep[a + np.nanargmin(chunk)] = keep[a + np.nanargmax(chunk)] = True
    return x_px[keep], y[keep]


def _fmt(value: float) -> str:
    return f"{value:g}" if abs(value) < 1e5 else f"{value:.3g}"


def layout(
    series: JointSeries, title: str, width: int = WIDTH, height: int = HEIGHT
) -> list[Primitive]:
    """The figure as primitives in pixels (origin top left)."""
    left, right, top, bottom, gap = 70, 20, 40, 50, 14
    panel_h = (height - top - bottom - 5 * gap) / 6
    plot_w = width - left - right
    prims: list[Primitive] = [
        Rect(0, 0, width, height, "#ffffff"),
        Text(left, 24, title),
        Line([(width - 330, 20), (width - 300, 20)], MEASURED_COLOR, 2),
        Text(width - 294, 24, "measured"),
        Line([(width - 200, 20), (width - 170, 20)], COMMANDED_COLOR, 2, dashed=True),
        Text(width - 164, 24, "commanded"),
    ]
    t = series.t_s
    t0, t1 = (float(t[0]), float(t[-1])) if len(t) else (0.0, 1.0)
    if t1 <= t0:
        t1 = t0 + 1.0
    x_ticks = nice_ticks(t0, t1, 8)

    def x_of(value: np.ndarray | float) -> np.ndarray | float:
        return left + (np.asarray(value) - t0) / (t1 - t0) * plot_w

    for joint in range(6):
        y_top = top + joint * (panel_h + gap)
        y_bottom = y_top + panel_h
        both = np.concatenate([series.measured_deg[:, joint], series.commanded_deg[:, joint]])
        both = both[np.isfinite(both)]
        lo, hi = (float(both.min()), float(both.max())) if len(both) else (-1.0, 1.0)
        margin = max(0.5, 0.08 * (hi - lo))  # a still joint still gets a readable scale
        lo, hi = lo - margin, hi + margin

        def y_of(
            value: np.ndarray | float, lo: float = lo, hi: float = hi, y_bottom: float = y_bottom
        ):
            return y_bottom - (np.asarray(value) - lo) / (hi - lo) * panel_h

        for tick in nice_ticks(lo, hi, 4):
            y = float(y_of(tick))
            prims.append(Line([(left, y), (left + plot_w, y)], GRID_COLOR))
            prims.append(Text(left - 6, y + 4, _fmt(tick), "end"))
        for tick in x_ticks:
            x = float(x_of(tick))
            prims.append(Line([(x, y_top), (x, y_bottom)], GRID_COLOR))
        prims.append(Text(left + 6, y_top + 14, f"J{joint + 1} (deg)"))
        for when in series.safety_t_s:
            if t0 <= when <= t1:
                x = float(x_of(when))
                prims.append(Line([(x, y_bottom - 8), (x, y_bottom)], SAFETY_COLOR, 2))
        for values, color, dashed in (
            (series.measured_deg[:, joint], MEASURED_COLOR, False),
            (series.commanded_deg[:, joint], COMMANDED_COLOR, True),
        ):
            xs, ys = _decimate(np.asarray(x_of(t)), values, plot_w)
            ys = np.asarray(y_of(ys))
            for piece in _finite_runs(xs, ys):
                prims.append(Line(piece, color, 1 if dashed else 2, dashed))
        prims.append(Line([(left, y_top), (left, y_bottom), (left + plot_w, y_bottom)], AXIS_COLOR))
    for tick in x_ticks:
        prims.append(Text(float(x_of(tick)), height - bottom + 16, _fmt(tick), "middle"))
    prims.append(Text(left + plot_w / 2, height - 12, "time (s)", "middle"))
    return prims


def _finite_runs(xs: np.ndarray, ys: np.ndarray) -> list[list[tuple[float, float]]]:
    """Polylines of consecutive finite points (a null joint value breaks the line)."""
    runs: list[list[tuple[float, float]]] = []
    current: list[tuple[float, float]] = []
    for x, y in zip(xs.tolist(), ys.tolist(), strict=True):
        if math.isfinite(y):
            current.append((x, y))
        elif current:
            runs.append(current)
            current = []
    if current:
        runs.append(current)
    return runs


# -- SVG -----------------------------------------------------------------------------------------
def render_svg(prims: list[Primitive], width: int = WIDTH, height: int = HEIGHT) -> str:
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">'
    ]
    for p in prims:
        if isinstance(p, Rect):
            out.append(
                f'<rect x="{p.x:.1f}" y="{p.y:.1f}" width="{p.w:.1f}" height="{p.h:.1f}" fill="{p.color}"/>'
            )
        elif isinstance(p, Line):
            points = " ".join(f"{x:.1f},{y:.1f}" for x, y in p.points)
            dash = ' stroke-dasharray="6,4"' if p.dashed else ""
            out.append(
                f'<polyline points="{points}" fill="none" stroke="{p.color}" stroke-width="{p.width}"{dash}/>'
            )
        else:
            out.append(
                f'<text x="{p.x:.1f}" y="{p.y:.1f}" text-anchor="{p.anchor}" fill="{p.color}">{escape(p.text)}</text>'
            )
    out.append("</svg>")
    return "\n".join(out) + "\n"


# -- PNG -----------------------------------------------------------------------------------------
# A 3×5 bitmap font: for each character, five rows of three pixels ("#" on). It covers what the
# layout writes (numbers, "J1 (deg)", "time (s)", the legend); other characters are left blank.
_FONT_ROWS = {
    "0": "### #.# #.# #.# ###", "1": ".#. ##. .#. .#. ###", "2": "### ..# ### #.. ###",
    "3": "### ..# ### ..# ###", "4": "#.# #.# ### ..# ..#", "5": "### #.. ### ..# ###",
    "6": "### #.. ### #.# ###", "7": "### ..# ..# ..# ..#", "8": "### #.# ### #.# ###",
    "9": "### #.# ### ..# ###", "-": "... ... ### ... ...", ".": "... ... ... ... .#.",
    "+": "... .#. ### .#. ...", ":": "... .#. ... .#. ...", "(": ".#. #.. #.. #.. .#.",
    ")": ".#. ..# ..# ..# .#.", "/": "..# ..# .#. #.. #..", "J": "..# ..# ..# #.# ###",
    "e": "... ### ### #.. ###", "a": "... ##. .## #.# ###", "c": "... ### #.. #.. ###",
    "d": "..# ..# ### #.# ###", "f": ".## #.. ### #.. #..", "g": ".## #.# .## ..# ##.",
    "i": ".#. ... .#. .#. .#.", "l": "##. .#. .#. .#. ###", "m": "... ### ### #.# #.#",
    "n": "... ##. #.# #.# #.#", "o": "... ### #.# #.# ###", "r": "... ### #.. #.. #..",
    "s": "... ### ##. ..# ###", "t": ".#. ### .#. .#. .##", "u": "... #.# #.# #.# ###",
    "x": "... #.# .#. #.# #.#", "y": "... #.# ### ..# ##.",
}  # fmt: skip
_FONT = {
    ch: np.array([[c == "#" for c in row] for row in rows.split()], dtype=bool)
    for ch, rows in _FONT_ROWS.items()
}
_SCALE = 2  # font pixels per glyph pixel
_ADVANCE = 4 * _SCALE


def _rgb(color: str) -> np.ndarray:
    return np.array([int(color[i : i + 2], 16) for i in (1, 3, 5)], dtype=np.uint8)


def _raster_line(canvas: np.ndarray, line: Line) -> None:
    height, width, _ = canvas.shape
    pts = np.asarray(line.points, dtype=float)
    if len(pts) < 2:
        return
    xs_all, ys_all, s_all = [], [], []
    travelled = 0.0
    for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:], strict=True):
        length = math.hypot(x1 - x0, y1 - y0)
        n = max(2, int(length * 2) + 1)  # two samples a pixel: no holes
        f = np.linspace(0.0, 1.0, n)
        xs_all.append(x0 + f * (x1 - x0))
        ys_all.append(y0 + f * (y1 - y0))
        s_all.append(travelled + f * length)
        travelled += length
    xs, ys, s = np.concatenate(xs_all), np.concatenate(ys_all), np.concatenate(s_all)
    if line.dashed:
        on = (s % 10.0) < 6.0
        xs, ys = xs[on], ys[on]
    color = _rgb(line.color)
    for dx in range(line.width):
        for dy in range(line.width):
            cx = np.round(xs).astype(int) + dx
            cy = np.round(ys).astype(int) + dy
            inside = (cx >= 0) & (cx < width) & (cy >= 0) & (cy < height)
            canvas[cy[inside], cx[inside]] = color


def _raster_text(canvas: np.ndarray, text: Text) -> None:
    height, width, _ = canvas.shape
    total = len(text.text) * _ADVANCE
    x = text.x - {"start": 0, "middle": total / 2, "end": total}.get(text.anchor, 0)
    y = int(round(text.y)) - 5 * _SCALE
    color = _rgb(text.color)
    for ch in text.text:
        glyph = _FONT.get(ch)
        if glyph is not None:
            big = np.kron(glyph, np.ones((_SCALE, _SCALE), dtype=bool))
            gy, gx = np.nonzero(big)
            px, py = gx + int(round(x)), gy + y
            inside = (px >= 0) & (px < width) & (py >= 0) & (py < height)
            canvas[py[inside], px[inside]] = color
        x += _ADVANCE


def render_png(prims: list[Primitive], width: int = WIDTH, height: int = HEIGHT) -> bytes:
    """The figure as an 8-bit RGB PNG (the format's own chunks, written here)."""
    canvas = np.full((height, width, 3), 255, dtype=np.uint8)
    for p in prims:
        if isinstance(p, Rect):
            y0, x0 = max(0, int(p.y)), max(0, int(p.x))
            canvas[y0 : int(p.y + p.h), x0 : int(p.x + p.w)] = _rgb(p.color)
        elif isinstance(p, Line):
            _raster_line(canvas, p)
        else:
            _raster_text(canvas, p)
    raw = b"".join(b"\x00" + canvas[row].tobytes() for row in range(height))  # filter 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)  # 8-bit RGB, no interlace
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(raw, 6))
        + chunk(b"IEND", b"")
    )


def plot_session(path: str | Path, out: str | Path) -> int:
    """Write the joints of session ``path`` to ``out`` (``.svg`` or ``.png``); points plotted.

    Raises ValueError for another extension or a session without ``joints`` events.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".svg", ".png"):
        raise ValueError(
            f"{out}: the plot is written as .svg or .png, not {out.suffix or 'no extension'!r}"
        )
    series = load_joint_series(path)
    if len(series.t_s) == 0:
        raise ValueError(f"{path}: no joints events to plot (was the daemon running?)")
    duration = float(series.t_s[-1])
    title = f"rx90tui session {Path(path).name}: joints, {duration:.1f} s"
    if suffix == ".png":  # the bitmap font has few letters: a title it can write
        title = f"rx90tui session: {duration:.1f} s"
    prims = layout(series, title)
    if suffix == ".svg":
        out.write_text(render_svg(prims), encoding="utf-8")
    else:
        out.write_bytes(render_png(prims))
    return len(series.t_s)


__all__ = [
    "JointSeries",
    "load_joint_series",
    "layout",
    "nice_ticks",
    "plot_session",
    "render_png",
    "render_svg",
]
