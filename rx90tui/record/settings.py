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
from rx90tui.settings_util import parse_table, setting, text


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

    queue_events: int = setting(
        200_000, lo=1000, hi=10_000_000, doc="the writer's queue, in events (seconds of them)"
    )
    flush_interval_s: float = setting(
        0.1, lo=0.001, hi=0.1, doc="flushed at least this often (s), and on every safety event"
    )
    rotate_bytes: int = setting(
        512 * 1024 * 1024, lo=0, hi=1 << 40, doc="a part larger than this is closed (0: never)"
    )
    compress_rotated: bool = setting(True, doc="gzip the closed parts")
    directory: str = setting(
        "", check=text("a directory"), doc='where a console\'s recording goes ("": the XDG default)'
    )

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
        return parse_table(cls, "record", table, source)

    def to_mapping(self) -> dict[str, Any]:
        return asdict(self)


def _host(key: str, value: Any, source: str | None) -> str:
    try:
        return validate_host(value, "host")
    except ValueError as exc:
        raise ConfigError(key, str(exc), source) from None


def _port(key: str, value: Any, source: str | None) -> int:
    try:
        return validate_port(value, "port", any_port=True)
    except ValueError as exc:
        raise ConfigError(key, str(exc), source) from None


@dataclass(frozen=True)
class LiveSettings:
    """``[foxglove]``: the live view's server address, and its rate (Hz) for the high-rate
    topics (joints, frames, samples); ``buffer_events``: low-rate events held for the
    publisher at most (beyond: dropped and counted)."""

    enabled: bool = setting(False, doc="start the live view with the daemon (as --foxglove)")
    host: str = setting("127.0.0.1", check=_host, doc="the address the live view listens on")
    port: int = setting(8765, check=_port, doc="its port (0: any free one)")
    rate_hz: float = setting(
        20.0, lo=0.1, hi=200.0, doc="the high-rate topics' rate (joints, frames, samples)"
    )
    buffer_events: int = setting(
        50_000, lo=100, hi=10_000_000, doc="low-rate events held at most (then dropped, counted)"
    )

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> LiveSettings:
        return parse_table(cls, "foxglove", table, source)

    def to_mapping(self) -> dict[str, Any]:
        return asdict(self)
