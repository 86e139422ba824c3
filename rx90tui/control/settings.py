"""``[control]``: the local control socket that ``rx90tui attach`` connects to."""

from __future__ import annotations

import grp
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from rx90tui.errors import ConfigError
from rx90tui.settings_util import boolean, check_unknown, integer

SOCKET_NAME = "control.sock"
#: A UNIX socket's path is limited by ``sockaddr_un.sun_path`` (108 bytes on Linux, with the
#: terminating NUL).
MAX_SOCKET_PATH = 107


def default_socket_path() -> Path:
    """``$XDG_RUNTIME_DIR/rx90tui/control.sock`` (a per-user directory only its owner can
    enter, emptied at log-out), else the data directory ``$XDG_DATA_HOME/rx90tui`` (default
    ``~/.local/share/rx90tui``): the XDG Base Directory specification's places."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime:
        return Path(runtime) / "rx90tui" / SOCKET_NAME
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data) / "rx90tui" / SOCKET_NAME


def _check_group(key: str, name: str, source: str | None) -> None:
    """The group must exist here, before anything starts (it used to be found missing once
    the daemon had bound its ports)."""
    try:
        grp.getgrnam(name)
    except KeyError:
        raise ConfigError(
            key, f"no group {name!r} on this machine (see getent group)", source
        ) from None


@dataclass(frozen=True)
class ControlSettings:
    """The control socket: ``enabled``; ``socket`` (``""``: :func:`default_socket_path`);
    ``group`` (``""``: the socket is the owner's only, mode 0600; a group name: mode 0660 and
    that group); ``max_clients`` read-write consoles at once; ``max_observers`` read-only
    consoles (observers, the browser's viewers among them) at once, counted apart: observers
    can never take an operator's slot, so STOP stays reachable from an attached console;
    ``client_buffer_bytes``: a console with more unsent data than this is dropped (it never
    slows the daemon)."""

    enabled: bool = True
    socket: str = ""
    group: str = ""
    max_clients: int = 8
    max_observers: int = 4
    client_buffer_bytes: int = 1024 * 1024

    def socket_path(self) -> Path:
        return Path(self.socket).expanduser() if self.socket else default_socket_path()

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> ControlSettings:
        check_unknown("control", table, set(cls.__dataclass_fields__), source)
        kw: dict[str, Any] = {}
        for key, value in table.items():
            k = f"control.{key}"
            if key == "enabled":
                kw[key] = boolean(k, value, source)
            elif key in ("socket", "group"):
                if not isinstance(value, str):
                    raise ConfigError(k, f"must be a string, got {value!r}", source)
                if key == "socket" and len(os.fsencode(value)) > MAX_SOCKET_PATH:
                    raise ConfigError(k, f"longer than {MAX_SOCKET_PATH} bytes", source)
                if key == "group" and value:
                    _check_group(k, value, source)
                kw[key] = value
            elif key == "max_clients":
                kw[key] = integer(k, value, source, 1, 256)
            elif key == "max_observers":
                kw[key] = integer(k, value, source, 0, 256)
            elif key == "client_buffer_bytes":
                kw[key] = integer(k, value, source, 16 * 1024, 1 << 30)
        return cls(**kw)

    def to_mapping(self) -> dict[str, Any]:
        return asdict(self)
