"""The daemon's log of its events: one line for each change, decision and connection.

A subscriber of the :class:`~rx90tui.core.events.EventBus` that writes to the
``rx90tui.events`` logger (what ``rx90tui daemon`` prints on stderr, what the console's Log
panel shows). Each line begins with who did it — the event's source (``ihm 127.0.0.1:40312``,
``site Opto 127.0.0.1:5001``, ``console``) — once: the logger's name says only that the line
is an event, never the source again.

Rejected lines are logged at most :data:`REJECT_LOG_BURST` a second per source (a flood must
not fill the disk with log); every one is still counted by the state and published on the bus.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from rx90tui.core.events import (
    ConnectionChanged,
    Event,
    EventBus,
    HoldChanged,
    LineRejected,
    MoveReported,
    ParamChanged,
    PlatformChanged,
    SafetyActed,
    StateChanged,
    TeleopStatusChanged,
)

#: Rejected lines logged per second and source (all are counted).
REJECT_LOG_BURST = 10
#: Sources whose rejection windows are remembered; past that the oldest are forgotten
#: (sources are connections: they come and go).
REJECT_SOURCES_KEPT = 256

LOGGED_KINDS = (
    ParamChanged,
    StateChanged,
    PlatformChanged,
    LineRejected,
    ConnectionChanged,
    HoldChanged,
    MoveReported,
    SafetyActed,
    TeleopStatusChanged,
)


class EventLog:
    """Formats the events of :data:`LOGGED_KINDS` as log lines on ``logger``."""

    def __init__(self, logger: logging.Logger | None = None) -> None:
        self.log = logger or logging.getLogger("rx90tui.events")
        # source -> [window start (s, the bus's monotonic clock), lines logged, suppressed]
        self._reject_window: dict[str, list[float]] = {}
        # the last safety event logged: the hold it sets says the same, and is not repeated
        self._last_safety: tuple[str, str] | None = None

    def attach(self, bus: EventBus) -> Callable[[], None]:
        """Subscribe to ``bus``; returns the unsubscribe function."""
        return bus.subscribe(self, LOGGED_KINDS)

    def __call__(self, event: Event) -> None:
        log, source = self.log, event.source
        said = self._last_safety
        if not isinstance(event.payload, HoldChanged | TeleopStatusChanged):
            self._last_safety = None
        match event.payload:
            case ParamChanged(name, old, new) | StateChanged(name, old, new):
                log.info("%s %s: %s -> %s", source, name, old, new)
            case PlatformChanged(number=number, name=name, host=host, port=port):
                log.info("%s platform %d (%s) -> %s:%s", source, number, name, host, port)
            case LineRejected() as rejected:
                self._rejected(event, rejected)
            case ConnectionChanged(up=up, detail=detail):
                # the source names the connection ("ihm 127.0.0.1:40312", "site Opto h:p"):
                # role and peer together would say "site" twice
                log.info(
                    "%s: %s%s", source, "connected" if up else "disconnected",
                    f" ({detail})" if detail else "",
                )  # fmt: skip
            case HoldChanged(name=name, hold_kind=kind, reason=reason, active=active):
                if active and said == (name, reason):
                    return  # the safety line just said it: one line an event (issue 18)
                log.warning(
                    "%s hold %s (%s): %s", "set" if active else "cleared", name, kind, reason
                )
            case TeleopStatusChanged(status, detail):
                if said is not None and detail == said[1]:
                    return  # the status the safety event set: said already
                log.info("teleoperation %s%s", status, f": {detail}" if detail else "")
            case SafetyActed(name, detail):
                log.warning("safety %s: %s", name, detail)
                self._last_safety = (name, detail)
            case MoveReported(outcome=outcome, description=description, reason=reason):
                log.info("%s move %s: %s", source, outcome, description or reason or "")

    def _rejected(self, event: Event, rejected: LineRejected) -> None:
        windows = self._reject_window
        if len(windows) > REJECT_SOURCES_KEPT:
            windows.clear()
        window = windows.setdefault(event.source, [event.t, 0, 0])
        if event.t - window[0] >= 1.0:
            if window[2]:
                self.log.warning(
                    "%s: %d more rejected lines not logged (see the counters)",
                    event.source,
                    window[2],
                )
            window[:] = [event.t, 0, 0]
        if window[1] < REJECT_LOG_BURST:
            window[1] += 1
            self.log.warning(
                "%s: rejected %s line %r: %s",
                event.source,
                rejected.protocol,
                rejected.raw,
                rejected.reason,
            )
        else:
            window[2] += 1


__all__ = ["EventLog", "LOGGED_KINDS", "REJECT_LOG_BURST"]
