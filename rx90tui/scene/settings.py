"""``[scene]``: the cell's obstacles and the proximity rules (issue 20; docs/scene.md).

The scene is what the arm must not touch besides itself: boxes, cylinders and planes, each
placed in the V+ World frame (origin at the shoulder), or carried by the tool
(``attached = "tool"``, placed in the tool frame). Like MoveIt's planning scene, it is a list
of named primitive shapes; unlike it, it is read from the configuration file::

    proximity_slowdown_m = 0.10   # teleoperation slows down below this distance …
    proximity_stop_m = 0.02       # … to a stop at this one; move orders must keep it
    tool_radius_m = 0.03          # the tool ([arm] tool_xyz_m) as a capsule of this radius

    [[scene.box]]
    name = "table"
    size_m = [0.8, 1.2, 0.1]      # full extents along the box's own x, y, z
    center_m = [0.75, 0.0, -0.40]
    rpy_deg = [0, 0, 0]           # roll, pitch, yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll)

    [[scene.cylinder]]
    name = "fixture"
    radius_m = 0.05
    length_m = 0.30               # along the cylinder's own z
    center_m = [0.6, 0.3, -0.2]

    [[scene.plane]]
    name = "wall"                 # the half-space below the plane's own xy-plane (its -z side)
    center_m = [0, -0.8, 0]       # a point of the plane
    rpy_deg = [-90, 0, 0]         # turns the plane's z (its outward normal) to World +y

Without any ``[[scene.*]]`` entry the scene is the lab table the arm stands on
(:func:`default_scene`): a 1.6 × 1.6 m slab whose top is at ``[teleop] floor_z_m``. An empty
list (``box = []``) means no obstacle at all. The checks that need the arm's geometry
(nothing overlaps the arm at READY) are made by :mod:`rx90tui.arm.collision` when the
configuration is parsed.

Distances in metres, angles in degrees where the key says ``_deg``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

from rx90tui.errors import ConfigError
from rx90tui.settings_util import check_unknown, parse_values, real, setting, vector

ShapeKind = Literal["box", "cylinder", "plane"]
SHAPE_KINDS: tuple[ShapeKind, ...] = ("box", "cylinder", "plane")

#: What a shape may be attached to: nothing (fixed in World) or the tool.
ATTACHMENTS = ("world", "tool")

#: Each kind's keys besides the common ones.
_SIZE_KEYS: dict[str, tuple[str, ...]] = {
    "box": ("size_m",),
    "cylinder": ("radius_m", "length_m"),
    "plane": (),
}
_COMMON_KEYS = ("name", "center_m", "rpy_deg", "attached")

#: The default table's extent (m) and thickness (m): the lab table the arm stands on.
DEFAULT_TABLE_SIZE_M = (1.6, 1.6, 0.05)
DEFAULT_TABLE_NAME = "table"


@dataclass(frozen=True)
class SceneShape:
    """One obstacle: a box (``size_m`` full extents), a cylinder (``radius_m``, ``length_m``
    along its z) or a plane (the half-space on its −z side), placed at ``center_m`` (m) with
    ``rpy_deg`` (roll, pitch, yaw in degrees) in World, or in the tool frame when
    ``attached == "tool"``. ``key`` is where it came from (``scene.box[0]``), for messages."""

    kind: ShapeKind
    name: str
    center_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float = 0.0
    length_m: float = 0.0
    attached: str = "world"
    key: str = ""

    @property
    def rpy_rad(self) -> tuple[float, float, float]:
        r, p, y = (math.radians(v) for v in self.rpy_deg)
        return (r, p, y)

    def to_mapping(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "center_m": list(self.center_m),
            "rpy_deg": list(self.rpy_deg),
        }
        if self.kind == "box":
            out["size_m"] = list(self.size_m)
        elif self.kind == "cylinder":
            out["radius_m"] = self.radius_m
            out["length_m"] = self.length_m
        if self.attached != "world":
            out["attached"] = self.attached
        return out


@dataclass(frozen=True)
class SceneSettings:
    """The ``[scene]`` table: the obstacles and the proximity rules (see the module docstring)."""

    shapes: tuple[SceneShape, ...] = setting((), key=False, doc="[[scene.box]] … entries")
    proximity_slowdown_m: float = setting(0.10, lo=0.001, hi=1.0, doc="slow down below (m)")
    proximity_stop_m: float = setting(0.02, lo=0.001, hi=1.0, doc="… to a stop at (m)")
    tool_radius_m: float = setting(0.03, lo=0.0, hi=0.5, doc="the tool as a capsule (m)")

    @classmethod
    def from_mapping(
        cls, table: Mapping[str, Any], source: str | None = None, *, floor_z_m: float = -0.35
    ) -> SceneSettings:
        """Parse a ``[scene]`` table; ``floor_z_m`` places the default table (no shape given).

        Raises ConfigError naming the key: an unknown key, a wrong type, a size that is not
        positive, two shapes with one name, a slowdown distance not above the stop distance.
        """
        if not isinstance(table, Mapping):
            raise ConfigError("scene", "must be a table", source)
        kw = parse_values(cls, "scene", table, source, also=SHAPE_KINDS)
        slowdown = kw.get("proximity_slowdown_m", cls.proximity_slowdown_m)
        stop = kw.get("proximity_stop_m", cls.proximity_stop_m)
        if slowdown <= stop:
            raise ConfigError(
                "scene.proximity_slowdown_m",
                f"must exceed proximity_stop_m ({stop:g} m), got {slowdown:g} m",
                source,
            )
        if any(kind in table for kind in SHAPE_KINDS):
            shapes: list[SceneShape] = []
            for kind in SHAPE_KINDS:
                entries = table.get(kind, [])
                if not isinstance(entries, list):
                    raise ConfigError(
                        f"scene.{kind}", f"must be a list of tables ([[scene.{kind}]])", source
                    )
                for i, entry in enumerate(entries):
                    shapes.append(_parse_shape(kind, i, entry, source))
            seen: dict[str, str] = {}
            for shape in shapes:
                if shape.name in seen:
                    raise ConfigError(
                        f"{shape.key}.name",
                        f"{shape.name!r} is already the name of {seen[shape.name]}",
                        source,
                    )
                seen[shape.name] = shape.key
            kw["shapes"] = tuple(shapes)
        else:
            kw["shapes"] = default_scene(floor_z_m)
        return cls(**kw)

    def to_mapping(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "proximity_slowdown_m": self.proximity_slowdown_m,
            "proximity_stop_m": self.proximity_stop_m,
            "tool_radius_m": self.tool_radius_m,
        }
        for kind in SHAPE_KINDS:
            out[kind] = [s.to_mapping() for s in self.shapes if s.kind == kind]
        return out


def default_scene(floor_z_m: float) -> tuple[SceneShape, ...]:
    """The lab table the arm stands on: a slab centred under the shoulder, its top at
    ``floor_z_m`` (World z, m)."""
    sx, sy, sz = DEFAULT_TABLE_SIZE_M
    return (
        SceneShape(
            kind="box",
            name=DEFAULT_TABLE_NAME,
            center_m=(0.0, 0.0, floor_z_m - sz / 2.0),
            size_m=(sx, sy, sz),
            key="scene (default table)",
        ),
    )


def _parse_shape(kind: ShapeKind, index: int, entry: Any, source: str | None) -> SceneShape:
    key = f"scene.{kind}[{index}]"
    if not isinstance(entry, Mapping):
        raise ConfigError(key, "must be a table", source)
    check_unknown(key, entry, {*_COMMON_KEYS, *_SIZE_KEYS[kind]}, source)
    name = entry.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{key}.name", f"must be a non-empty string, got {name!r}", source)
    kw: dict[str, Any] = {"kind": kind, "name": name, "key": key}
    if "center_m" in entry:
        kw["center_m"] = vector(f"{key}.center_m", entry["center_m"], source, 3)
    if "rpy_deg" in entry:
        kw["rpy_deg"] = vector(f"{key}.rpy_deg", entry["rpy_deg"], source, 3)
    attached = entry.get("attached", "world")
    if attached not in ATTACHMENTS:
        raise ConfigError(
            f"{key}.attached", f'must be "tool" (or "world", the default), got {attached!r}', source
        )
    if kind == "plane" and attached != "world":
        raise ConfigError(f"{key}.attached", "a plane cannot be carried by the tool", source)
    kw["attached"] = attached
    for size_key in _SIZE_KEYS[kind]:
        if size_key not in entry:
            raise ConfigError(f"{key}.{size_key}", f"is required for a {kind}", source)
    if kind == "box":
        size = vector(f"{key}.size_m", entry["size_m"], source, 3)
        for i, v in enumerate(size):
            if v <= 0.0:
                raise ConfigError(f"{key}.size_m[{i}]", f"must be positive, got {v:g}", source)
        kw["size_m"] = size
    elif kind == "cylinder":
        for size_key in ("radius_m", "length_m"):
            v = real(f"{key}.{size_key}", entry[size_key], source)
            if v <= 0.0:
                raise ConfigError(f"{key}.{size_key}", f"must be positive, got {v:g}", source)
            kw[size_key] = v
    return SceneShape(**kw)
