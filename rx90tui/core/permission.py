"""The one rule "may the arm move now", for both ways it moves: a move order (the IHM is the
master site) and teleoperation (a tracker is). Every front end and the pipeline ask here; the
words are the operator's.

``why_not(state, by=…)`` returns None when the arm may move, else ``(status, reason)``:
``status`` is the teleoperation status it means (``idle``, ``holding``, ``suspended``,
``released``, ``stopping``), ``reason`` one line for the operator.
"""

from __future__ import annotations

from typing import Literal

from rx90tui.core.holds import SHUTDOWN
from rx90tui.core.state import DaemonState
from rx90tui.protocols.ihm_param import SITE_IHM

Mover = Literal["order", "teleop"]


def why_not(state: DaemonState, *, by: Mover, stopping: bool = False) -> tuple[str, str] | None:
    """Why ``by`` may not move the arm now (None: it may). ``stopping``: the daemon stops.

    A move order runs only while the IHM is the master site (SiteM = 3), the robot is
    requested (``RobotRX90`` = 1); teleoperation only while a tracker is the site (it still
    computes while ``RobotRX90`` = 0: the arm holds). Both: no latched hold, the clutch
    closed (``Susp`` = 0), the daemon not stopping.
    """
    if stopping or any(h.name == SHUTDOWN for h in state.holds.latched):
        return "stopping", "the daemon is stopping: the arm brakes to rest and nothing moves it"
    site = state["SiteM"]
    if by == "order" and site != SITE_IHM:
        return "idle", (
            f"move orders run only while the IHM is the master site (SiteM=3); SiteM is {site}"
        )
    if by == "teleop" and site == SITE_IHM:
        return "idle", "the IHM is the master site: only move orders move the arm"
    if state.latched:
        holds = ", ".join(f"{h.name}: {h.reason}" for h in state.holds.latched)
        return "holding", f"a latched hold is on ({holds}); clear it first"
    if by == "order" and state["RobotRX90"] != 1:
        return "released", "the robot is not requested (RobotRX90=0): the arm holds"
    if state["Susp"] == 1:
        return "suspended", "suspended (Susp=1): the clutch is open, the arm holds"
    return None
