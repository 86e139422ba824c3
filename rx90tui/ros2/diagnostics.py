"""The statuses of ``/diagnostics`` as plain data, shared by the live node and the rosbag2
export: ``{"level", "name", "message", "values": [(key, value), …]}`` in the form of
``diagnostic_msgs/DiagnosticStatus`` (levels OK 0, WARN 1, ERROR 2; names "rx90tui: …", as
``diagnostic_updater`` names a node's tasks)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

OK, WARN, ERROR = 0, 1, 2
PARAMS = "rx90tui: IHM_Param"
HOLDS = "rx90tui: holds"
ROBOT_LINK = "rx90tui: robot link"
MASTER_SITE = "rx90tui: master site"
TELEOPERATION = "rx90tui: teleoperation"
COMMANDS = "rx90tui: ros2 commands"


def status(
    level: int, name: str, message: str, values: Iterable[tuple[str, str]] = ()
) -> dict[str, Any]:
    return {"level": level, "name": name, "message": message, "values": list(values)}


def params_status(fields: Mapping[str, int | float]) -> dict[str, Any]:
    """The ``IHM_Param`` fields (the 11 parameters and the 8 states), by their legacy names."""
    return status(OK, PARAMS, f"{len(fields)} fields", ((k, f"{v:g}") for k, v in fields.items()))


def holds_status(holds: Iterable[tuple[str, str, str]]) -> dict[str, Any]:
    """The active holds as (name, kind, reason): ERROR when one is latched, WARN when one is on."""
    holds = list(holds)
    level = ERROR if any(k == "latched" for _n, k, _r in holds) else WARN if holds else OK
    message = "; ".join(f"{n} ({k}): {r}" for n, k, r in holds) or "no hold"
    return status(level, HOLDS, message, ((n, f"{k}: {r}") for n, k, r in holds))


def robot_link_status(rx90_stat: int, robot_requested: float, detail: str = "") -> dict[str, Any]:
    """``RX90_Stat``: 1 on (OK), 0 off (WARN), -1 a fault (ERROR, with ``detail``)."""
    level, message = {1: (OK, "on"), 0: (WARN, "off")}.get(rx90_stat, (ERROR, detail or "fault"))
    return status(
        level,
        ROBOT_LINK,
        message,
        [("RX90_Stat", str(rx90_stat)), ("RobotRX90", f"{robot_requested:g}")],
    )


def teleop_status(state: str, detail: str) -> dict[str, Any]:
    level = WARN if state in ("holding", "halted") else OK
    message = f"{state}: {detail}" if detail else state
    return status(level, TELEOPERATION, message, [("status", state), ("detail", detail)])


__all__ = [
    "COMMANDS",
    "ERROR",
    "HOLDS",
    "MASTER_SITE",
    "OK",
    "PARAMS",
    "ROBOT_LINK",
    "TELEOPERATION",
    "WARN",
    "holds_status",
    "params_status",
    "robot_link_status",
    "status",
    "teleop_status",
]
