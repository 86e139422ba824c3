"""The arm's configuration: joint convention, joint ranges, motion limits, tool, start pose.

Every value here comes from the `[arm]` table of the configuration file (all keys optional).
Angles are in the **user joint convention** (the Stäubli V+ controller's by default), in which
READY, the arm straight up, is (0°, −90°, 90°, 0°, 0°, 0°). The kinematic model's own angles
(zero = straight up) relate to it by

    q_model = joint_sign * q_user + joint_offset

Keys carry their unit in their name (`joint_min_deg`, `vmax_deg_s`, `tool_xyz_m` …). The
defaults and their sources are listed in docs/motion.md, "The arm".
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from importlib import resources
from typing import Any

import numpy as np

from rx90tui.arm.trajectory import RUCKIG_MAX_DURATION_S
from rx90tui.errors import ConfigError
from rx90tui.settings_util import parse_values, setting, vector

N_JOINTS = 6


def packaged_urdf_path() -> pathlib.Path:
    """Path of the RX90 URDF shipped inside the package (rx90tui/data/rx90.urdf)."""
    return pathlib.Path(str(resources.files("rx90tui") / "data" / "rx90.urdf"))


# Maximum joint speeds found for the RX90 (deg/s), from one weak source
# (dimpap5555/Staubli-RX90L-Simulator, rx90l.py): the defaults use half of them.
RX90_VMAX_UNCERTAIN_DEG_S = (356.0, 356.0, 296.0, 409.0, 480.0, 1125.0)
_DEFAULT_VMAX_DEG_S = tuple(v / 2.0 for v in RX90_VMAX_UNCERTAIN_DEG_S)
# No published RX90 accelerations or jerks were found. These reach the default speed in
# 0.5 s and the default acceleration in 0.2 s: gentle, for an arm following a human hand.
_DEFAULT_AMAX_DEG_S2 = tuple(v / 0.5 for v in _DEFAULT_VMAX_DEG_S)
_DEFAULT_JMAX_DEG_S3 = tuple(a / 0.2 for a in _DEFAULT_AMAX_DEG_S2)


def _urdf_path(key: str, value: Any, source: str | None) -> pathlib.Path:
    if not isinstance(value, str | pathlib.Path) or str(value) == "":
        raise ConfigError(key, f"must be a file path, got {value!r}", source)
    return pathlib.Path(value)


def _joint_signs(key: str, value: Any, source: str | None) -> tuple[int, ...]:
    if not isinstance(value, list | tuple) or len(value) != N_JOINTS:
        raise ConfigError(key, f"must be a list of 6 signs (1 or -1), got {value!r}", source)
    for item in value:
        if isinstance(item, bool) or item not in (1, -1):
            raise ConfigError(key, f"each sign must be 1 or -1, got {item!r}", source)
    return tuple(int(item) for item in value)


def _six(key: str, value: Any, source: str | None) -> tuple[float, ...]:
    """One number per joint."""
    return vector(key, value, source, N_JOINTS)


def _radians(name: str, doc: str) -> Any:
    """A read-only view of the degrees field ``name`` in radians, a fresh numpy array."""
    return property(lambda self: np.radians(getattr(self, name)), doc=doc)


@dataclass(frozen=True)
class ArmSettings:
    """The arm's configuration (the `[arm]` table). Angles in the user joint convention.

    Each key is declared once with its unit and doc; the bounds that depend on other keys
    (min below max, the start pose in range, halt above slow) are checked by :func:`_validate`,
    also for settings built in code."""

    urdf_path: pathlib.Path = setting(
        default_factory=packaged_urdf_path,
        check=_urdf_path,
        doc="the arm's URDF (relative: to the configuration file's directory)",
    )
    joint_offset_deg: tuple[float, ...] = setting(
        (0.0, 90.0, -90.0, 0.0, 0.0, 0.0),
        check=_six,
        doc="q_model = joint_sign · q_user + joint_offset (deg)",
    )
    joint_sign: tuple[int, ...] = setting(
        (1, 1, 1, 1, 1, 1), check=_joint_signs, doc="each joint's sign, 1 or -1"
    )
    # The RX90B ranges J2 ±137.5°, J3 ±142.5° are about the straight-up arm (the catalogue's
    # model zero), not about V+ zero: a real V+ reading shows J3 = 143.465° (docs/motion.md, "The arm").
    joint_min_deg: tuple[float, ...] = setting(
        (-160.0, -227.5, -52.5, -270.0, -105.0, -270.0), check=_six, doc="joint ranges' low (deg)"
    )
    joint_max_deg: tuple[float, ...] = setting(
        (160.0, 47.5, 232.5, 270.0, 120.0, 270.0), check=_six, doc="joint ranges' high (deg)"
    )
    vmax_deg_s: tuple[float, ...] = setting(
        _DEFAULT_VMAX_DEG_S, check=_six, doc="joint speed limits, positive (deg/s)"
    )
    amax_deg_s2: tuple[float, ...] = setting(
        _DEFAULT_AMAX_DEG_S2, check=_six, doc="joint acceleration limits, positive (deg/s²)"
    )
    jmax_deg_s3: tuple[float, ...] = setting(
        _DEFAULT_JMAX_DEG_S3, check=_six, doc="joint jerk limits, positive (deg/s³)"
    )
    start_pose_deg: tuple[float, ...] = setting(
        (0.0, -60.0, 135.0, 0.0, 60.0, 0.0),
        check=_six,
        doc="the simulated arm's start pose, within the ranges (deg)",
    )
    tool_xyz_m: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), doc="the tool point in the flange frame (m)"
    )
    tool_rpy_rad: tuple[float, float, float] = setting(
        (0.0, 0.0, 0.0), doc="the tool frame's roll, pitch, yaw in the flange frame (rad)"
    )
    control_period_s: float = setting(0.004, doc="the control cycle, in (0, 1] s")
    control_rt_priority: int = setting(
        0,
        doc=(
            "the control thread's real-time priority: 0 the normal scheduler, 1..99 "
            "SCHED_FIFO at that priority (needs CAP_SYS_NICE or an rtprio limit; refused: "
            "one warning, normal scheduling)"
        ),
    )
    singular_slow_cond: float = setting(
        17.0, doc="slow down above this Jacobian condition number (>= 1)"
    )
    singular_halt_cond: float = setting(
        30.0, doc="halt above this condition number (above singular_slow_cond)"
    )
    wrist_singular_deg: float = setting(
        1.0, doc="J5 this near 0 is the wrist singularity, in [0, 90) deg"
    )
    # The longest move order accepted, s: a `tps` above it, or a move that would take longer
    # (a line slowed by the limits), is refused. The slowest joint move with the default
    # limits — every joint across its whole range — takes 3.3 s, so 120 s leaves room for
    # deliberately slow moves and narrowed limits, while a `tps` typed in milliseconds (1000
    # for one second) is refused instead of tying the arm up for a quarter of an hour. At most
    # Ruckig's own limit, 7600 s.
    max_move_duration_s: float = setting(
        120.0, doc="the longest move order accepted, in (0, 7600] s (Ruckig's limit)"
    )

    def __post_init__(self) -> None:
        _validate(self, source=None)

    # Radian views, as numpy arrays (fresh copies: callers may modify them).
    q_min_rad = _radians("joint_min_deg", "Lower joint bounds, rad, user convention.")
    q_max_rad = _radians("joint_max_deg", "Upper joint bounds, rad, user convention.")
    vmax_rad_s = _radians("vmax_deg_s", "Joint speed limits, rad/s.")
    amax_rad_s2 = _radians("amax_deg_s2", "Joint acceleration limits, rad/s².")
    jmax_rad_s3 = _radians("jmax_deg_s3", "Joint jerk limits, rad/s³.")
    start_pose_rad = _radians(
        "start_pose_deg", "Start pose of the simulated arm, rad, user convention."
    )
    joint_offset_rad = _radians(
        "joint_offset_deg",
        "Per-joint offset of the convention (q_model = sign * q_user + offset), rad.",
    )

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> ArmSettings:
        """Build settings from a parsed `[arm]` TOML table; every key is optional.

        A relative `urdf_path` is taken relative to the directory of `source` (the
        configuration file) when given. Raises ConfigError(key="arm.<key>") on an unknown key,
        a wrong type or length, a non-finite number, min >= max, a non-positive limit, …
        """
        if not isinstance(table, Mapping):
            raise ConfigError("arm", "must be a table", source)
        values = parse_values(cls, "arm", table, source)
        if "urdf_path" in values and source is not None and not values["urdf_path"].is_absolute():
            values["urdf_path"] = pathlib.Path(source).parent / values["urdf_path"]
        try:
            return cls(**values)
        except ConfigError as error:  # name the file in the relational checks too
            raise ConfigError(error.key, error.problem, source) from None

    def to_mapping(self) -> dict[str, Any]:
        """The settings as a TOML-able `[arm]` table (lists, floats, ints, str)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, pathlib.Path):
                out[f.name] = str(value)
            elif isinstance(value, tuple):
                out[f.name] = list(value)
            else:
                out[f.name] = value
        return out


#: The per-joint and 3D vectors, for the checks of settings built in code.
_VECTOR6 = tuple(f.name for f in fields(ArmSettings) if f.metadata.get("check") is _six)
_VECTOR3 = ("tool_xyz_m", "tool_rpy_rad")


def _validate(s: ArmSettings, source: str | None) -> None:
    """Check the relations between values (types were checked when parsing)."""

    def fail(key: str, problem: str) -> None:
        raise ConfigError(f"arm.{key}", problem, source)

    for key in (*_VECTOR6, "joint_sign"):
        value = getattr(s, key)
        if len(value) != N_JOINTS or not all(math.isfinite(v) for v in value):
            fail(key, f"must be 6 finite numbers, got {value!r}")
    for key in _VECTOR3:
        value = getattr(s, key)
        if len(value) != 3 or not all(math.isfinite(v) for v in value):
            fail(key, f"must be 3 finite numbers, got {value!r}")
    if any(sign not in (1, -1) for sign in s.joint_sign):
        fail("joint_sign", f"each sign must be 1 or -1, got {s.joint_sign!r}")
    for j, (lo, hi) in enumerate(zip(s.joint_min_deg, s.joint_max_deg, strict=True), start=1):
        if lo >= hi:
            fail("joint_min_deg", f"J{j}: minimum {lo}° is not below maximum {hi}°")
    for key in ("vmax_deg_s", "amax_deg_s2", "jmax_deg_s3"):
        for j, v in enumerate(getattr(s, key), start=1):
            if v <= 0.0:
                fail(key, f"J{j}: must be positive, got {v}")
    for j, (q, lo, hi) in enumerate(
        zip(s.start_pose_deg, s.joint_min_deg, s.joint_max_deg, strict=True), start=1
    ):
        if not lo <= q <= hi:
            fail("start_pose_deg", f"J{j} = {q}° is outside the joint range [{lo}°, {hi}°]")
    if not 0.0 < s.control_period_s <= 1.0:
        fail("control_period_s", f"must be in (0, 1] s, got {s.control_period_s}")
    if not 0 <= s.control_rt_priority <= 99:
        fail("control_rt_priority", f"must be 0 (off) or 1..99, got {s.control_rt_priority}")
    if s.singular_slow_cond < 1.0:
        fail("singular_slow_cond", f"a condition number is >= 1, got {s.singular_slow_cond}")
    if s.singular_halt_cond <= s.singular_slow_cond:
        fail(
            "singular_halt_cond",
            f"must exceed singular_slow_cond ({s.singular_slow_cond}), got {s.singular_halt_cond}",
        )
    if not 0.0 <= s.wrist_singular_deg < 90.0:
        fail("wrist_singular_deg", f"must be in [0, 90) degrees, got {s.wrist_singular_deg}")
    if not 0.0 < s.max_move_duration_s <= RUCKIG_MAX_DURATION_S:
        fail(
            "max_move_duration_s",
            f"must be in (0, {RUCKIG_MAX_DURATION_S:g}] s (the planner's limit), "
            f"got {s.max_move_duration_s}",
        )
    if not s.urdf_path.is_file():
        fail("urdf_path", f"no such file: {s.urdf_path}")
