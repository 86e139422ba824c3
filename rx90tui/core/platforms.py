"""The platform table (SPEC §2.2): the single home of every address.

Platform numbers are those of the legacy protocol: ``Opto 0``, ``FoB 1``, ``Souris 2``,
``Ihm 3``, ``DREAMS 4``. For a master site (0-2) the address is where the daemon connects;
for ``Ihm`` and ``DREAMS`` it is where the daemon listens.

The one address rule (:func:`validate_address`, :func:`validate_platform_number`) lives at
codec level in :mod:`rx90tui.protocols.addresses`, so that the P3 codec can use it without
importing the core; it is re-exported here for the state, the console and the configuration.
The original's table had room for ten entries; only the five above were ever assigned, and
numbers 5..9 are refused everywhere (one rule: no entry exists that no panel shows).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, replace

from rx90tui.protocols.addresses import (
    DREAMS,
    FOB,
    IHM,
    MAX_HOST_CHARS,
    OPTO,
    PLATFORM_NAMES,
    PLATFORM_NUMBERS,
    SOURIS,
    is_loopback_host,
    listen_addresses_clash,
    validate_address,
    validate_host,
    validate_platform_number,
    validate_port,
)

#: Entries in the table: the five assigned platforms.
TABLE_SIZE = len(PLATFORM_NUMBERS)
#: configuration keys of the named platforms (``[platforms.<key>]``)
PLATFORM_KEYS: dict[str, int] = {
    "opto": OPTO,
    "fob": FOB,
    "souris": SOURIS,
    "ihm": IHM,
    "dreams": DREAMS,
}
#: the ``*_Stat`` state of each master site
SITE_STATE: dict[int, str] = {OPTO: "Opto_Stat", FOB: "FoB_Stat", SOURIS: "Souris_Stat"}


def age_text(seconds: float) -> str:
    """A site's silence (or a sample's age) as read at a glance: ``100 ms`` under a second,
    ``12.3 s`` after (the daemon's reasons and the consoles say it the same way)."""
    return f"{seconds * 1e3:.0f} ms" if seconds < 1.0 else f"{seconds:.1f} s"


@dataclass(frozen=True)
class Platform:
    """One entry: address (IP or host name), port, connected flag, last message."""

    number: int
    host: str = ""
    port: int = 0
    connected: bool = False
    last_message: str = ""

    @property
    def name(self) -> str:
        return PLATFORM_NAMES[self.number]

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"


class PlatformTable:
    """The five platform entries, indexed by their legacy number."""

    def __init__(self) -> None:
        self._entries = [Platform(n) for n in PLATFORM_NUMBERS]

    def __getitem__(self, number: int) -> Platform:
        return self._entries[number]

    def __iter__(self) -> Iterator[Platform]:
        return iter(self._entries)

    def set_address(self, number: int, host: str, port: int) -> Platform:
        self._entries[number] = replace(self._entries[number], host=host, port=port)
        return self._entries[number]

    def set_connected(self, number: int, connected: bool, message: str = "") -> Platform:
        self._entries[number] = replace(
            self._entries[number],
            connected=connected,
            last_message=message or self._entries[number].last_message,
        )
        return self._entries[number]

    def named(self) -> list[Platform]:
        """The five platforms the legacy system names, in number order (the whole table)."""
        return list(self._entries)


__all__ = [
    "DREAMS",
    "FOB",
    "IHM",
    "MAX_HOST_CHARS",
    "OPTO",
    "PLATFORM_KEYS",
    "PLATFORM_NAMES",
    "PLATFORM_NUMBERS",
    "SITE_STATE",
    "age_text",
    "SOURIS",
    "TABLE_SIZE",
    "Platform",
    "PlatformTable",
    "is_loopback_host",
    "listen_addresses_clash",
    "validate_address",
    "validate_host",
    "validate_platform_number",
    "validate_port",
]
