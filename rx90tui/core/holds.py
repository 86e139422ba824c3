"""Safety holds (SPEC §2.3): they belong to the daemon, not to a parameter.

*Transient* holds (the tracker went silent, a jump was rejected, a singularity or a joint bound
was reached) clear by themselves when their cause does, with re-engagement. *Latched* holds
(the console's terminal was lost, the robot link failed, the operator's stop) keep the arm
still until an operator clears them explicitly; no ``10`` line moves the arm while one is on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

HoldKind = Literal["transient", "latched"]

#: How a latched hold shows to a legacy IHM client, which cannot see holds (``[daemon]
#: hold_shows_as``): the ``RX90_Stat`` its ``1000`` reply carries while one is on.
#: ``"fault"`` -1: the arm cannot move, as when the robot link failed (the default);
#: ``"off"`` 0: as when the robot is not requested; ``"link"`` (None): the robot link's own
#: state, so the hold is invisible to legacy clients (the behaviour before this option).
HOLD_SHOWS_AS: dict[str, int | None] = {"fault": -1, "off": 0, "link": None}

# Well-known hold names.
OPERATOR_STOP = "operator_stop"
TERMINAL_LOST = "terminal_lost"
ROBOT_LINK = "robot_link"
WATCHDOG = "watchdog"
JUMP = "jump"
SINGULARITY = "singularity"
WORKSPACE = "workspace"
COLLISION = "collision"  # teleoperation at the stop distance from the scene or the arm itself
SHUTDOWN = "shutdown"

#: Latched holds that no operator's clear lifts: the daemon is stopping for good.
PERMANENT = frozenset({SHUTDOWN})


@dataclass(frozen=True)
class Hold:
    """One active hold: its name, kind, human-readable reason, who set it and when."""

    name: str
    kind: HoldKind
    reason: str
    source: str
    since: float


class Holds:
    """The set of active holds, by name."""

    def __init__(self) -> None:
        self._active: dict[str, Hold] = {}

    def add(self, hold: Hold) -> bool:
        """Add or refresh a hold; True if it was not active before."""
        new = hold.name not in self._active
        if new or self._active[hold.name].kind != hold.kind:
            self._active[hold.name] = hold
        return new

    def remove(self, name: str) -> Hold | None:
        return self._active.pop(name, None)

    def get(self, name: str) -> Hold | None:
        return self._active.get(name)

    @property
    def active(self) -> list[Hold]:
        return sorted(self._active.values(), key=lambda h: h.since)

    @property
    def latched(self) -> list[Hold]:
        return [h for h in self.active if h.kind == "latched"]

    @property
    def transient(self) -> list[Hold]:
        return [h for h in self.active if h.kind == "transient"]

    def __bool__(self) -> bool:
        return bool(self._active)
