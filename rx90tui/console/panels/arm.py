"""Arm panel: the RX90 drawn from its kinematics (side and top view), where teleoperation takes
it, the hand live and delayed, the workspace, holds and singularity status.

The picture is :class:`ArmPicture`, a line-API widget over :mod:`rx90tui.console.armview`;
:class:`ArmView` builds its scene from the bridge (the latest joint reading and the snapshot)
at most at the UI's refresh rate, and only when something it shows changed. The overview
(``console/app.py``) shows another :class:`ArmView` beside the panels on a big terminal.
"""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pinocchio as pin
from rich.segment import Segment
from rich.style import Style
from textual.app import ComposeResult
from textual.strip import Strip
from textual.widget import Widget

from rx90tui.arm.collision import CollisionModel, Proximity
from rx90tui.arm.model import ArmModel
from rx90tui.arm.rotations import rpy_to_matrix
from rx90tui.console.actions import bindings_for
from rx90tui.console.armview import (
    LAYER_STYLES,
    Layer,
    Scene,
    arm_points,
    draw_views,
    link_layers,
    shape_edges,
)
from rx90tui.console.bridge import JointReading, Snapshot
from rx90tui.console.format import SILENT_AFTER_S
from rx90tui.console.link import ConsoleBridge
from rx90tui.console.panels.base import Panel
from rx90tui.protocols.ihm_param import SITE_NAMES
from rx90tui.scene.settings import SceneSettings
from rx90tui.scene.status import SceneStatus

_TITLE = Style(bold=True)
_PLAIN = Style()
_DIM = Style(dim=True)
_HELD = Style(color="red", bold=True)
_WARN = Style(color="yellow", bold=True)
_OK = Style(color="green")
#: Teleoperation statuses that colour the measured arm: held (red) or limited (yellow).
_HELD_STATUS = frozenset({"holding", "halted"})
_LIMITED_STATUS = frozenset({"slowed", "joint_bound"})
#: The lines under the two views (key, hand, status, nearest pair, scene).
LEGEND_LINES = 5


def _xyz(pose: tuple[float, ...] | None) -> tuple[float, float, float] | None:
    return None if pose is None else (pose[0], pose[1], pose[2])


def wrap_segments(line: list[Segment], width: int) -> list[list[Segment]]:
    """``line`` as rows of at most ``width`` cells, broken between segments (each segment of a
    legend is one item: a narrow overview shows every item, on more rows); a segment longer
    than a whole row is broken between its words (it was cut, issue 18)."""
    rows: list[list[Segment]] = [[]]
    used = 0
    for item in line:
        pieces = [item]
        if item.cell_length > width:
            pieces = [Segment(w, item.style) for w in re.findall(r"\s*\S+", item.text)]
        for seg in pieces:
            n = seg.cell_length
            if used and used + n > width:
                rows.append([])
                used = 0
                seg = Segment(seg.text.lstrip(), seg.style) if len(pieces) > 1 else seg
                n = seg.cell_length
            rows[-1].append(seg)
            used += n
    return rows


class ArmPicture(Widget):
    """The two views side by side over a few legend lines, drawn for the widget's size.

    A new scene is drawn at once into lines of segments; the widget is repainted only if they
    differ from those shown (at a few centimetres a dot, most frames of a slow motion draw
    the same picture), and its strips are made once per picture (Textual asks line by line,
    and the widget's style is costly to look up).
    """

    DEFAULT_CSS = """
    ArmPicture { height: 1fr; min-height: 10; width: 100%; }
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._scene: Scene | None = None
        self._arm_style = LAYER_STYLES[Layer.ARM]
        self._legend: list[list[Segment]] = []
        self._lines: list[list[Segment]] = []
        self._lines_size: tuple[int, int] = (-1, -1)
        self._strips: list[Strip] | None = None
        self._blank = Strip.blank(0)

    def set_scene(self, scene: Scene, arm_style: Style, legend: list[list[Segment]]) -> None:
        """Show ``scene`` (the measured arm in ``arm_style``) over ``legend``; repaints if the
        picture changed."""
        self._scene, self._arm_style, self._legend = scene, arm_style, legend
        self._redraw(repaint=True)

    @property
    def text(self) -> str:
        """What the picture shows now, as plain text (one line each)."""
        self._redraw_if_resized()
        return "\n".join("".join(s.text for s in line) for line in self._lines)

    def _redraw_if_resized(self) -> None:
        if (self.size.width, self.size.height) != self._lines_size:
            self._redraw(repaint=False)

    def _redraw(self, *, repaint: bool) -> None:
        width, height = self.size.width, self.size.height
        lines = self._draw(width, height)
        self._lines_size = (width, height)
        if lines == self._lines:
            return
        self._lines, self._strips = lines, None
        if repaint:
            self.refresh()

    def _draw(self, width: int, height: int) -> list[list[Segment]]:
        if self._scene is None:
            return [[Segment("no joint reading yet", _DIM)]]
        lines: list[list[Segment]] = []
        legend = [row for line in self._legend for row in wrap_segments(line, width)]
        cols = max(0, (width - 1) // 2)
        rows = max(0, height - 1 - len(legend))
        side, top = draw_views(self._scene, cols, rows)
        styles = dict(LAYER_STYLES)
        styles[Layer.ARM] = self._arm_style
        lines.append(
            [
                Segment(f"{'side · arm plane':<{cols}} ", _TITLE),
                Segment(f"{'top · X→ Y↑':<{cols}}", _TITLE),
            ]
        )
        for row in range(rows):
            lines.append(
                [*side.row_segments(row, styles), Segment(" "), *top.row_segments(row, styles)]
            )
        lines.extend(legend)
        return lines

    def render_line(self, y: int) -> Strip:
        self._redraw_if_resized()
        if self._strips is None:
            width, base = self.size.width, self.rich_style
            self._strips = [
                Strip(line).crop_extend(0, width, None).apply_style(base) for line in self._lines
            ]
            self._blank = Strip.blank(width, base)
        if y >= len(self._strips):
            return self._blank
        return self._strips[y]

    def on_resize(self) -> None:
        self._strips = None  # made again for the new width at the next paint


def _silent_seconds(snap: Snapshot) -> int | None:
    """The selected site's silence in whole seconds, once it is shown silent, else None."""
    age = snap.site_age_s
    return None if age is None or age < SILENT_AFTER_S else int(age)


class ArmView:
    """Builds the picture's scene from a bridge, for one :class:`ArmPicture`."""

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, picture: ArmPicture) -> None:
        self.bridge, self.model, self.picture = bridge, model, picture
        self._key: object = None
        teleop = bridge.config.teleop
        self._box_min = tuple(float(v) for v in teleop.workspace_min_m)
        self._box_max = tuple(float(v) for v in teleop.workspace_max_m)
        self._floor_z = float(teleop.floor_z_m)
        self._scene_generation = 0
        self._use_scene(getattr(bridge.config, "scene", None))

    def _use_scene(self, scene: SceneSettings | None) -> None:
        """Draw and measure ``scene`` from now on."""
        self._obstacles = tuple(_scene_edges(scene))
        # The UI thread's own collision model (on its own ArmModel, as the figure's FK): the
        # nearest pair is of the joints drawn, not of a snapshot taken at another time.
        self._collision = None if scene is None else CollisionModel(self.model, scene)
        self._slowdown_m = scene.proximity_slowdown_m if scene is not None else 0.10
        self._stop_m = scene.proximity_stop_m if scene is not None else 0.02

    def _follow_scene(self, status: SceneStatus | None) -> None:
        """The daemon put another scene in force (a reload): draw that one."""
        if status is None or status.generation == self._scene_generation:
            return
        if self._scene_generation:  # the first is the configuration's, already in use
            self._use_scene(SceneSettings.from_mapping(_lists(status.table)))
        self._scene_generation = status.generation

    def update(self, snap: Snapshot) -> None:
        """Redraw if the joints, the hand or the state changed since the last call."""
        reading = self.bridge.latest_joints()
        if reading is None:
            return
        self._follow_scene(snap.scene)
        key = (
            tuple(round(v, 4) for v in reading.measured_rad),
            tuple(round(v, 4) for v in reading.commanded_rad),
            snap.version,
            snap.live_hand,
            snap.delayed_hand,
            snap.teleop_target,
            snap.running,
            snap.scene,
            _silent_seconds(snap),  # an unplugged tracker's age: redrawn once a second
        )
        if key == self._key:
            return
        self._key = key
        scene, arm_style, legend = self.scene(reading, snap)
        self.picture.set_scene(scene, arm_style, legend)

    def scene(
        self, reading: JointReading, snap: Snapshot
    ) -> tuple[Scene, Style, list[list[Segment]]]:
        """The scene, the measured arm's colour and the legend for ``reading`` and ``snap``."""
        arm = self.bridge.config.arm
        measured = arm_points(self.model, reading.measured_rad, self._floor_z)
        commanded = arm_points(self.model, reading.commanded_rad, self._floor_z)
        links, near = link_layers(reading.measured_rad, arm.joint_min_deg, arm.joint_max_deg)
        engaged_site = snap.teleop.status != "idle" and int(snap.fields.get("SiteM", 3)) != 3
        live = _xyz(snap.live_hand) if engaged_site else None
        delayed = _xyz(snap.delayed_hand) if engaged_site else None
        target = _xyz(snap.teleop_target) if snap.teleop.status == "engaged" else None
        proximity = None
        if self._collision is not None:
            proximity = self._collision.proximity(np.asarray(reading.measured_rad))
        nearest = None if proximity is None else (proximity.point_a_m, proximity.point_b_m)
        scene = Scene(
            measured=measured,
            commanded=commanded,
            links=tuple(links),
            box_min=self._box_min,  # type: ignore[arg-type]
            box_max=self._box_max,  # type: ignore[arg-type]
            floor_z=self._floor_z,
            target=target,
            live=live,
            delayed=delayed,
            obstacles=self._obstacles,
            nearest=nearest,
        )
        latched = [h.name for h in snap.holds if h.kind == "latched"]
        transient = [h.name for h in snap.holds if h.kind != "latched"]
        status = snap.teleop.status
        if latched or status in _HELD_STATUS or not snap.running:
            arm_style = _HELD
        elif transient or status in _LIMITED_STATUS:
            arm_style = _WARN
        else:
            arm_style = LAYER_STYLES[Layer.ARM]
        legend = [
            self._key_line(arm_style),
            self._hand_line(snap, live, delayed),
            self._status_line(reading, snap, latched, transient, near),
            self._nearest_line(proximity),
            self._scene_line(snap.scene),
        ]
        return scene, arm_style, legend

    @staticmethod
    def _scene_line(status: SceneStatus | None) -> list[Segment]:
        """What scene is in force, from where, and how its last reload went."""
        if status is None:
            return [Segment("scene: not known", _DIM)]
        out = [Segment(f"{status.describe()}  ", _PLAIN)]
        if status.last == "refused":
            out.append(Segment(f"reload refused, kept: {status.reason}", _HELD))
        elif status.last == "loaded":
            out.append(Segment(f"reloaded (by {status.by})", _OK))
        elif status.last == "unchanged":
            out.append(Segment("reloaded: unchanged", _DIM))
        else:
            out.append(Segment("loaded at start", _DIM))
        return out

    def _proximity_style(self, distance_m: float) -> Style:
        """Green beyond the slowdown distance, yellow inside it (slowed), red at the stop."""
        if distance_m <= self._stop_m + 0.001:
            return _HELD
        if distance_m < self._slowdown_m:
            return _WARN
        return _OK

    def _nearest_line(self, proximity: Proximity | None) -> list[Segment]:
        if proximity is None or not math.isfinite(proximity.distance_m):
            return [Segment("nearest: nothing to check", _DIM)]
        distance_m = proximity.distance_m
        style = self._proximity_style(distance_m)
        if distance_m <= self._stop_m + 0.001:
            rule = "held at the stop distance"
        elif distance_m < self._slowdown_m:
            scale = (distance_m - self._stop_m) / (self._slowdown_m - self._stop_m)
            rule = f"slowed to {scale * 100:.0f} %"
        else:
            rule = "clear"
        return [
            Segment("╌ nearest ", LAYER_STYLES[Layer.NEAREST]),
            Segment(f"{proximity.pair} {distance_m * 1000:.0f} mm ({rule})", style),
        ]

    def _key_line(self, arm_style: Style) -> list[Segment]:
        return [
            Segment("━ measured  ", arm_style),
            Segment("┄ commanded  ", LAYER_STYLES[Layer.GHOST]),
            Segment("× target  ", LAYER_STYLES[Layer.TARGET]),
            Segment("┅ workspace  ", LAYER_STYLES[Layer.BOX]),
            Segment(f"─ floor {self._floor_z * 1000:+.0f} mm", LAYER_STYLES[Layer.FLOOR]),
        ]

    @staticmethod
    def _hand_line(
        snap: Snapshot,
        live: tuple[float, float, float] | None,
        delayed: tuple[float, float, float] | None,
    ) -> list[Segment]:
        silent = _silent_seconds(snap)
        if silent is not None:
            site = SITE_NAMES.get(int(snap.fields["SiteM"]), "?")
            return [Segment(f"✚ hand: no sample from {site} for {silent} s", _WARN)]
        if live is None:
            return [Segment("hand: no master site sending", _DIM)]
        retard = float(snap.fields.get("Retard", 0.0))
        out = [Segment("✚ live hand", LAYER_STYLES[Layer.LIVE])]
        if delayed is None:
            return [*out, Segment("  (no sample applied yet)", _DIM)]
        if retard == 0.0:
            return [*out, Segment("  Retard 0 s: the arm follows the live hand", _PLAIN)]
        gap_mm = 1000 * math.dist(live, delayed)
        return [
            *out,
            Segment("  ▫ delayed hand (followed)", LAYER_STYLES[Layer.DELAYED]),
            Segment(f"  Retard {retard:.2f} s, {gap_mm:.0f} mm behind", _WARN),
        ]

    def _status_line(
        self,
        reading: JointReading,
        snap: Snapshot,
        latched: list[str],
        transient: list[str],
        near: list[tuple[int, float]],
    ) -> list[Segment]:
        out: list[Segment] = []
        if latched:
            out.append(Segment(f"HOLD {', '.join(latched)}  ", _HELD))
        elif transient:
            out.append(Segment(f"hold {', '.join(transient)}  ", _WARN))
        else:
            out.append(Segment("no hold  ", _OK))
        cond = self.model.condition_number(reading.measured_rad)
        status = snap.teleop.status
        sing_style = _HELD if status == "halted" else _WARN if status == "slowed" else _PLAIN
        word = {"halted": "halted", "slowed": "slowed"}.get(status, "ok")
        cond_text = "∞" if math.isinf(cond) else f"{cond:.0f}"
        out.append(Segment(f"singularity {word} (cond {cond_text})  ", sing_style))
        if near:
            worst = min(m for _, m in near)
            out.append(
                Segment(
                    "margin " + " ".join(f"J{j} {m:.0f}°" for j, m in near),
                    _HELD if worst < 5.0 else _WARN,
                )
            )
        else:
            out.append(Segment("joint margins ok", _OK))
        return out


def _scene_edges(scene: Any) -> list[tuple[tuple[tuple[float, ...], tuple[float, ...]], ...]]:
    """Per fixed shape of the scene, its wireframe edges (the ones the tool carries move with
    it and are not drawn; planes are unbounded and are not drawn either)."""
    if scene is None:
        return []
    edges = []
    for shape in scene.shapes:
        if shape.attached != "world" or shape.kind == "plane":
            continue
        placement = pin.SE3(rpy_to_matrix(*shape.rpy_rad), np.array(shape.center_m, dtype=float))
        size = shape.size_m if shape.kind == "box" else (shape.radius_m, shape.length_m)
        edges.append(tuple(shape_edges(shape.kind, size, placement)))
    return edges


def _lists(value: Any) -> Any:
    """A table from the control socket (its lists arrive as tuples) as the parser takes it."""
    if isinstance(value, dict):
        return {k: _lists(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_lists(v) for v in value]
    return value


class ArmPanel(Panel):
    """The arm, drawn; redrawn only while shown. Its one action reloads the scene."""

    BINDINGS = bindings_for("arm")

    DEFAULT_CSS = """
    ArmPanel { overflow-y: hidden; }
    """

    def __init__(self, bridge: ConsoleBridge, model: ArmModel, **kwargs: Any) -> None:
        super().__init__(bridge, model, **kwargs)
        self.picture = ArmPicture(id="arm-picture")
        self.view = ArmView(bridge, model, self.picture)

    def compose(self) -> ComposeResult:
        yield self.picture

    def update_view(self, snap: Snapshot) -> None:
        self.view.update(snap)

    def action_reload_scene(self) -> None:
        """Read the configuration file's [scene] again; say what came of it."""

        def reloaded(status: SceneStatus) -> None:
            if status.last == "refused":
                self.notify(status.reason, title="scene reload refused", severity="error")
            elif status.last == "unchanged":
                self.notify(f"scene unchanged: {status.describe()}")
            else:
                self.notify(f"scene reloaded: {status.describe()}")

        self.report(self.bridge.reload_scene(), "reload scene", on_result=reloaded)
