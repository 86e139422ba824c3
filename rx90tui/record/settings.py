"""``[record]``: session recording settings (see ``rx90tui.record``); ``[foxglove]``: the live
Foxglove view's (see ``rx90tui.record.live``)."""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from rx90tui.core.platforms import validate_host, validate_port
from rx90tui.errors import ConfigError
from rx90tui.settings_util import boolean, check_unknown, integer, real


def default_sessions_dir() -> Path:
    """``$STATE_DIRECTORY`` when systemd gives the service one (``StateDirectory=rx90tui``:
    ``/var/lib/rx90tui``), else the XDG data directory ``$XDG_DATA_HOME/rx90tui/sessions``
    (default ``~/.local/share/rx90tui/sessions``)."""
    state = os.environ.get("STATE_DIRECTORY", "").split(":")[0]
    if state:
        return Path(state).absolute()
    data = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(data).absolute() / "rx90tui" / "sessions"


@dataclass(frozen=True)
class RecordSettings:
    """How session files are written.

    ``queue_events``: capacity of the writer's queue (several seconds at the highest rates);
    ``flush_interval_s``: the file is flushed at least this often (and on every safety event);
    ``rotate_bytes``: a session file larger than this is closed and continued in the next part
    (``FILE``, ``FILE.1``, …); 0 disables rotation; ``compress_rotated``: gzip closed parts;
    ``directory``: where a recording started from a console goes when its name is not an
    absolute path (``""``: :func:`default_sessions_dir`).
    """

    queue_events: int = 200_000
    flush_interval_s: float = 0.1
    rotate_bytes: int = 512 * 1024 * 1024
    compress_rotated: bool = True
    directory: str = ""

    def sessions_dir(self) -> Path:
        """The directory of the session files (absolute)."""
        if self.directory:
            return Path(self.directory).expanduser().absolute()
        return default_sessions_dir()

    def session_path(self, name: str | Path) -> Path:
        """Where the session file ``name`` is: itself if absolute, else in :meth:`sessions_dir`
        (a recording never lands in whatever the daemon's working directory happens to be:
        a git checkout, or ``/`` under systemd)."""
        path = Path(name).expanduser()
        return path if path.is_absolute() else self.sessions_dir() / path

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> RecordSettings:
        check_unknown("record", table, set(cls.__dataclass_fields__), source)
        kw: dict[str, Any] = {}
        for key, value in table.items():
            k = f"record.{key}"
            if key == "queue_events":
                kw[key] = integer(k, value, source, 1000, 10_000_000)
            elif key == "flush_interval_s":
                kw[key] = real(k, value, source, 0.001, 0.1)
            elif key == "rotate_bytes":
                kw[key] = integer(k, value, source, 0, 1 << 40)
            elif key == "compress_rotated":
                kw[key] = boolean(k, value, source)
            elif key == "directory":
                if not isinstance(value, str):
                    raise ConfigError(k, f"must be a string (a directory), got {value!r}", source)
                kw[key] = value
        return cls(**kw)

    def to_mapping(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class LiveSettings:
    """``[foxglove]``: the live view's server address, and its rate (Hz) for the high-rate
    topics (joints, frames, samples); ``buffer_events``: low-rate events held for the
    publisher at most (beyond: dropped and counted)."""

    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = 8765
    rate_hz: float = 20.0
    buffer_events: int = 50_000

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> LiveSettings:
        check_unknown("foxglove", table, set(cls.__dataclass_fields__), source)
        kw: dict[str, Any] = {}
        for key, value in table.items():
            k = f"foxglove.{key}"
            try:
                if key == "enabled":
                    kw[key] = boolean(k, value, source)
                elif key == "host":
                    kw[key] = validate_host(value, "host")
                elif key == "port":
                    kw[key] = validate_port(value, "port", any_port=True)
                elif key == "rate_hz":
                    kw[key] = real(k, value, source, 0.1, 200.0)
                elif key == "buffer_events":
                    kw[key] = integer(k, value, source, 100, 10_000_000)
            except ValueError as exc:
                raise ConfigError(k, str(exc), source) from None
        return cls(**kw)

    def to_mapping(self) -> dict[str, Any]:
        return asdict(self)
