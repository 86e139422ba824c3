"""The one rule for a platform's number and address (SPEC §2.2), at codec level.

Every path that sets a platform address — a legacy ``100 N Port AddIP`` line, the console's
Platforms panel, the shared state, the configuration file — checks it here, so a string one
of them accepts is accepted by all and a string one refuses is refused by all. This module is
a codec (below the state in the layering), so the P3 codec may use it;
:mod:`rx90tui.core.platforms` re-exports it for everything above.

The rule:

- platform number: one of the five the legacy system assigns, ``0`` Opto, ``1`` FoB,
  ``2`` Souris, ``3`` Ihm, ``4`` DREAMS (**Decision**: the original's table had room for ten,
  but nothing ever used 5..9 and no panel would show them, so they are refused);
- port: 1..65535 (a listening port from configuration may be 0: any free port);
- host: an IPv4 dotted quad, or an RFC 1123 host name (letters, digits and inner hyphens,
  labels separated by dots, no trailing dot), at most 29 characters (the original's
  ``char AddIP[30]``). A name of digits and dots only must be a valid IPv4 address without
  leading zeros (``010.0.0.1`` is octal to ``inet_aton``, decimal to others). No white space
  anywhere, nothing stripped, no IPv6 literal (the original had none).
"""

from __future__ import annotations

import ipaddress
import re

from rx90tui.protocols.errors import BadLine, show_token

OPTO, FOB, SOURIS, IHM, DREAMS = 0, 1, 2, 3, 4
#: The platforms the legacy system assigns, by number.
PLATFORM_NAMES: dict[int, str] = {
    OPTO: "Opto",
    FOB: "FoB",
    SOURIS: "Souris",
    IHM: "Ihm",
    DREAMS: "DREAMS",
}
#: Every platform number an address may be set for.
PLATFORM_NUMBERS = range(len(PLATFORM_NAMES))
#: The original kept ``char AddIP[30]``: 29 characters and the NUL.
MAX_HOST_CHARS = 29

_HOST_LABEL = re.compile(r"[A-Za-z0-9](?:[A-Za-z0-9-]*[A-Za-z0-9])?")
_NUMERIC_HOST = re.compile(r"[0-9.]+")


def validate_platform_number(number: object, label: str = "N") -> int:
    """Return ``number`` if it is one of the five platform numbers; raise :class:`BadLine`."""
    if isinstance(number, bool) or not isinstance(number, int):
        raise BadLine(f"{label} must be an integer, got {number!r}")
    if number not in PLATFORM_NUMBERS:
        names = ", ".join(f"{n} {name}" for n, name in PLATFORM_NAMES.items())
        raise BadLine(f"{label} must be one of 0..{PLATFORM_NUMBERS[-1]} ({names}), got {number}")
    return number


def validate_port(port: object, label: str = "Port", *, any_port: bool = False) -> int:
    """Return ``port`` if it is 1..65535 (0..65535 with ``any_port``); raise :class:`BadLine`."""
    if isinstance(port, bool) or not isinstance(port, int):
        raise BadLine(f"{label} must be an integer, got {port!r}")
    lo = 0 if any_port else 1
    if not lo <= port <= 65535:
        raise BadLine(f"{label} must be within {lo}..65535, got {port}")
    return port


def validate_host(host: object, label: str = "AddIP") -> str:
    """Return ``host`` if it is an IPv4 literal or an RFC 1123 host name of ≤ 29 characters.

    Raises :class:`BadLine` whose reason starts with ``label``.
    """
    if not isinstance(host, str):
        raise BadLine(f"{label} must be a string, got {host!r}")
    if not host:
        raise BadLine(f"{label} must not be empty")
    if len(host) > MAX_HOST_CHARS:
        raise BadLine(
            f"{label} must be at most {MAX_HOST_CHARS} characters (the original's char[30]), "
            f"got {len(host)}"
        )
    if _NUMERIC_HOST.fullmatch(host):
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            raise BadLine(f"{label} {show_token(host)} is not a valid IPv4 address") from None
        return host
    if not all(_HOST_LABEL.fullmatch(part) for part in host.split(".")):
        raise BadLine(
            f"{label} {show_token(host)} is not an IPv4 address nor a host name "
            "(letters, digits and inner hyphens, labels separated by dots)"
        )
    return host


def validate_address(
    host: object,
    port: object,
    *,
    any_port: bool = False,
    host_label: str = "AddIP",
    port_label: str = "Port",
) -> tuple[str, int]:
    """``(host, port)`` if both follow the rule (port first, as ``100 N Port AddIP`` reads).

    ``any_port`` admits port 0 (configuration of a listener only: any free port). Raises
    :class:`BadLine` naming the field with ``host_label`` / ``port_label``.
    """
    checked_port = validate_port(port, port_label, any_port=any_port)
    return validate_host(host, host_label), checked_port


def is_loopback_host(host: str) -> bool:
    """True if listening on ``host`` reaches this machine only (127.0.0.0/8 or ``localhost``).

    A host name other than ``localhost`` is not loopback: what it resolves to is not known
    here, and a listener moved by a legacy line must not end up on another interface.
    """
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.IPv4Address(host).is_loopback
    except ValueError:
        return False


def listen_addresses_clash(a: tuple[str, int], b: tuple[str, int]) -> bool:
    """True if two listening addresses ``(host, port)`` cannot both be bound.

    Same port (0, any free port, never clashes) and the same host (``localhost`` counts as
    ``127.0.0.1``), or either host the wildcard ``0.0.0.0`` (every interface). Other names
    are compared as written: what they resolve to is not known here.
    """
    (host_a, port_a), (host_b, port_b) = a, b
    if port_a == 0 or port_a != port_b:
        return False
    same = {"localhost": "127.0.0.1"}
    host_a, host_b = same.get(host_a.lower(), host_a), same.get(host_b.lower(), host_b)
    return host_a == host_b or "0.0.0.0" in (host_a, host_b)
