"""The local control socket's messages: one JSON object a line (UTF-8, ``\\n``-terminated).

Pure functions, no I/O: the server (:mod:`rx90tui.control.server`) and the attached console's
client (:mod:`rx90tui.console.remote`) only move bytes and call these.

Messages are JSON objects with a ``"t"`` (type) member:

- console → daemon: ``hello`` (``name``: who this console is, ``read_only``), then requests
  ``{"t": "do", "id": N, "op": OP, "args": {...}}`` with ``op`` one of :data:`OPS`;
- daemon → console: ``welcome`` (``name`` the daemon gave this console), ``done`` (``id``,
  ``ok``, then ``result`` or ``error``), and the stream: ``snapshot``, ``joints`` (a batch of
  readings), ``log`` (a batch of lines), ``closing`` (``reason``: the daemon stops).

Values are plain JSON except frozen dataclasses, written as objects tagged with their class
name (``{"$": "Hold", ...}``) and rebuilt only from the classes a reader names: a line can
never make the reader build anything else. JSON arrays come back as tuples, which is what
every dataclass of the stream holds.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Mapping
from typing import Any

from rx90tui.protocols.errors import BadLine, show_token

#: The longest line a console may send (bytes): a request is a few hundred bytes at most.
MAX_REQUEST_BYTES = 64 * 1024
#: The longest line the daemon sends (bytes): a snapshot is a few kilobytes, a batch of log
#: lines is bounded by the server (``rx90tui.control.server.LOG_BATCH``).
MAX_STREAM_BYTES = 4 * 1024 * 1024

#: The actions a console may ask for, each the same as one :class:`DaemonBridge` method.
OPS = frozenset(
    {
        "set_param",
        "toggle",
        "operator_stop",
        "clear_holds",
        "set_platform",
        "move",
        "start_recording",
        "stop_recording",
        "note",
    }
)
#: The actions a read-only console may still ask for: none that changes the cell.
READ_ONLY_OPS = frozenset({"note"})

TAG = "$"

#: The deepest nesting of arrays and objects a console's request may hold: a request nests
#: three deep (the message, its ``args``, a move's values). Without a bound, 20,000 ``[``
#: made the JSON decoder raise ``RecursionError`` (issue 18).
MAX_REQUEST_DEPTH = 16
#: The most characters a number in a console's request may have: an ``id`` of 5,000 digits
#: made Python's ``int`` refuse it with a ``ValueError`` (its 4,300-digit limit).
MAX_NUMBER_CHARS = 32

_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_BRACKET = re.compile(r"[\[\]{}]")


#: Each dataclass's field names, found once (``dataclasses.fields`` on every value of every
#: snapshot was most of its encoding: 0.7 ms a snapshot, on the daemon's loop).
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}
_ATOMS = (str, int, bool, type(None))


def to_plain(value: Any) -> Any:
    """``value`` as JSON-able data: dataclasses tagged with their class name, tuples as lists."""
    kind = type(value)
    if kind in _ATOMS:
        return value
    if kind is float:
        # JSON has no NaN; a missing reading is drawn as missing
        return value if math.isfinite(value) else None
    if kind is list or kind is tuple:
        return [to_plain(v) for v in value]
    names = _FIELD_NAMES.get(kind)
    if names is None and dataclasses.is_dataclass(value) and not isinstance(value, type):
        names = _FIELD_NAMES[kind] = tuple(f.name for f in dataclasses.fields(value))
    if names is not None:
        out: dict[str, Any] = {TAG: kind.__name__}
        for name in names:
            out[name] = to_plain(getattr(value, name))
        return out
    if isinstance(value, dict):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def from_plain(value: Any, types: Mapping[str, type]) -> Any:
    """The inverse of :func:`to_plain`, building dataclasses only from ``types`` (by name).

    Raises :class:`BadLine` for an unknown tag or fields that do not fit the class.
    """
    if isinstance(value, dict):
        tag = value.get(TAG)
        members = {k: from_plain(v, types) for k, v in value.items() if k != TAG}
        if tag is None:
            return members
        cls = types.get(tag) if isinstance(tag, str) else None
        if cls is None:
            raise BadLine(f"unknown value type {show_token(str(tag))}")
        try:
            return cls(**members)
        except (TypeError, ValueError) as exc:
            raise BadLine(f"bad {tag}: {exc}") from None
    if isinstance(value, list):
        return tuple(from_plain(v, types) for v in value)
    return value


def encode(message: Mapping[str, Any]) -> bytes:
    """One message as a line (compact JSON and ``\\n``)."""
    return (
        json.dumps(to_plain(dict(message)), separators=(",", ":"), allow_nan=False).encode("utf-8")
        + b"\n"
    )


def nesting_depth(text: str) -> int:
    """How deep the arrays and objects of the JSON ``text`` nest (brackets inside strings do
    not count). Counts in C first: text with few brackets cannot nest deeper than their count.
    """
    brackets = text.count("[") + text.count("{")
    if brackets <= MAX_REQUEST_DEPTH:
        return brackets
    depth = deepest = 0
    for bracket in _BRACKET.findall(_JSON_STRING.sub('""', text)):
        depth += 1 if bracket in "[{" else -1
        deepest = max(deepest, depth)
    return deepest


def _bounded_int(text: str) -> int:
    if len(text) > MAX_NUMBER_CHARS:
        raise BadLine(f"a number of {len(text)} characters (at most {MAX_NUMBER_CHARS})")
    return int(text)


def _bounded_float(text: str) -> float:
    if len(text) > MAX_NUMBER_CHARS:
        raise BadLine(f"a number of {len(text)} characters (at most {MAX_NUMBER_CHARS})")
    value = float(text)
    if not math.isfinite(value):
        raise BadLine(f"number {show_token(text)} is out of range")
    return value


def _no_constant(text: str) -> Any:
    raise BadLine(f"{text} is not a number JSON allows")


def decode(
    line: bytes, types: Mapping[str, type] | None = None, *, bounded: bool = False
) -> dict[str, Any]:
    """One line as a message (a dict with a string ``"t"``); raises :class:`BadLine`.

    ``bounded`` (what the daemon uses for a console's requests): nesting deeper than
    :data:`MAX_REQUEST_DEPTH`, a number longer than :data:`MAX_NUMBER_CHARS` characters, an
    infinite one, or ``NaN``/``Infinity`` are refused like any other bad line. The console
    reads the daemon's stream without those checks (it is large and its sender trusted), but
    an over-deep or over-long value there is still a :class:`BadLine`, never a crash.
    """
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError:
        raise BadLine("not UTF-8") from None
    if bounded and (depth := nesting_depth(text)) > MAX_REQUEST_DEPTH:
        raise BadLine(f"nested {depth} deep (at most {MAX_REQUEST_DEPTH})")
    try:
        if bounded:
            data = json.loads(
                text,
                parse_int=_bounded_int,
                parse_float=_bounded_float,
                parse_constant=_no_constant,
            )
        else:
            data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadLine(f"not JSON: {exc.msg} at column {exc.colno}") from None
    except RecursionError:
        raise BadLine("nested too deep") from None
    except BadLine:
        raise
    except ValueError as exc:  # e.g. Python's limit on an integer's digits
        raise BadLine(f"not a usable value: {str(exc)[:80]}") from None
    if not isinstance(data, dict):
        raise BadLine(f"a message is a JSON object, got {type(data).__name__}")
    if not isinstance(data.get("t"), str):
        raise BadLine('a message needs a string "t" (its type)')
    try:
        message = from_plain(data, types or {})
    except RecursionError:
        raise BadLine("nested too deep") from None
    assert isinstance(message, dict)
    return message


def parse_request(message: Mapping[str, Any]) -> tuple[int, str, dict[str, Any]]:
    """A ``do`` message's ``(id, op, args)``; raises :class:`BadLine` naming what is wrong."""
    rid = message.get("id")
    if isinstance(rid, bool) or not isinstance(rid, int):
        raise BadLine('a request needs an integer "id"')
    op = message.get("op")
    if not isinstance(op, str) or op not in OPS:
        raise BadLine(f"unknown action {show_token(str(op))} (known: {', '.join(sorted(OPS))})")
    args = message.get("args", {})
    if not isinstance(args, dict):
        raise BadLine('"args" must be an object')
    return rid, op, args
