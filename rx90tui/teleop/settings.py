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
from dataclasses import dataclass, field
from typing import Any

from rx90tui.errors import ConfigError
from rx90tui.settings_util import check_unknown, integer, real, vector

SITE_KEYS = ("opto", "fob", "souris")


@dataclass(frozen=True)
class Calibration:
    """Tracker frame in the robot's World frame: translation (m) and RPY (rad)."""

    xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class TeleopSettings:
    watchdog_s: float = 0.1
    jump_max_m: float = 0.05
    jump_max_deg: float = 30.0
    joint_jump_max_deg: float = 30.0
    workspace_min_m: tuple[float, float, float] = (-0.95, -0.95, -0.30)
    workspace_max_m: tuple[float, float, float] = (0.95, 0.95, 0.95)
    floor_z_m: float = -0.35
    workspace_guard_m: float = 0.01
    joint_margin_deg: float = 5.0
    skip_tolerance_rad: float = 1e-6
    orientation_scale: float = 1.0
    singular_leaving_multiplier: float = 2.0
    stack_size: int = 20_000
    #: A site position farther than this on any axis (m, the site's frame) is bad input:
    #: no tracker measures 10 m, and 1e308 overflowed the calibration transform (issue 18).
    site_position_max_m: float = 10.0
    calibration: dict[str, Calibration] = field(
        default_factory=lambda: {k: Calibration() for k in SITE_KEYS}
    )

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> TeleopSettings:
        check_unknown("teleop", table, set(cls.__dataclass_fields__), source)
        kw: dict[str, Any] = {}
        for key, value in table.items():
            k = f"teleop.{key}"
            if key == "watchdog_s":
                kw[key] = real(k, value, source, 0.005, 10.0)
            elif key == "jump_max_m":
                kw[key] = real(k, value, source, 0.0001, 2.0)
            elif key in ("jump_max_deg", "joint_jump_max_deg"):
                kw[key] = real(k, value, source, 0.1, 180.0)
            elif key == "workspace_guard_m":
                kw[key] = real(k, value, source, 0.0, 0.2)
            elif key == "singular_leaving_multiplier":
                kw[key] = real(k, value, source, 1.0, 10.0)
            elif key in ("workspace_min_m", "workspace_max_m"):
                kw[key] = vector(k, value, source, 3)
            elif key == "floor_z_m":
                kw[key] = real(k, value, source, -2.0, 2.0)
            elif key == "joint_margin_deg":
                kw[key] = real(k, value, source, 0.0, 45.0)
            elif key == "skip_tolerance_rad":
                kw[key] = real(k, value, source, 0.0, 0.01)
            elif key == "orientation_scale":
                kw[key] = real(k, value, source, 0.0, 10.0)
            elif key == "stack_size":
                kw[key] = integer(k, value, source, 16, 10_000_000)
            elif key == "site_position_max_m":
                kw[key] = real(k, value, source, 0.1, 1000.0)
            elif key == "calibration":
                if not isinstance(value, dict):
                    raise ConfigError(k, "must be a table of sites", source)
                check_unknown(k, value, set(SITE_KEYS), source)
                cal = {s: Calibration() for s in SITE_KEYS}
                for site, entry in value.items():
                    ks = f"{k}.{site}"
                    if not isinstance(entry, dict):
                        raise ConfigError(ks, "must be a table with xyz_m and rpy_rad", source)
                    check_unknown(ks, entry, {"xyz_m", "rpy_rad"}, source)
                    cal[site] = Calibration(
                        vector(f"{ks}.xyz_m", entry.get("xyz_m", [0, 0, 0]), source, 3),
                        vector(f"{ks}.rpy_rad", entry.get("rpy_rad", [0, 0, 0]), source, 3),
                    )
                kw[key] = cal
        settings = cls(**kw)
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
