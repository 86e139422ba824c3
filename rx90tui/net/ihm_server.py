"""The legacy IHM port (SPEC §3 P3; default 7031): any number of Java IHM clients at once.

``10`` sets parameters (per-connection rule of SPEC §2.3), ``100`` sets a platform address,
``1000`` asks for the states (one line in reply), ``10000`` is a move order. A bad line gets no
reply (legacy clients expect none): it is logged with its source, counted, shown to the
operator, and changes nothing. Telemetry lines go to every client while ``IHM_Telem`` is 1.

Three rules of ``[daemon]`` configuration apply here:

- ``remote_listen`` (default false): a ``100 3|4 …`` line may move the IHM or DREAMS listener
  only to a loopback address (127.x.x.x, ``localhost``); any other is refused like a bad line,
  with the reason. The console and the configuration file are not limited by it.
- ``first_line_keeps_clutch`` (default false): a connection's first ``10`` line never releases
  ``Susp`` (1 → 0) nor changes ``SiteM``; what it ignored is logged at WARNING (and so shown in
  the console's log). Off, the first line applies all eleven fields (SPEC §2.3).
- ``hold_shows_as`` (default ``"fault"``): the ``RX90_Stat`` a ``1000`` reply carries while a
  latched hold is on (:data:`~rx90tui.core.holds.HOLD_SHOWS_AS`), since a legacy client cannot
  see holds and would otherwise read a healthy arm while every move is refused.
"""

from __future__ import annotations

import asyncio
import functools
import logging
from collections.abc import Callable

from rx90tui.core.holds import HOLD_SHOWS_AS
from rx90tui.core.platforms import DREAMS, IHM, PLATFORM_NAMES, is_loopback_host
from rx90tui.core.state import DaemonState, changed_since_previous
from rx90tui.net.linereader import parsed_lines
from rx90tui.net.outbox import Outbox
from rx90tui.protocols.ihm_param import ParamValueError
from rx90tui.protocols.lines import MAX_LINE_BYTES
from rx90tui.protocols.p3_ihm import (
    AskStates,
    MoveOrder,
    SetParams,
    SetPlatform,
    format_states_reply,
    parse_ihm_line,
)

log = logging.getLogger("rx90tui.ihm")

MoveHandler = Callable[[MoveOrder, str], None]
PlatformHandler = Callable[[int, str], None]


class IhmServer:
    """Handles every IHM connection; the listening socket is a :class:`~rx90tui.net.server.Listener`."""

    def __init__(
        self,
        state: DaemonState,
        *,
        states_reply: str,
        buffer_limit: int,
        on_move: MoveHandler,
        on_platform: PlatformHandler,
        remote_listen: bool = False,
        first_line_keeps_clutch: bool = False,
        hold_shows_as: str = "fault",
    ) -> None:
        self.state = state
        self.states_reply = states_reply
        self.on_move = on_move
        self.on_platform = on_platform
        self.remote_listen = remote_listen
        self.first_line_keeps_clutch = first_line_keeps_clutch
        self.hold_rx90_stat = HOLD_SHOWS_AS[hold_shows_as]
        self.telemetry = Outbox("ihm", buffer_limit, log)

    def states_line(self) -> str:
        """The ``1000`` reply; ``RX90_Stat`` as ``hold_shows_as`` says while a hold is latched."""
        every = self.states_reply == "all"
        values = list(self.state.values() if every else self.state.states())
        if self.hold_rx90_stat is not None and self.state.latched:
            values[11 if every else 0] = self.hold_rx90_stat  # RX90_Stat: field 12
        return format_states_reply(values)

    def listen_refusal(self, cmd: SetPlatform) -> str | None:
        """Why a ``100`` line may not move a listener there (None: it may)."""
        if cmd.number not in (IHM, DREAMS) or self.remote_listen or is_loopback_host(cmd.host):
            return None
        return (
            f"a legacy line may move the {PLATFORM_NAMES[cmd.number]} listener only to a "
            f"loopback address (127.x.x.x, localhost), not {cmd.host}; "
            "[daemon] remote_listen = true allows it"
        )

    def keep_clutch(self, changes: dict[str, int | float], source: str) -> dict[str, int | float]:
        """``first_line_keeps_clutch``: drop a first line's release of ``Susp`` and its
        ``SiteM``, and log what was ignored."""
        kept = dict(changes)
        ignored = []
        if "SiteM" in kept and kept["SiteM"] != self.state["SiteM"]:
            ignored.append(f"SiteM={kept['SiteM']} (SiteM stays {self.state['SiteM']})")
        kept.pop("SiteM", None)
        if kept.get("Susp") == 0 and self.state["Susp"] == 1:
            ignored.append("Susp=0 (the clutch stays open: Susp stays 1)")
            del kept["Susp"]
        if ignored:
            log.warning(
                "%s: first 10 line: ignored %s (daemon.first_line_keeps_clutch)",
                source,
                ", ".join(ignored),
            )
        return kept

    async def handle(
        self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, peer: str
    ) -> None:
        source = f"ihm {peer}"
        client_id = self.state.add_client("ihm", peer)
        self.telemetry.add(client_id, peer, writer)
        previous: tuple | None = None
        try:
            reject = functools.partial(self.state.reject, "ihm", source)
            async for raw, cmd in parsed_lines(reader, parse_ihm_line, reject, MAX_LINE_BYTES):
                if isinstance(cmd, AskStates):
                    if writer.transport.get_write_buffer_size() > self.telemetry.limit_bytes:
                        # it asks and never reads the replies: bounded memory, drop it
                        log.warning("%s: dropped: stopped reading its replies", source)
                        writer.transport.abort()
                        break
                    writer.write(self.states_line().encode("ascii"))
                elif isinstance(cmd, SetParams):
                    changes = changed_since_previous(previous, cmd.values[:11])
                    if previous is None and self.first_line_keeps_clutch:
                        changes = self.keep_clutch(changes, source)
                    try:
                        self.state.set_params(changes, source)
                    except ParamValueError as exc:  # parse validated already; belt and braces
                        self.state.reject("ihm", source, str(exc), raw)
                        continue
                    previous = tuple(cmd.values[:11])
                elif isinstance(cmd, SetPlatform):
                    refusal = self.listen_refusal(cmd)
                    if refusal is not None:
                        self.state.reject("ihm", source, refusal, raw)
                        continue
                    try:
                        changed = self.state.set_platform(cmd.number, cmd.host, cmd.port, source)
                    except ValueError as exc:
                        self.state.reject("ihm", source, str(exc), raw)
                        continue
                    if changed:
                        self.on_platform(cmd.number, source)
                elif isinstance(cmd, MoveOrder):
                    self.on_move(cmd, source)
        finally:
            self.telemetry.remove(client_id)
            self.state.remove_client(client_id)
