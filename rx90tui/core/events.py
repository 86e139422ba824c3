"""The daemon's event bus: every change, decision and I/O fact, published once, typed.

Inputs (tracker lines, IHM lines, console actions) change the state; the state and the
pipeline publish facts here; front ends (the legacy IHM port, the console, the recorder, the
log) subscribe. Nothing reaches back up through the bus.

Each kind of fact is a frozen dataclass below — the schema is the dataclasses themselves. Its
class attribute ``kind`` is the name a recording gives it (``"param"``, ``"joints"``, …), and
each field's recorded name is its own unless the field says otherwise (``measured_rad`` is
recorded as ``measured``: the on-disk format predates the units in the names). A field that
defaults to None is left out of the recording while it is None. Serialising and reading back
is :mod:`rx90tui.record.format`'s job, in one place.

The bus delivers an :class:`Event` envelope: monotonic ``t`` and Unix ``wall`` (seconds), the
``source`` ("console", "ihm 127.0.0.1:40312", "teleop", "arm", …) and the typed ``payload``.
Subscriptions name payload classes (``bus.subscribe(cb, {ParamChanged, HoldChanged})``).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar

from rx90tui.clock import Clock

log = logging.getLogger("rx90tui.events")

#: The metadata key of a field whose recorded name differs from its attribute name.
RECORDED_AS = "recorded_as"


def _recorded_as(name: str, **kwargs: Any) -> Any:
    """A dataclass field recorded under ``name`` (the on-disk key) instead of its own name."""
    return field(metadata={RECORDED_AS: name}, **kwargs)


# -- the kinds -----------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class ParamChanged:
    """An ``IHM_Param`` parameter (fields 1-11) changed from ``old`` to ``new``."""

    kind: ClassVar[str] = "param"
    name: str
    old: int | float
    new: int | float


@dataclass(frozen=True, slots=True)
class StateChanged:
    """One of the eight states (fields 12-19, owned by the daemon) changed."""

    kind: ClassVar[str] = "state"
    name: str
    old: int
    new: int


@dataclass(frozen=True, slots=True)
class PlatformChanged:
    """Platform ``number`` (0-4, ``name`` such as ``Opto``) moved to ``host:port``."""

    kind: ClassVar[str] = "platform"
    number: int
    name: str
    host: str
    port: int
    old_host: str
    old_port: int


@dataclass(frozen=True, slots=True)
class HoldChanged:
    """A hold was set (``active``) or cleared; ``hold_kind`` is ``transient`` or ``latched``."""

    kind: ClassVar[str] = "hold"
    name: str
    hold_kind: str = _recorded_as("kind")
    reason: str
    active: bool


@dataclass(frozen=True, slots=True)
class TeleopStatusChanged:
    """The teleoperation status changed (see :class:`rx90tui.core.state.TeleopStatus`)."""

    kind: ClassVar[str] = "teleop"
    status: str
    detail: str


@dataclass(frozen=True, slots=True)
class SampleReceived:
    """A master-site pose line as received (``raw``, no terminator) and its parsed values.

    ``values``: site time (s), x y z (m), phi theta psi (rad), in the site's frame.
    """

    kind: ClassVar[str] = "sample"
    site: int
    raw: str
    values: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class LineRejected:
    """A bad input line (never applied): which ``protocol`` (p1/p3), why, its first bytes."""

    kind: ClassVar[str] = "rejected"
    protocol: str
    reason: str
    raw: str


@dataclass(frozen=True, slots=True)
class ConnectionChanged:
    """A connection of ``role`` (ihm/dreams/site/igrip) with ``peer`` went ``up`` or down."""

    kind: ClassVar[str] = "connection"
    role: str
    peer: str
    up: bool
    detail: str = ""


@dataclass(frozen=True, slots=True)
class OrderedMove:
    """A move order as received: ``move_type`` 0 (joints, rad) or 1 (pose: m, rad), six
    ``values`` and the requested ``duration_s`` (s)."""

    move_type: int = _recorded_as("kind")
    values: tuple[float, ...]
    duration_s: float


@dataclass(frozen=True, slots=True)
class MoveReported:
    """A move order's fate: ``outcome`` is rejected (with ``reason``), executed/slowed (with
    ``order`` and the plan), or finished/preempted/stopped (with the plan).

    The plan: ``move_id``, ``cartesian`` (a straight tool line), ``requested_duration_s`` and
    ``duration_s`` (s; longer when ``slowed`` to respect the limits), ``target_rad`` (the six
    joint targets) and a one-line ``description``.
    """

    kind: ClassVar[str] = "move"
    outcome: str
    order: OrderedMove | None = None
    reason: str | None = None
    move_id: int | None = None
    cartesian: bool | None = None
    requested_duration_s: float | None = None
    duration_s: float | None = None
    slowed: bool | None = None
    target_rad: tuple[float, ...] | None = _recorded_as("target", default=None)
    description: str | None = None


@dataclass(frozen=True, slots=True)
class JointsSampled:
    """The commanded and measured joints (rad, the configured convention) at telemetry tick
    ``tick_t_s`` (the daemon's monotonic clock, s)."""

    kind: ClassVar[str] = "joints"
    tick_t_s: float = _recorded_as("t")
    commanded_rad: tuple[float, ...] = _recorded_as("commanded")
    measured_rad: tuple[float, ...] = _recorded_as("measured")


@dataclass(frozen=True, slots=True)
class SafetyActed:
    """A safety rule acted (watchdog, jump, workspace, singularity, …)."""

    kind: ClassVar[str] = "safety"
    name: str
    detail: str = ""


@dataclass(frozen=True, slots=True)
class LogNoted:
    """Anything else worth a line: ``level`` is ``info``, ``warning`` or ``error``."""

    kind: ClassVar[str] = "log"
    level: str
    message: str


@dataclass(frozen=True, slots=True)
class RecorderReported:
    """Written by the recorder about itself (never published on the bus): ``event`` is
    ``stopped`` or ``overflow`` (then ``newly_dropped`` high-rate events were decimated);
    ``dropped`` counts decimated events by kind since the start."""

    kind: ClassVar[str] = "recorder"
    event: str
    events_written: int
    dropped: dict[str, int]
    queue_events: int
    newly_dropped: int | None = None


@dataclass(frozen=True, slots=True)
class UnknownEvent:
    """A recorded event this version cannot type (another kind, or data that does not fit):
    kept as read, so that it is still counted and written back unchanged."""

    kind: str
    data: dict[str, Any]


Payload = (
    ParamChanged
    | StateChanged
    | PlatformChanged
    | HoldChanged
    | TeleopStatusChanged
    | SampleReceived
    | LineRejected
    | ConnectionChanged
    | MoveReported
    | JointsSampled
    | SafetyActed
    | LogNoted
    | RecorderReported
    | UnknownEvent
)

#: Every typed kind, by its recorded name.
KINDS: dict[str, type] = {
    cls.kind: cls
    for cls in (
        ParamChanged,
        StateChanged,
        PlatformChanged,
        HoldChanged,
        TeleopStatusChanged,
        SampleReceived,
        LineRejected,
        ConnectionChanged,
        MoveReported,
        JointsSampled,
        SafetyActed,
        LogNoted,
        RecorderReported,
    )
}


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """How one field of a kind is recorded: attribute, recorded key, whether it is left out
    while None, the dataclass it holds (recorded as an object) and whether it is a tuple."""

    attr: str
    key: str
    optional: bool
    nested: type | None
    sequence: bool


@functools.cache
def schema(cls: type) -> tuple[FieldSpec, ...]:
    """The recorded fields of dataclass ``cls`` in order (computed once per class)."""
    hints = typing.get_type_hints(cls)
    specs = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if isinstance(hint, types.UnionType):  # ``X | None``: what it holds when not None
            others = [a for a in typing.get_args(hint) if a is not type(None)]
            hint = others[0] if len(others) == 1 else hint
        nested = hint if isinstance(hint, type) and dataclasses.is_dataclass(hint) else None
        specs.append(
            FieldSpec(
                attr=f.name,
                key=f.metadata.get(RECORDED_AS, f.name),
                optional=f.default is None,
                nested=nested,
                sequence=typing.get_origin(hint) is tuple,
            )
        )
    return tuple(specs)


@dataclass(frozen=True, slots=True)
class Event:
    """One fact (``payload``), when (monotonic ``t``, Unix ``wall``, seconds), who caused it."""

    t: float
    wall: float
    source: str
    payload: Payload

    @property
    def kind(self) -> str:
        """The payload's recorded kind name (``"param"``, ``"joints"``, …)."""
        return self.payload.kind


Subscriber = Callable[[Event], None]


class EventBus:
    """Synchronous publish/subscribe. Subscribers must be cheap and must not raise.

    A subscriber that raises is logged and kept: one broken front end must never stop the
    daemon or the others from seeing events. Subscribers are called in subscription order.
    """

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self._subscribers: list[tuple[Subscriber, frozenset[type] | None]] = []

    def subscribe(
        self, callback: Subscriber, kinds: Iterable[type] | None = None
    ) -> Callable[[], None]:
        """Call ``callback(event)`` for every event, or only those whose payload is one of the
        classes ``kinds``."""
        classes = frozenset(kinds or ())
        entry = (callback, classes or None)
        self._subscribers.append(entry)

        def unsubscribe() -> None:
            if entry in self._subscribers:
                self._subscribers.remove(entry)

        return unsubscribe

    def publish(self, payload: Payload, source: str, /) -> Event:
        """Deliver ``payload`` from ``source`` to the subscribers; return the envelope."""
        event = Event(self.clock.now(), self.clock.wall(), source, payload)
        cls = type(payload)
        for callback, classes in tuple(self._subscribers):
            if classes is not None and cls not in classes:
                continue
            try:
                callback(event)
            except Exception:  # a front end's bug must not stop the daemon
                log.exception("event subscriber %r failed on %s", callback, payload.kind)
        return event


__all__ = [
    "KINDS",
    "ConnectionChanged",
    "Event",
    "EventBus",
    "FieldSpec",
    "HoldChanged",
    "JointsSampled",
    "LineRejected",
    "LogNoted",
    "MoveReported",
    "OrderedMove",
    "ParamChanged",
    "Payload",
    "PlatformChanged",
    "RecorderReported",
    "SafetyActed",
    "SampleReceived",
    "StateChanged",
    "Subscriber",
    "TeleopStatusChanged",
    "UnknownEvent",
    "schema",
]
