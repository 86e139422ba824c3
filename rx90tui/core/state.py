"""The daemon's shared state: ``IHM_Param``, the platform table, the holds, the counters.

Every mutation goes through a method here, which validates first and applies all or nothing,
then publishes one event per change on the :class:`~rx90tui.core.events.EventBus` with its
source (``"console"``, ``"ihm 127.0.0.1:40312"``, ``"config"``, ``"daemon"``…). The state is
owned by the daemon's event loop: other threads (the console) change it through
``Daemon.call_soon`` and read it through snapshots.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace
from typing import Any

from rx90tui.core.events import (
    ConnectionChanged,
    EventBus,
    HoldChanged,
    LineRejected,
    ParamChanged,
    PlatformChanged,
    StateChanged,
    TeleopStatusChanged,
)
from rx90tui.core.holds import PERMANENT, Hold, HoldKind, Holds
from rx90tui.core.platforms import (
    DREAMS,
    IHM,
    PLATFORM_NAMES,
    PlatformTable,
    listen_addresses_clash,
    validate_address,
    validate_platform_number,
)
from rx90tui.protocols.ihm_param import (
    DEFAULT_PARAMS,
    FIELDS,
    PARAM_NAMES,
    STATE_NAMES,
    ParamValueError,
    validate_param,
)


@dataclass(frozen=True)
class ClientInfo:
    """A connected client of one of the daemon's servers."""

    role: str  # "ihm" | "dreams"
    peer: str
    since: float


@dataclass(frozen=True)
class TeleopStatus:
    """What teleoperation is doing, for every front end.

    ``status`` is one of ``idle`` (no tracker selected), ``waiting`` (for samples),
    ``engaged``, ``suspended``, ``holding`` (see ``detail``), ``joint_bound``, ``slowed``
    (singularity approach) or ``halted`` (singularity).
    """

    status: str = "idle"
    detail: str = ""
    #: Teleoperation holds (jump, singularity, watchdog…) that keep recurring, each within
    #: :data:`REPEAT_WINDOW_S` of the last (0 when they do not), and the first one's reason:
    #: the consoles show one steady ``HELD ×N`` instead of a flickering status. Counted here,
    #: on every status change, so that no console guesses from its 10 Hz view (issue 18).
    repeats: int = 0
    repeat_reason: str = ""


#: Teleoperation holds entered within this many seconds of the last one count as recurring;
#: a latched hold set or cleared (the operator's STOP, its clear) ends the count at once.
REPEAT_WINDOW_S = 3.0


class DaemonState:
    """The one place the 19 fields, the platform table and the holds live."""

    def __init__(self, bus: EventBus) -> None:
        self.bus = bus
        self.fields: dict[str, int | float] = dict(DEFAULT_PARAMS)
        self.fields.update({name: 0 for name in STATE_NAMES})
        self.platforms = PlatformTable()
        self.holds = Holds()
        self.rejected: Counter[str] = Counter()
        self.clients: dict[int, ClientInfo] = {}
        self.teleop = TeleopStatus()
        self._repeats = 0  # teleoperation holds recurring (see TeleopStatus.repeats)
        self._repeat_reason = ""
        self._last_hold_t: float | None = None
        self._client_ids = 0

    # -- reading -------------------------------------------------------------------------
    def __getitem__(self, name: str) -> int | float:
        return self.fields[name]

    def values(self) -> tuple[int | float, ...]:
        """All 19 fields in wire order (a consistent snapshot: the loop is single-threaded)."""
        return tuple(self.fields[f.name] for f in FIELDS)

    def states(self) -> tuple[int | float, ...]:
        return tuple(self.fields[name] for name in STATE_NAMES)

    def params(self) -> dict[str, int | float]:
        return {name: self.fields[name] for name in PARAM_NAMES}

    # -- parameters ----------------------------------------------------------------------
    def set_params(self, changes: dict[str, Any], source: str) -> dict[str, int | float]:
        """Validate every value, then apply them all; return those that actually changed.

        Raises :class:`ParamValueError` (and changes nothing) if any value is bad.
        """
        validated: dict[str, int | float] = {}
        for name, value in changes.items():
            if name not in PARAM_NAMES:
                raise ParamValueError(f"{name} is not a parameter (fields 1-11)")
            validated[name] = validate_param(name, value)
        changed: dict[str, int | float] = {}
        for name, value in validated.items():
            old = self.fields[name]
            if old != value:
                self.fields[name] = value
                changed[name] = value
                self.bus.publish(ParamChanged(name, old, value), source)
        return changed

    def set_state(self, name: str, value: int, source: str = "daemon") -> None:
        """Set one of the eight states (fields 12-19) the daemon owns."""
        if name not in STATE_NAMES:
            raise KeyError(name)
        value = int(validate_param(name, value))
        old = self.fields[name]
        if old != value:
            self.fields[name] = value
            self.bus.publish(StateChanged(name, old, value), source)

    # -- platforms -----------------------------------------------------------------------
    def set_platform(
        self, number: int, host: str, port: int, source: str, *, listen_any: bool = False
    ) -> bool:
        """Set a platform's address; True if it changed.

        Validates with the one address rule (:func:`~rx90tui.core.platforms.validate_address`)
        and raises ``ValueError`` (a ``BadLine``) saying why, changing nothing. ``listen_any``
        admits port 0 (from configuration only: listen on any free port).
        """
        number = validate_platform_number(number, "platform number")
        validate_address(host, port, any_port=listen_any, host_label="host", port_label="port")
        if number in (IHM, DREAMS):
            other = self.platforms[DREAMS if number == IHM else IHM]
            if listen_addresses_clash((host, port), (other.host, other.port)):
                raise ValueError(
                    f"{host}:{port} is where the {other.name} listener listens "
                    f"({other.host}:{other.port}); the {PLATFORM_NAMES[number]} listener "
                    "needs another port"
                )
        old = self.platforms[number]
        if (old.host, old.port) == (host, port):
            return False
        entry = self.platforms.set_address(number, host, port)
        self.bus.publish(
            PlatformChanged(number, entry.name, host, port, old.host, old.port), source
        )
        return True

    def set_platform_connected(self, number: int, connected: bool, message: str = "") -> None:
        self.platforms.set_connected(number, connected, message)

    # -- holds ---------------------------------------------------------------------------
    def add_hold(self, name: str, kind: HoldKind, reason: str, source: str = "daemon") -> None:
        hold = Hold(name, kind, reason, source, self.bus.clock.now())
        if self.holds.add(hold):
            if kind == "latched":
                self._end_repeats()  # an operator's stop is no recurring teleoperation hold
            self.bus.publish(HoldChanged(name, kind, reason, active=True), source)

    def clear_hold(self, name: str, source: str = "daemon") -> bool:
        hold = self.holds.remove(name)
        if hold is None:
            return False
        if hold.kind == "latched":
            self._end_repeats()  # the line changes at the clear, not a window later
        self.bus.publish(HoldChanged(name, hold.kind, hold.reason, active=False), source)
        return True

    def clear_latched(self, source: str) -> list[str]:
        """The operator's explicit clear: removes every latched hold but the permanent ones
        (:data:`~rx90tui.core.holds.PERMANENT`: the daemon is stopping)."""
        names = [h.name for h in self.holds.latched if h.name not in PERMANENT]
        for name in names:
            self.clear_hold(name, source)
        return names

    @property
    def latched(self) -> bool:
        return bool(self.holds.latched)

    # -- teleoperation status, clients, counters -----------------------------------------
    def set_teleop(self, status: str, detail: str = "", source: str = "teleop") -> None:
        old = self.teleop
        if (
            self._last_hold_t is None
            and status != "holding"
            and status == old.status
            and detail == old.detail
            and not old.repeats
        ):
            return  # the status on show, no hold to count: what follows would change nothing
        now = self.bus.clock.now()
        # a teleoperation hold, not the "holding" a latched hold causes
        own_hold = status == "holding" and not detail.startswith("latched hold")
        if own_hold and old.status != "holding":
            last = self._last_hold_t
            recent = last is not None and now - last <= REPEAT_WINDOW_S
            self._repeats = self._repeats + 1 if recent else 1
            if not recent:
                self._repeat_reason = detail
        if own_hold:
            self._last_hold_t = now
        elif self._last_hold_t is not None and now - self._last_hold_t > REPEAT_WINDOW_S:
            self._end_repeats()
        repeats = self._repeats if self._repeats > 1 else 0
        new = TeleopStatus(status, detail, repeats, self._repeat_reason if repeats else "")
        if new != old:
            self.teleop = new
            if (status, detail) != (old.status, old.detail):
                self.bus.publish(TeleopStatusChanged(status, detail), source)

    def _end_repeats(self) -> None:
        self._repeats = 0
        self._last_hold_t = None
        self._repeat_reason = ""
        if self.teleop.repeats:
            self.teleop = replace(self.teleop, repeats=0, repeat_reason="")

    def add_client(self, role: str, peer: str) -> int:
        self._client_ids += 1
        self.clients[self._client_ids] = ClientInfo(role, peer, self.bus.clock.now())
        self.bus.publish(ConnectionChanged(role, peer, up=True), f"{role} {peer}")
        return self._client_ids

    def remove_client(self, client_id: int, detail: str = "") -> None:
        info = self.clients.pop(client_id, None)
        if info is not None:
            self.bus.publish(
                ConnectionChanged(info.role, info.peer, up=False, detail=detail),
                f"{info.role} {info.peer}",
            )

    def clients_of(self, role: str) -> list[ClientInfo]:
        return [c for c in self.clients.values() if c.role == role]

    def reject(self, protocol: str, source: str, reason: str, raw: str | bytes) -> None:
        """Count, log (through the bus) and report a bad input line that changed nothing."""
        self.rejected[protocol] += 1
        if isinstance(raw, bytes):
            raw = raw[:200].decode("ascii", "backslashreplace")
        self.bus.publish(LineRejected(protocol, reason, raw[:200]), source)


def changed_since_previous(
    previous: tuple[int | float, ...] | None, values: tuple[int | float, ...]
) -> dict[str, int | float]:
    """SPEC §2.3: the fields of a ``10`` line that differ from that connection's previous one.

    A legacy client cannot read parameters back, so its ``10`` line would silently undo what
    another front end changed; only what *this* connection changed is applied. Its first
    ``10`` line (``previous`` is None) applies all eleven.
    """
    if previous is None:
        return dict(zip(PARAM_NAMES, values, strict=True))
    return {
        name: new
        for name, old, new in zip(PARAM_NAMES, previous, values, strict=True)
        if old != new
    }


__all__ = ["DaemonState", "ClientInfo", "TeleopStatus", "changed_since_previous"]
