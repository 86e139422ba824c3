"""``[teleop]``: the teleoperation pipeline and its safety rules (issue 4).

Distances in metres, angles in degrees where the key says ``_deg``, times in seconds.

- ``watchdog_s``: if the selected site sends nothing for this long, the arm decelerates and
  holds (transient hold), and re-engages when samples return (MoveIt Servo's incoming command
  timeout is 0.1 s).
- ``jump_max_m`` / ``jump_max_deg``: a sample implying a tool jump (or turn) larger than this
  in one step is not followed; an absolute-mode engagement farther than this from the tool is
  refused (the operator brings the tracker to the tool first).
- ``joint_jump_max_deg``: a joint solution farther than this from the previous joint target
  (a change of arm configuration, e.g. a wrist flip) is not followed.
- ``workspace_min_m`` / ``workspace_max_m``: the box (World frame, at the shoulder) the
  flange never leaves; ``floor_z_m`` a floor below which it never goes; ``workspace_guard_m``
  how far inside that box targets are clamped (it absorbs the joint-space path's small
  departure from the straight line between two targets).
- ``joint_margin_deg``: targets within this margin of a joint range are clamped.
- ``skip_tolerance_rad``: a joint target this close to the previous one is skipped.
- ``orientation_scale``: scale of relative orientation (1 = unscaled).
- ``singular_leaving_multiplier``: when the motion leaves a singular region, the arm's
  singularity thresholds (``[arm] singular_slow_cond`` / ``singular_halt_cond``) are
  multiplied by this (MoveIt Servo's ``leaving_singularity_threshold_multiplier``, 2.0).
- ``stack_size``: capacity of the pose stack (the FIFO of time-stamped samples).
- ``[teleop.calibration.<opto|fob|souris>]``: ``xyz_m`` and ``rpy_rad`` of the tracker's
  frame in the robot's World frame (the original's ``rx90RTLtoSNA``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rx90tui.errors import ConfigError
from rx90tui.settings_util import check_unknown, parse_table, setting, vector

SITE_KEYS = ("opto", "fob", "souris")


@dataclass(frozen=True)
class Calibration:
    """Tracker frame in the robot's World frame: translation (m) and RPY (rad)."""

    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _calibration(key: str, value: Any, source: str | None) -> dict[str, Calibration]:
    """``[teleop.calibration.<site>]`` tables: ``xyz_m`` and ``rpy_rad`` of each tracker."""
    if not isinstance(value, dict):
        raise ConfigError(key, "must be a table of sites", source)
    check_unknown(key, value, set(SITE_KEYS), source)
    cal = {s: Calibration() for s in SITE_KEYS}
    for site, entry in value.items():
        ks = f"{key}.{site}"
        if not isinstance(entry, dict):
            raise ConfigError(ks, "must be a table with xyz_m and rpy_rad", source)
        check_unknown(ks, entry, {"xyz_m", "rpy_rad"}, source)
        cal[site] = Calibration(
            vector(f"{ks}.xyz_m", entry.get("xyz_m", [0, 0, 0]), source, 3),
            vector(f"{ks}.rpy_rad", entry.get("rpy_rad", [0, 0, 0]), source, 3),
        )
    return cal


@dataclass(frozen=True)
class TeleopSettings:
    watchdog_s: float = setting(0.1, lo=0.005, hi=10.0, doc="no sample this long: hold (s)")
    #: A connected master site silent this long is shown as off (its ``*_Stat`` 0) until its
    #: next sample: an unplugged tracker behind a live connection (issue 18).
    site_timeout_s: float = setting(
        1.0, lo=0.05, hi=60.0, doc="a connected site silent this long: its *_Stat goes 0 (s)"
    )
    jump_max_m: float = setting(0.05, lo=0.0001, hi=2.0, doc="a larger tool jump is not followed")
    jump_max_deg: float = setting(30.0, lo=0.1, hi=180.0, doc="a larger tool turn: not followed")
    joint_jump_max_deg: float = setting(
        30.0, lo=0.1, hi=180.0, doc="a joint solution this far from the last: not followed"
    )
    workspace_min_m: tuple[float, float, float] = setting(
        (-0.95, -0.95, -0.30), doc="the flange's box in World, its lower corner (m)"
    )
    workspace_max_m: tuple[float, float, float] = setting(
        (0.95, 0.95, 0.95), doc="the box's upper corner (m)"
    )
    floor_z_m: float = setting(-0.35, lo=-2.0, hi=2.0, doc="the flange never goes below (m)")
    workspace_guard_m: float = setting(0.01, lo=0.0, hi=0.2, doc="targets clamped this inside")
    joint_margin_deg: float = setting(5.0, lo=0.0, hi=45.0, doc="targets kept this inside ranges")
    skip_tolerance_rad: float = setting(1e-6, lo=0.0, hi=0.01, doc="a closer target is skipped")
    orientation_scale: float = setting(1.0, lo=0.0, hi=10.0, doc="relative orientation's scale")
    singular_leaving_multiplier: float = setting(
        2.0, lo=1.0, hi=10.0, doc="singularity thresholds × this when leaving one (MoveIt)"
    )
    stack_size: int = setting(20_000, lo=16, hi=10_000_000, doc="the pose stack's capacity")
    #: A site position farther than this on any axis (m, the site's frame) is bad input:
    #: no tracker measures 10 m, and 1e308 overflowed the calibration transform (issue 18).
    site_position_max_m: float = setting(
        10.0, lo=0.1, hi=1000.0, doc="a site position beyond this on any axis is bad input (m)"
    )
    calibration: dict[str, Calibration] = setting(
        default_factory=lambda: {k: Calibration() for k in SITE_KEYS},
        check=_calibration,
        doc="each tracker's frame in World",
    )

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> TeleopSettings:
        settings = parse_table(cls, "teleop", table, source)
        for i, (lo, hi) in enumerate(
            zip(settings.workspace_min_m, settings.workspace_max_m, strict=True)
        ):
            if lo >= hi:
                raise ConfigError(
                    f"teleop.workspace_min_m[{i}]", "must be below workspace_max_m", source
                )
        return settings

    def to_mapping(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "calibration"}
        out["calibration"] = {
            s: {"xyz_m": list(c.xyz_m), "rpy_rad": list(c.rpy_rad)}
            for s, c in self.calibration.items()
        }
        return out
