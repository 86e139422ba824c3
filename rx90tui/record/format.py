"""The session file format: JSON Lines, one header line then one event a line.

A session is written to ``FILE`` and, when rotation is on (``[record] rotate_bytes``), continued
in ``FILE.1``, ``FILE.2``, …; a closed part is gzipped (``FILE.gz``, ``FILE.1.gz``, …) when
``compress_rotated`` is on. Every part begins with a header line, so each part is readable alone::

    {"kind":"header","format":"rx90tui-session","version":1,"part":0,"rx90tui_version":"0.1.0",
     "t":1234.5,"wall":1.7e9,"config":{...}}

and every other line is one event: its ``kind`` is the payload class's ``kind`` and its ``data``
the payload's fields under their recorded names (see :mod:`rx90tui.core.events`, whose
dataclasses are the schema; this module is the one place that turns them into lines and back)::

    {"t":1234.56,"wall":1700000000.12,"kind":"sample","source":"site 0",
     "data":{"site":0,"raw":"0.01 0.1 0 0 0 0 0","values":[0.01,0.1,0,0,0,0,0]}}

``t`` is the daemon's monotonic clock (seconds, arbitrary origin: use differences), ``wall`` is
Unix time (seconds). Values are made JSON-able: tuples and numpy arrays become lists, numpy
scalars plain numbers, dataclasses objects, bytes text; a non-finite float (NaN, ±inf), which
JSON cannot carry, becomes ``null``.

Besides the daemon's own kinds the recorder writes ``recorder`` events about itself
(:class:`~rx90tui.core.events.RecorderReported`). Reading gives typed payloads back; a line of a
kind this version does not know, or whose data does not fit its kind, is read as an
:class:`~rx90tui.core.events.UnknownEvent` (still counted, written back unchanged).
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rx90tui.core.events import KINDS, Event, Payload, UnknownEvent, schema

FORMAT_NAME = "rx90tui-session"
FORMAT_VERSION = 1
HEADER_KIND = "header"
RECORDER_KIND = "recorder"


class SessionFormatError(Exception):
    """The file is not a session file (no readable header), or cannot be read at all."""


# -- writing -------------------------------------------------------------------------------------
def _default(value: Any) -> Any:
    """``json.dumps`` hook for what JSON does not know."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
    if isinstance(value, bytes | bytearray):
        return bytes(value).decode("ascii", "backslashreplace")
    if isinstance(value, set | frozenset):
        return sorted(value, key=repr)
    if isinstance(value, Path):
        return str(value)
    return repr(value)  # anything else still gets a readable trace rather than a lost line


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (the slow path, rarely taken)."""
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_finite(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return _finite(value.item())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return _finite(_default(value))
    return value


def dumps(obj: dict[str, Any]) -> str:
    """One compact JSON line (no newline) for ``obj``; never raises for odd values."""
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=_default)
    except (ValueError, TypeError):  # a NaN/inf somewhere, or non-string dict keys
        return json.dumps(_finite(obj), separators=(",", ":"), allow_nan=False, default=_default)


def payload_data(payload: Any) -> dict[str, Any]:
    """The ``data`` object of a payload: its fields under their recorded names, nested
    dataclasses as objects, a None optional field left out."""
    if isinstance(payload, UnknownEvent):
        return payload.data
    data: dict[str, Any] = {}
    for spec in schema(type(payload)):
        value = getattr(payload, spec.attr)
        if value is None:
            if spec.optional:
                continue
        elif spec.nested is not None:
            value = payload_data(value)
        data[spec.key] = value
    return data


def encode_event(event: Event) -> bytes:
    """The line (with its ``\\n``) recording ``event``."""
    line = dumps(
        {
            "t": event.t,
            "wall": event.wall,
            "kind": event.kind,
            "source": event.source,
            "data": payload_data(event.payload),
        }
    )
    return line.encode("ascii") + b"\n"


def encode_header(
    *,
    part: int,
    t: float,
    wall: float,
    config: dict[str, Any],
    project_version: str,
    initial: dict[str, Any] | None = None,
) -> bytes:
    """The header line (with its ``\\n``) that begins every part of a session.

    ``config``: the configuration in force; ``initial``: the daemon's state when this part
    began (``fields``: the 19 ``IHM_Param`` fields by name; ``platforms``: number → address).
    """
    line = dumps(
        {
            "kind": HEADER_KIND,
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "part": part,
            "rx90tui_version": project_version,
            "t": t,
            "wall": wall,
            "config": config,
            "initial": initial or {},
        }
    )
    return line.encode("ascii") + b"\n"


def part_path(path: Path, part: int, compressed: bool = False) -> Path:
    """The file of part ``part`` of the session ``path`` (``FILE``, ``FILE.1``, … ``[.gz]``)."""
    name = path.name if part == 0 else f"{path.name}.{part}"
    return path.with_name(name + (".gz" if compressed else ""))


# -- reading -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Problem:
    """A line the reader skipped: which file, which line (1-based), why."""

    file: Path
    line: int
    reason: str
    partial_last_line: bool = False

    def __str__(self) -> str:
        what = "partial last line" if self.partial_last_line else "unreadable line"
        return f"{self.file}:{self.line}: {what} skipped ({self.reason})"


@dataclass
class Session:
    """A whole session in memory: its header, its events in order, what was skipped."""

    header: dict[str, Any]
    events: list[Event]
    parts: list[Path]
    problems: list[Problem] = field(default_factory=list)


def session_parts(path: str | Path) -> list[Path]:
    """The existing files of session ``path``, in order (part 0 first).

    ``path`` is the name given to ``--record`` (``FILE``); ``FILE.gz`` is accepted too. For each
    part the plain file is preferred to its ``.gz`` (both exist only if the recorder was stopped
    between writing the compressed copy and removing the plain one: they hold the same lines).
    """
    path = Path(path)
    if path.suffix == ".gz" and not path.with_suffix("").exists():
        path = path.with_suffix("")
    parts: list[Path] = []
    part = 0
    while True:
        plain, packed = part_path(path, part), part_path(path, part, compressed=True)
        if plain.exists():
            parts.append(plain)
        elif packed.exists():
            parts.append(packed)
        else:
            return parts
        part += 1


def _lines(file: Path, problems: list[Problem]) -> Iterator[tuple[int, bytes, bool]]:
    """(line number, bytes, ends with newline) of one part; a truncated gzip is reported."""
    opener = gzip.open if file.suffix == ".gz" else open
    number = 0
    try:
        with opener(file, "rb") as stream:
            for number, raw in enumerate(stream, 1):  # noqa: B007 (number is used after the loop)
                yield number, raw, raw.endswith(b"\n")
    except (EOFError, zlib.error, gzip.BadGzipFile) as exc:  # a gzip cut short
        problems.append(Problem(file, number + 1, f"compressed part cut short: {exc}", True))


class SessionReader:
    """Iterate over a session's events, part after part, tolerating damage.

    ``header`` is the first part's header (read at construction; :class:`SessionFormatError` if
    there is none). Iterating yields :class:`~rx90tui.core.events.Event` values; a line that
    does not parse is skipped and added to ``problems`` — at most the last line of a session
    killed mid-write, which is flagged ``partial_last_line``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.parts = session_parts(self.path)
        if not self.parts:
            raise SessionFormatError(f"{self.path}: no such session file")
        self.problems: list[Problem] = []
        self.header = self._read_header(self.parts[0])

    @property
    def start_t(self) -> float:
        """When the recording started, on its events' clock (the header's ``t``): every time
        shown to a user is ``event.t - start_t``, seconds since the recording started."""
        return float(self.header.get("t", 0.0))

    def _read_header(self, file: Path) -> dict[str, Any]:
        problems: list[Problem] = []
        try:
            for _, raw, _complete in _lines(file, problems):
                header = _parse(raw)
                break
            else:
                raise SessionFormatError(f"{file}: empty file, no session header")
        except OSError as exc:
            raise SessionFormatError(f"{file}: cannot read: {exc.strerror or exc}") from None
        if not isinstance(header, dict) or header.get("kind") != HEADER_KIND:
            raise SessionFormatError(f"{file}: the first line is not an rx90tui session header")
        if header.get("format") != FORMAT_NAME:
            raise SessionFormatError(
                f"{file}: format {header.get('format')!r} is not {FORMAT_NAME}"
            )
        if not isinstance(header.get("version"), int) or header["version"] > FORMAT_VERSION:
            raise SessionFormatError(
                f"{file}: format version {header.get('version')!r} is newer than this reader's "
                f"({FORMAT_VERSION}); use a newer rx90tui"
            )
        return header

    def __iter__(self) -> Iterator[Event]:
        for file in self.parts:
            try:
                for number, raw, complete in _lines(file, self.problems):
                    obj = _parse(raw)
                    event = _to_event(obj)
                    if event is not None:
                        yield event
                    elif not (isinstance(obj, dict) and obj.get("kind") == HEADER_KIND):
                        # only a file's last line can lack its newline: the one a kill cut short
                        reason = "not JSON" if obj is None else "not an event object"
                        self.problems.append(
                            Problem(file, number, reason, partial_last_line=not complete)
                        )
            except OSError as exc:
                self.problems.append(Problem(file, 0, f"cannot read: {exc.strerror or exc}"))


def _parse(raw: bytes) -> Any:
    try:
        return json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        return None


def _to_event(obj: Any) -> Event | None:
    if not isinstance(obj, dict):
        return None
    try:
        kind, t, wall, source, data = obj["kind"], obj["t"], obj["wall"], obj["source"], obj["data"]
    except KeyError:
        return None
    if kind == HEADER_KIND or not isinstance(kind, str) or not isinstance(data, dict):
        return None
    if not isinstance(t, int | float) or not isinstance(wall, int | float):
        return None
    return Event(float(t), float(wall), str(source), decode_payload(kind, data))


def decode_payload(kind: str, data: dict[str, Any]) -> Payload:
    """The typed payload of a recorded ``kind`` and ``data``; an :class:`UnknownEvent` for a
    kind this version does not know, or data that does not fit it (a missing field, a nested
    object that is not one). Keys this version does not know are ignored."""
    cls = KINDS.get(kind)
    if cls is not None:
        try:
            return _build(cls, data)
        except (TypeError, ValueError, KeyError):
            pass
    return UnknownEvent(kind, data)


def _build(cls: type, data: dict[str, Any]) -> Any:
    kwargs: dict[str, Any] = {}
    for spec in schema(cls):
        if spec.key not in data:
            if spec.optional:
                continue
            raise KeyError(spec.key)
        value = data[spec.key]
        if value is None and spec.optional:
            pass
        elif spec.nested is not None:
            if not isinstance(value, dict):
                raise TypeError(f"{spec.key} is not an object")
            value = _build(spec.nested, value)
        elif spec.sequence:
            if not isinstance(value, list):
                raise TypeError(f"{spec.key} is not a list")
            value = tuple(value)
        kwargs[spec.attr] = value
    return cls(**kwargs)


def read_session(path: str | Path) -> Session:
    """Read a whole session (all its parts, in order) into memory.

    Raises :class:`SessionFormatError` if ``path`` has no readable session header; damaged
    lines are skipped and listed in ``Session.problems``.
    """
    reader = SessionReader(path)
    events = list(reader)
    return Session(reader.header, events, reader.parts, reader.problems)


__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "HEADER_KIND",
    "RECORDER_KIND",
    "Problem",
    "Session",
    "SessionFormatError",
    "SessionReader",
    "decode_payload",
    "dumps",
    "encode_event",
    "encode_header",
    "part_path",
    "payload_data",
    "read_session",
    "session_parts",
]
