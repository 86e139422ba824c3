"""The arm, drawn: a side view and a top view of the RX90 in braille dots, from its kinematics.

Textual has no canvas, so the picture is a grid of Unicode braille characters (U+2800–U+28FF:
2 × 4 dots a character cell, so a dot is about as wide as it is tall in a terminal font), each
cell in the colour of the most important thing drawn in it (:class:`Layer`). A small canvas of
our own rather than textual-canvas or textual-plotext: both draw one character per point (four
to eight times coarser than braille for a stick figure), textual-canvas' widget repaints a
whole grid of ``Color`` objects per change, and plotext's wrapper re-runs a plotting library
per frame; what is needed here is a few hundred dots of lines, drawn from the segments below in
well under a millisecond (``bench/console_latency.py`` measures the console with it).

The geometry (:func:`arm_points`) is the model's forward kinematics — the joint origins of the
Pinocchio chain — on the UI thread's own :class:`~rx90tui.arm.model.ArmModel`: base, shoulder
(J2), elbow (J3), wrist centre (J5), flange, tool. The views (:func:`draw_views`):

- **side**: the arm's vertical plane (the plane J1 turns; horizontal = distance along the
  arm's forward direction, vertical = World Z), with the floor limit, the base, and the
  workspace box's extent in that plane;
- **top**: World X to the right, Y up, the workspace box as it is.

Both draw the scene's fixed shapes (``[scene]``: in the side view the extent of each in the
arm's plane, in the top view its wireframe) and the nearest pair of bodies
as a line between their nearest points, coloured by the proximity rule (docs/scene.md).

Both show the measured arm, the commanded arm as a ghost, teleoperation's target, and — with a
master site engaged — the hand's live pose and the delayed pose the arm follows. All lengths
in metres, angles in radians unless named ``_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import pinocchio as pin
from rich.segment import Segment
from rich.style import Style

from rx90tui.arm.model import ArmModel

#: Bit of each braille dot: ``_DOT_BITS[y][x]`` for x in 0..1 (column), y in 0..3 (row).
_DOT_BITS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))
_BRAILLE_BASE = 0x2800

#: A joint within this many degrees of an end of its range is drawn red, within
#: :data:`MARGIN_WARN_DEG` yellow (the Telemetry panel's bars use the same 5°).
MARGIN_ALERT_DEG = 5.0
MARGIN_WARN_DEG = 15.0

#: Half-width of the views (m): the RX90's reach from the shoulder (0.45 + 0.45 + wrist and a
#: short tool, about 1.0 m) with room for the markers.
VIEW_HALF_WIDTH_M = 1.1
#: Top of the side view (m, World Z): the arm straight up reaches about 1.0 m.
VIEW_TOP_M = 1.1
#: Radius of the base drawn in the top view (m).
BASE_RADIUS_M = 0.1


class Layer(IntEnum):
    """What a dot belongs to; a cell takes the colour of its highest layer."""

    BOX = 1
    FLOOR = 2
    OBSTACLE = 3  # the scene's shapes ([scene]), as wireframes
    GHOST = 4
    DELAY = 5  # the line from the delayed hand to the live one
    TARGET = 6
    ARM = 7
    ARM_WARN = 8
    ARM_ALERT = 9
    NEAREST = 10  # the nearest pair of bodies, as a line between their nearest points
    DELAYED = 11
    LIVE = 12


class DotCanvas:
    """A ``cols`` × ``rows`` grid of braille cells, drawn in dots (``2·cols`` × ``4·rows``)."""

    def __init__(self, cols: int, rows: int) -> None:
        self.cols, self.rows = max(0, cols), max(0, rows)
        self._bits = [0] * (self.cols * self.rows)
        self._layer = [0] * (self.cols * self.rows)

    @property
    def width(self) -> int:
        """Width in dots."""
        return 2 * self.cols

    @property
    def height(self) -> int:
        """Height in dots."""
        return 4 * self.rows

    def dot(self, x: int, y: int, layer: Layer) -> None:
        """Set the dot at (x, y) (dots, y down); outside the grid it is dropped."""
        if 0 <= x < 2 * self.cols and 0 <= y < 4 * self.rows:
            cell = (y >> 2) * self.cols + (x >> 1)
            self._bits[cell] |= _DOT_BITS[y & 3][x & 1]
            if layer > self._layer[cell]:
                self._layer[cell] = layer

    def line(self, x0: float, y0: float, x1: float, y1: float, layer: Layer, dash: int = 0) -> None:
        """A straight line between two points (dots); ``dash`` > 0 draws every other run of
        that many dots (a ghost, a box)."""
        steps = int(max(abs(x1 - x0), abs(y1 - y0)))
        if steps == 0:
            self.dot(round(x0), round(y0), layer)
            return
        if steps > 8 * (self.width + self.height):  # far off the grid: nothing to see of it
            return
        dx, dy = (x1 - x0) / steps, (y1 - y0) / steps
        for i in range(steps + 1):
            if dash and (i // dash) % 2:
                continue
            self.dot(round(x0 + i * dx), round(y0 + i * dy), layer)

    def rect(self, x0: float, y0: float, x1: float, y1: float, layer: Layer, dash: int = 0) -> None:
        self.line(x0, y0, x1, y0, layer, dash)
        self.line(x1, y0, x1, y1, layer, dash)
        self.line(x1, y1, x0, y1, layer, dash)
        self.line(x0, y1, x0, y0, layer, dash)

    def mark(self, x: float, y: float, layer: Layer, shape: str) -> None:
        """A marker of 5 × 5 dots centred on (x, y): ``plus``, ``square``, ``cross`` or
        ``block`` (a joint)."""
        cx, cy = round(x), round(y)
        if shape == "plus":
            for d in range(-2, 3):
                self.dot(cx + d, cy, layer)
                self.dot(cx, cy + d, layer)
        elif shape == "square":
            self.rect(cx - 2, cy - 2, cx + 2, cy + 2, layer)
        elif shape == "cross":
            for d in range(-2, 3):
                self.dot(cx + d, cy + d, layer)
                self.dot(cx + d, cy - d, layer)
        else:
            for ddx in (0, 1):
                for ddy in (0, 1):
                    self.dot(cx + ddx - 1, cy + ddy - 1, layer)

    def row_segments(self, row: int, styles: dict[int, Style]) -> list[Segment]:
        """One row of cells as segments, one per run of cells of the same layer."""
        out: list[Segment] = []
        start = row * self.cols
        run: list[str] = []
        run_layer = -1
        for i in range(start, start + self.cols):
            bits, layer = self._bits[i], self._layer[i]
            if layer != run_layer and run:
                out.append(Segment("".join(run), styles.get(run_layer)))
                run = []
            run_layer = layer
            run.append(chr(_BRAILLE_BASE + bits) if bits else " ")
        if run:
            out.append(Segment("".join(run), styles.get(run_layer)))
        return out


@dataclass(frozen=True)
class ArmPoints:
    """The stick figure of one joint configuration, World (m): base foot, shoulder (J1/J2),
    elbow (J3), wrist centre (J5), flange, tool; and the arm's forward direction in the
    horizontal plane (unit, from J1's frame)."""

    points: tuple[tuple[float, float, float], ...]
    forward: tuple[float, float]


def arm_points(model: ArmModel, q_user_rad: Sequence[float], floor_z_m: float) -> ArmPoints:
    """The figure's points for joints ``q_user_rad`` (rad, user convention), by forward
    kinematics on ``model`` (its work area is overwritten: the caller's thread's own model)."""
    pm, data = model.pinocchio_model, model.pinocchio_data
    pin.forwardKinematics(pm, data, model.to_model(np.asarray(q_user_rad, dtype=float)))
    flange = pin.updateFramePlacement(pm, data, pm.getFrameId("flange")).translation.copy()
    tool = pin.updateFramePlacement(pm, data, model.tool_frame_id).translation.copy()
    shoulder = data.oMi[2].translation
    elbow = data.oMi[3].translation
    wrist = data.oMi[5].translation
    axis = data.oMi[1].rotation[:, 0]  # J1's frame x: the arm's forward direction
    norm = math.hypot(float(axis[0]), float(axis[1])) or 1.0
    pts = (
        (0.0, 0.0, floor_z_m),
        tuple(float(v) for v in shoulder),
        tuple(float(v) for v in elbow),
        tuple(float(v) for v in wrist),
        tuple(float(v) for v in flange),
        tuple(float(v) for v in tool),
    )
    return ArmPoints(pts, (float(axis[0]) / norm, float(axis[1]) / norm))  # type: ignore[arg-type]


def link_layers(
    q_user_rad: Sequence[float], lo_deg: Sequence[float], hi_deg: Sequence[float]
) -> tuple[list[Layer], list[tuple[int, float]]]:
    """The layer of each of the five links (base→shoulder coloured by J1, upper arm by J2,
    forearm by J3, wrist by J4/J5, tool by J6) from how near its joint is to an end of its
    range; and the joints within :data:`MARGIN_WARN_DEG` of an end, with the margin (deg)."""
    margins = []
    for j, q in enumerate(q_user_rad):
        q_deg = math.degrees(q)
        margins.append(min(q_deg - lo_deg[j], hi_deg[j] - q_deg))

    def layer(m: float) -> Layer:
        if m < MARGIN_ALERT_DEG:
            return Layer.ARM_ALERT
        if m < MARGIN_WARN_DEG:
            return Layer.ARM_WARN
        return Layer.ARM

    per_link = [margins[0], margins[1], margins[2], min(margins[3], margins[4]), margins[5]]
    near = [(j + 1, m) for j, m in enumerate(margins) if m < MARGIN_WARN_DEG]
    return [layer(m) for m in per_link], near


@dataclass(frozen=True)
class Scene:
    """Everything one picture shows, World (m). ``live`` / ``delayed`` / ``target``: points or
    None; ``links``: the layer of each measured link (see :func:`link_layers`)."""

    measured: ArmPoints
    commanded: ArmPoints | None
    links: tuple[Layer, ...]
    box_min: tuple[float, float, float]
    box_max: tuple[float, float, float]
    floor_z: float
    target: tuple[float, float, float] | None = None
    live: tuple[float, float, float] | None = None
    delayed: tuple[float, float, float] | None = None
    #: the scene's fixed shapes, each as its wireframe edges (pairs of World points, m)
    obstacles: tuple[tuple[tuple[tuple[float, ...], tuple[float, ...]], ...], ...] = ()
    #: the nearest pair's two points (World, m), and the layer to draw their line in
    nearest: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    nearest_layer: Layer = Layer.NEAREST


def shape_edges(
    kind: str, size_m: Sequence[float], placement: pin.SE3, segments: int = 16
) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
    """A scene shape's wireframe in World (m): a box's 12 edges, a cylinder's two end circles
    (``segments`` chords each) and 4 of its sides. ``size_m``: a box's full extents, or a
    cylinder's (radius, length). A plane has no edges (it is unbounded)."""
    rotation, origin = placement.rotation, placement.translation

    def world(p: Sequence[float]) -> tuple[float, ...]:
        return tuple((rotation @ np.asarray(p, dtype=float) + origin).tolist())

    edges: list[tuple[tuple[float, ...], tuple[float, ...]]] = []
    if kind == "box":
        hx, hy, hz = (v / 2.0 for v in size_m)
        corners = [
            (sx * hx, sy * hy, sz * hz) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)
        ]
        for i, a in enumerate(corners):
            for b in corners[i + 1 :]:
                if sum(x != y for x, y in zip(a, b, strict=True)) == 1:  # one axis apart
                    edges.append((world(a), world(b)))
    elif kind == "cylinder":
        radius, half = size_m[0], size_m[1] / 2.0
        for z in (-half, half):
            ring = [
                (
                    radius * math.cos(2 * math.pi * k / segments),
                    radius * math.sin(2 * math.pi * k / segments),
                    z,
                )
                for k in range(segments + 1)
            ]
            edges += [(world(a), world(b)) for a, b in zip(ring, ring[1:], strict=False)]
        for k in range(4):
            c, s_ = radius * math.cos(k * math.pi / 2), radius * math.sin(k * math.pi / 2)
            edges.append((world((c, s_, -half)), world((c, s_, half))))
    return edges


def draw_views(scene: Scene, cols: int, rows: int) -> tuple[DotCanvas, DotCanvas]:
    """The side and the top view, each ``cols`` × ``rows`` cells, at one scale (dots a metre)."""
    side, top = DotCanvas(cols, rows), DotCanvas(cols, rows)
    half = max(VIEW_HALF_WIDTH_M, *(abs(v) for v in scene.box_min[:2] + scene.box_max[:2]))
    z_lo = scene.floor_z - 0.05
    z_hi = max(VIEW_TOP_M, scene.box_max[2] + 0.05)
    scale = min(
        side.width / (2 * half),
        side.height / (z_hi - z_lo),
        top.height / (2 * half),
    )
    if scale <= 0:
        return side, top
    fx, fy = scene.measured.forward

    # side: horizontal = distance along the arm's forward direction, centred; up = Z
    def s_xy(p: Sequence[float]) -> tuple[float, float]:
        h = p[0] * fx + p[1] * fy
        return side.width / 2 + h * scale, side.height - 1 - (p[2] - z_lo) * scale

    # top: X right, Y up, centred
    def t_xy(p: Sequence[float]) -> tuple[float, float]:
        return top.width / 2 + p[0] * scale, top.height / 2 - p[1] * scale

    # workspace box: in the side view its extent along the arm's plane (the corners projected)
    lo, hi = scene.box_min, scene.box_max
    corners_h = [x * fx + y * fy for x in (lo[0], hi[0]) for y in (lo[1], hi[1])]
    a = s_xy((min(corners_h) * fx, min(corners_h) * fy, lo[2]))
    b = s_xy((max(corners_h) * fx, max(corners_h) * fy, hi[2]))
    side.rect(a[0], a[1], b[0], b[1], Layer.BOX, dash=2)
    a, b = t_xy(lo), t_xy(hi)
    top.rect(a[0], a[1], b[0], b[1], Layer.BOX, dash=2)
    # the floor limit, and the base below the shoulder
    _, y_floor = s_xy((0.0, 0.0, scene.floor_z))
    side.line(0, y_floor, side.width - 1, y_floor, Layer.FLOOR)
    foot = BASE_RADIUS_M * scale
    side.rect(side.width / 2 - foot, y_floor - 1, side.width / 2 + foot, y_floor, Layer.FLOOR)
    cx, cy = t_xy((0.0, 0.0, 0.0))
    for k in range(24):
        angle = 2 * math.pi * k / 24
        top.dot(round(cx + foot * math.cos(angle)), round(cy + foot * math.sin(angle)), Layer.FLOOR)

    # the scene's shapes: in the side view the extent of each in the arm's plane (as the
    # box), in the top view its wireframe
    for edges in scene.obstacles:
        points = [p for edge in edges for p in edge]
        along = [p[0] * fx + p[1] * fy for p in points]
        heights = [p[2] for p in points]
        a = s_xy((min(along) * fx, min(along) * fy, min(heights)))
        b = s_xy((max(along) * fx, max(along) * fy, max(heights)))
        side.rect(a[0], a[1], b[0], b[1], Layer.OBSTACLE)
        for p, q in edges:
            (x0, y0), (x1, y1) = t_xy(p), t_xy(q)
            top.line(x0, y0, x1, y1, Layer.OBSTACLE)
    for canvas, to_xy in ((side, s_xy), (top, t_xy)):
        if scene.commanded is not None:
            pts = [to_xy(p) for p in scene.commanded.points]
            for (x0, y0), (x1, y1) in zip(pts, pts[1:], strict=False):
                canvas.line(x0, y0, x1, y1, Layer.GHOST, dash=1)
        pts = [to_xy(p) for p in scene.measured.points]
        for (x0, y0), (x1, y1), layer in zip(pts, pts[1:], scene.links, strict=False):
            canvas.line(x0, y0, x1, y1, layer)
        for (x, y), layer in zip(pts[1:4], scene.links[1:4], strict=False):
            canvas.mark(x, y, layer, "block")  # shoulder, elbow, wrist centre
        if scene.nearest is not None:
            (x0, y0), (x1, y1) = to_xy(scene.nearest[0]), to_xy(scene.nearest[1])
            canvas.line(x0, y0, x1, y1, scene.nearest_layer)
        if scene.target is not None:
            canvas.mark(*to_xy(scene.target), Layer.TARGET, "cross")
        if scene.delayed is not None and scene.live is not None:
            (x0, y0), (x1, y1) = to_xy(scene.delayed), to_xy(scene.live)
            canvas.line(x0, y0, x1, y1, Layer.DELAY, dash=1)
        if scene.delayed is not None:
            canvas.mark(*to_xy(scene.delayed), Layer.DELAYED, "square")
        if scene.live is not None:
            canvas.mark(*to_xy(scene.live), Layer.LIVE, "plus")
    return side, top


#: The colour of each layer (the ARM layers' colour may be replaced by the hold's).
LAYER_STYLES: dict[int, Style] = {
    0: Style(),
    Layer.BOX: Style(color="blue"),
    Layer.FLOOR: Style(color="bright_black"),
    Layer.OBSTACLE: Style(color="bright_blue"),
    Layer.NEAREST: Style(color="bright_yellow", bold=True),
    Layer.GHOST: Style(color="white", dim=True),
    Layer.DELAY: Style(color="cyan", dim=True),
    Layer.TARGET: Style(color="bright_white", bold=True),
    Layer.ARM: Style(color="green", bold=True),
    Layer.ARM_WARN: Style(color="yellow", bold=True),
    Layer.ARM_ALERT: Style(color="red", bold=True),
    Layer.DELAYED: Style(color="cyan", bold=True),
    Layer.LIVE: Style(color="magenta", bold=True),
}
