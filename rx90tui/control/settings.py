"""``[control]``: the local control socket that ``rx90tui attach`` connects to."""

from __future__ import annotations

import grp
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from rx90tui.errors import ConfigError
from rx90tui.settings_util import parse_table, setting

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


def _check_group(key: str, name: Any, source: str | None) -> str:
    """The group must exist here, before anything starts (it used to be found missing once
    the daemon had bound its ports)."""
    if not isinstance(name, str):
        raise ConfigError(key, f"must be a string, got {name!r}", source)
    if name:
        try:
            grp.getgrnam(name)
        except KeyError:
            raise ConfigError(
                key, f"no group {name!r} on this machine (see getent group)", source
            ) from None
    return name


def _check_socket(key: str, value: Any, source: str | None) -> str:
    if not isinstance(value, str):
        raise ConfigError(key, f"must be a string, got {value!r}", source)
    if len(os.fsencode(value)) > MAX_SOCKET_PATH:
        raise ConfigError(key, f"longer than {MAX_SOCKET_PATH} bytes", source)
    return value


@dataclass(frozen=True)
class ControlSettings:
    """The control socket: ``enabled``; ``socket`` (``""``: :func:`default_socket_path`);
    ``group`` (``""``: the socket is the owner's only, mode 0600; a group name: mode 0660 and
    that group); ``max_clients`` read-write consoles at once; ``max_observers`` read-only
    consoles (observers, the browser's viewers among them) at once, counted apart: observers
    can never take an operator's slot, so STOP stays reachable from an attached console;
    ``client_buffer_bytes``: a console with more unsent data than this is dropped (it never
    slows the daemon)."""

    enabled: bool = setting(True, doc="serve the control socket (attached consoles, serve)")
    socket: str = setting("", check=_check_socket, doc='its path ("": the XDG runtime dir)')
    group: str = setting("", check=_check_group, doc='"": mode 0600; a group: 0660 and it')
    max_clients: int = setting(8, lo=1, hi=256, doc="read-write consoles at once")
    max_observers: int = setting(4, lo=0, hi=256, doc="read-only consoles at once, apart")
    client_buffer_bytes: int = setting(
        1024 * 1024, lo=16 * 1024, hi=1 << 30, doc="a console with more unsent is dropped"
    )

    def socket_path(self) -> Path:
        return Path(self.socket).expanduser() if self.socket else default_socket_path()

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> ControlSettings:
        return parse_table(cls, "control", table, source)

    def to_mapping(self) -> dict[str, Any]:
        return asdict(self)
