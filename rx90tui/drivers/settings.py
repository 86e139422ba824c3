"""``[optotrak]``: the Optotrak driver's rigid body, a configuration type. It lives apart from
the driver (:mod:`rx90tui.drivers.optotrak`: threads, sockets, the fit) so that reading the
configuration never imports a driver."""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rx90tui.errors import ConfigError
from rx90tui.settings_util import parse_table, real, setting

#: The default body: 6 markers (the original's OptoRepere), mm in the body frame — two
#: non-parallel triangles, so that any 3 of them are not collinear.
DEFAULT_MARKERS_MM: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0),
    (60.0, 0.0, 0.0),
    (0.0, 60.0, 0.0),
    (0.0, 0.0, 60.0),
    (45.0, 45.0, 0.0),
    (0.0, 45.0, 45.0),
)


def _markers(key: str, value: Any, source: str | None) -> tuple[tuple[float, float, float], ...]:
    """3 to 256 markers, each ``[x, y, z]`` (mm), every coordinate finite."""
    if not isinstance(value, list) or not 3 <= len(value) <= 256:
        raise ConfigError(key, "must be a list of 3 to 256 markers [x, y, z] (mm)", source)
    markers = []
    for i, m in enumerate(value):
        if not isinstance(m, list) or len(m) != 3:
            raise ConfigError(f"{key}[{i}]", "must be [x, y, z] (mm)", source)
        x, y, z = (real(f"{key}[{i}][{j}]", v, source) for j, v in enumerate(m))
        markers.append((x, y, z))
    return tuple(markers)


@dataclass(frozen=True)
class BodyLayout:
    """``[optotrak]``: the body's markers (mm, body frame) and the fit's acceptance rules.

    - ``markers_mm``: each marker's position in the body frame, in the order of the source;
    - ``max_rms_mm``: a fit whose residual RMS is larger is rejected (a marker seen at the
      wrong place, a reflection, another body);
    - ``min_width_mm``: the visible markers' RMS distance off their best-fit line must be at
      least this, else they count as collinear (the rotation about that line is unknown).
    """

    markers_mm: tuple[tuple[float, float, float], ...] = setting(
        DEFAULT_MARKERS_MM, check=_markers, doc="each marker in the body frame (mm)"
    )
    max_rms_mm: float = setting(1.0, lo=0.01, hi=50.0, doc="a fit with a larger residual RMS")
    min_width_mm: float = setting(
        5.0, lo=0.1, hi=1000.0, doc="markers closer to a line than this are collinear (mm)"
    )

    @classmethod
    def from_mapping(
        cls, table: Mapping[str, Any], source: str | None = None, section: str = "optotrak"
    ) -> BodyLayout:
        """Parse ``[optotrak]`` (or a layout file's top level); ConfigError naming the key."""
        layout = parse_table(cls, section, table, source)
        width = marker_width_mm(np.array(layout.markers_mm))
        if width < layout.min_width_mm:
            raise ConfigError(
                f"{section}.markers_mm",
                f"the markers are collinear (width {width:.3g} mm < min_width_mm "
                f"{layout.min_width_mm:g}): no orientation can be fitted",
                source,
            )
        return layout

    @property
    def count(self) -> int:
        return len(self.markers_mm)

    def to_mapping(self) -> dict[str, Any]:
        return {
            "markers_mm": [list(m) for m in self.markers_mm],
            "max_rms_mm": self.max_rms_mm,
            "min_width_mm": self.min_width_mm,
        }


def load_layout_file(path: str | Path) -> BodyLayout:
    """A layout file (``config/optotrak_cube.toml``…): the ``[optotrak]`` keys at its top level
    or in an ``[optotrak]`` table. ConfigError naming the file and the key."""
    source = str(path)
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError("(file)", f"cannot read: {exc.strerror or exc}", source) from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("(syntax)", f"not valid TOML: {exc}", source) from None
    if set(data) == {"optotrak"} and isinstance(data["optotrak"], dict):
        return BodyLayout.from_mapping(data["optotrak"], source)
    return BodyLayout.from_mapping(data, source, section="layout")


def marker_width_mm(points_mm: np.ndarray) -> float:
    """RMS distance (mm) of the points from their best-fit line (0 for collinear points)."""
    if len(points_mm) < 2:
        return 0.0
    centred = points_mm - points_mm.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return float(s[1] / math.sqrt(len(points_mm))) if len(s) > 1 else 0.0
