"""Small helpers for parsing configuration tables into frozen dataclasses."""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from rx90tui.errors import ConfigError

T = TypeVar("T")


def check_unknown(
    section: str, table: Mapping[str, Any], known: set[str], source: str | None
) -> None:
    for key in table:
        if key not in known:
            raise ConfigError(
                f"{section}.{key}", f"unknown key (known: {', '.join(sorted(known))})", source
            )


def real(
    key: str, value: Any, source: str | None, lo: float = -math.inf, hi: float = math.inf
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(key, f"must be a finite number, got {value!r}", source)
    if not lo <= value <= hi:
        raise ConfigError(key, f"must be within [{lo:g}, {hi:g}], got {value:g}", source)
    return float(value)


def integer(key: str, value: Any, source: str | None, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(key, f"must be an integer, got {value!r}", source)
    if not lo <= value <= hi:
        raise ConfigError(key, f"must be within {lo}..{hi}, got {value}", source)
    return value


def boolean(key: str, value: Any, source: str | None) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(key, f"must be true or false, got {value!r}", source)
    return value


def vector(key: str, value: Any, source: str | None, n: int) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise ConfigError(key, f"must be a list of {n} numbers, got {value!r}", source)
    return tuple(real(f"{key}[{i}]", v, source) for i, v in enumerate(value))


# --- settings by declaration -------------------------------------------------------------
# Each setting is declared once, as a dataclass field with its type, default, bounds and doc:
#
#     speed_percent: float = setting(10.0, lo=0.1, hi=100.0, doc="`speed N` at connect")
#
# and one generic function parses a table into the dataclass with the messages every input
# gets: the key, the value, what is allowed.

Check = Callable[[str, Any, "str | None"], Any]


def text(what: str) -> Check:
    """The check of a string setting that says what the string is (``"a file path"``)."""

    def check(key: str, value: Any, source: str | None) -> str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be {what} (a string), got {value!r}", source)
        return value

    return check


def setting(
    default: Any = dataclasses.MISSING,
    *,
    default_factory: Callable[[], Any] | None = None,
    lo: float | None = None,
    hi: float | None = None,
    choices: Sequence[Any] | None = None,
    check: Check | None = None,
    key: bool = True,
    doc: str = "",
) -> Any:
    """A declared setting: its default, its bounds (``lo``/``hi`` for numbers), the values it
    may take (``choices``), a ``check(key, value, source)`` returning the parsed value for
    anything else, and one line of ``doc`` (with its unit). ``key=False``: a value derived
    from other keys, never a key of the table itself."""
    meta = {
        "lo": lo,
        "hi": hi,
        "choices": tuple(choices) if choices else None,
        "check": check,
        "key": key,
        "doc": doc,
    }
    if isinstance(default, list | dict | set):
        raise TypeError("a setting's default must be immutable (a tuple, not a list)")
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def parse_table(cls: type[T], section: str, table: Mapping[str, Any], source: str | None) -> T:
    """``table`` (a TOML table) as a ``cls`` (a frozen dataclass of :func:`setting` fields):
    unknown keys refused, each value checked against its declaration; raises ConfigError
    naming the key."""
    return cls(**parse_values(cls, section, table, source))


def parse_values(
    cls: type,
    section: str,
    table: Mapping[str, Any],
    source: str | None,
    also: Sequence[str] = (),
) -> dict[str, Any]:
    """The keys ``table`` gives, each parsed by its declaration in ``cls`` (what
    :func:`parse_table` builds ``cls`` from, for a table that adjusts a value first).
    ``also``: keys the caller parses itself (allowed here, not returned)."""
    declared = [f for f in dataclasses.fields(cls) if f.metadata.get("key", True)]
    check_unknown(section, table, {f.name for f in declared} | set(also), source)
    hints = typing.get_type_hints(cls)
    return {
        f.name: _parse_value(
            f"{section}.{f.name}", table[f.name], hints[f.name], f.metadata, source
        )
        for f in declared
        if f.name in table
    }


def _parse_value(
    key: str, value: Any, hint: Any, meta: Mapping[str, Any], source: str | None
) -> Any:
    check = meta.get("check")
    if check is not None:
        return check(key, value, source)
    choices = meta.get("choices")
    if choices is not None:
        if isinstance(value, bool) or value not in choices:
            allowed = ", ".join(str(c) for c in choices)
            raise ConfigError(key, f"must be one of {allowed}, got {value!r}", source)
        return value
    lo, hi = meta.get("lo"), meta.get("hi")
    if hint is float:
        return real(
            key, value, source, -math.inf if lo is None else lo, math.inf if hi is None else hi
        )
    if hint is int:
        return integer(
            key,
            value,
            source,
            -(2**63) if lo is None else int(lo),
            2**63 if hi is None else int(hi),
        )
    if hint is bool:
        return boolean(key, value, source)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(key, f"must be a string, got {value!r}", source)
        return value
    args = typing.get_args(hint)
    if typing.get_origin(hint) is tuple and args and all(a is float for a in args):
        return vector(key, value, source, len(args))  # a fixed-length vector of numbers
    raise TypeError(f"{key}: no parser for {hint!r}: declare a check")  # a declaration's bug
