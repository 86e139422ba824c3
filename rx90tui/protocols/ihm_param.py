"""``IHM_Param``: the daemon's 19 global fields, in wire order (SPEC §2.1).

Fields 1-11 are *parameters* set by the IHM (or the console, or configuration); fields 12-19
are *states* the daemon owns and reports (``0`` off, ``1`` on, ``-1`` fault).

Names are kept exactly as the legacy protocol has them:

- ``IHM_Telem``: send joint telemetry to connected IHM clients.
- ``DREAMS_Telem``: send joint telemetry to DREAMS.
- ``SiteM``: selected master site (0 Optotrak, 1 Flock of Birds, 2 3D mouse, 3 the IHM).
- ``RobotRX90``: the robot task drives the arm; 0 = the arm holds still.
- ``IGRIP``: mirror joint motion to the IGRIP simulation host.
- ``ABS_POS`` / ``ABS_ORI``: tracker position / orientation map absolutely (1) or relative
  to the engagement reference (0).
- ``Susp``: teleoperation suspended (the clutch is open).
- ``ArtCart``: interpolation 0 joint space, 1 Cartesian straight line.
- ``CoefDem``: master-to-robot displacement scale ("coefficient de démultiplication").
- ``Retard``: artificial transmission delay in seconds on the master input.
- ``RX90_Stat`` … ``SockListen_Stat``: robot link, DREAMS client, IHM telemetry flowing,
  IGRIP mirror, Optotrak / Flock of Birds / 3D mouse connected, site listener running.

The table lives with the codecs because it *is* the wire format of the ``10`` line and of the
``1000`` reply: the P3 codec parses against it, and the shared state (``core/state.py``) keeps
its values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Kind = Literal["flag", "site", "real", "state"]


@dataclass(frozen=True)
class Field:
    """One ``IHM_Param`` field: its wire position (1-based), name, kind and meaning."""

    index: int
    name: str
    kind: Kind
    doc: str


FIELDS: tuple[Field, ...] = (
    Field(1, "IHM_Telem", "flag", "send joint telemetry to connected IHM clients"),
    Field(2, "DREAMS_Telem", "flag", "send joint telemetry to DREAMS"),
    Field(3, "SiteM", "site", "selected master site: 0 Optotrak, 1 FoB, 2 3D mouse, 3 IHM"),
    Field(4, "RobotRX90", "flag", "the robot task drives the arm (0: the arm holds)"),
    Field(5, "IGRIP", "flag", "mirror joint motion to the IGRIP simulation host"),
    Field(6, "ABS_POS", "flag", "1 absolute tool position, 0 relative to engagement"),
    Field(7, "ABS_ORI", "flag", "1 absolute tool orientation, 0 relative to engagement"),
    Field(8, "Susp", "flag", "teleoperation suspended (clutch open): the arm holds"),
    Field(9, "ArtCart", "flag", "interpolation: 0 joint space, 1 Cartesian straight line"),
    Field(10, "CoefDem", "real", "master-to-robot displacement scale factor"),
    Field(11, "Retard", "real", "artificial delay on master input, seconds"),
    Field(12, "RX90_Stat", "state", "robot link"),
    Field(13, "DREAMS_Stat", "state", "a DREAMS client is connected"),
    Field(14, "IHM_Telem_Stat", "state", "telemetry to the IHM is flowing"),
    Field(15, "IGRIP_Stat", "state", "the IGRIP mirror is connected"),
    Field(16, "Opto_Stat", "state", "the Optotrak master site is connected"),
    Field(17, "FoB_Stat", "state", "the Flock of Birds master site is connected"),
    Field(18, "Souris_Stat", "state", "the 3D mouse master site is connected"),
    Field(19, "SockListen_Stat", "state", "the master-site listening task is running"),
)

FIELD_BY_NAME: dict[str, Field] = {f.name: f for f in FIELDS}
PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in FIELDS[:11])
STATE_NAMES: tuple[str, ...] = tuple(f.name for f in FIELDS[11:])
FLAG_NAMES: tuple[str, ...] = tuple(f.name for f in FIELDS[:11] if f.kind == "flag")

SITE_NAMES: dict[int, str] = {0: "Optotrak", 1: "Flock of Birds", 2: "3D mouse", 3: "IHM"}
SITE_IHM = 3

#: Bounds on the two real parameters. ``CoefDem`` must be a positive scale; ``Retard`` is
#: bounded so that the delay line (the stack) stays bounded in memory.
COEFDEM_MIN, COEFDEM_MAX = 1e-3, 100.0
RETARD_MIN, RETARD_MAX = 0.0, 10.0


class ParamValueError(ValueError):
    """A value outside what its field allows."""


def validate_param(name: str, value: float | int) -> float | int:
    """Return ``value`` coerced to the field's type, or raise :class:`ParamValueError`.

    Flags take 0 or 1; ``SiteM`` 0..3; ``CoefDem`` a finite real in
    [``COEFDEM_MIN``, ``COEFDEM_MAX``]; ``Retard`` a finite real in [0, ``RETARD_MAX``] seconds.
    States are owned by the daemon and take -1, 0 or 1.
    """
    field = FIELD_BY_NAME.get(name)
    if field is None:
        raise ParamValueError(f"unknown field {name!r}")
    if field.kind in ("flag", "site", "state"):
        if isinstance(value, float):
            if not math.isfinite(value) or value != int(value):
                raise ParamValueError(f"{name} must be an integer, got {value!r}")
            value = int(value)
        if isinstance(value, bool):
            value = int(value)
        allowed = {"flag": (0, 1), "site": (0, 1, 2, 3), "state": (-1, 0, 1)}[field.kind]
        if value not in allowed:
            raise ParamValueError(f"{name} must be one of {allowed}, got {value}")
        return int(value)
    value = float(value)
    if not math.isfinite(value):
        raise ParamValueError(f"{name} must be finite, got {value!r}")
    lo, hi = (COEFDEM_MIN, COEFDEM_MAX) if name == "CoefDem" else (RETARD_MIN, RETARD_MAX)
    if not lo <= value <= hi:
        raise ParamValueError(f"{name} must be within [{lo:g}, {hi:g}], got {value:g}")
    return value


DEFAULT_PARAMS: dict[str, int | float] = {
    "IHM_Telem": 0,
    "DREAMS_Telem": 1,
    "SiteM": SITE_IHM,
    "RobotRX90": 1,
    "IGRIP": 0,
    "ABS_POS": 0,
    "ABS_ORI": 0,
    "Susp": 0,
    "ArtCart": 0,
    "CoefDem": 1.0,
    "Retard": 0.0,
}
