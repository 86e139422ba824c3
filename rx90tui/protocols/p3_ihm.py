"""P3: the legacy IHM protocol (SPEC §3). The IHM is a TCP client; the first token of each
line says what the line is:

======================================  =====================================  ===========
line                                    meaning                                reply
======================================  =====================================  ===========
``10 V1 … V11`` (or 19 values)          set ``IHM_Telem … Retard``              none
``100 N Port AddIP``                    set platform N's port and address      none
``1000``                                ask for the states                     ``V1 … V8``
``10000 type V1 … V6 tps``              move order (joints or tool pose)       none
======================================  =====================================  ===========

Decisions taken here (documented in ``docs/protocols.md``):

- The command token is one of the literal words ``10``, ``100``, ``1000``, ``10000``: no sign,
  no leading zero, no ``10.0``. The original matched the start of the string (``"10 "``,
  ``"1000 "``), so nothing else was ever a command.
- Value tokens follow the number grammar of :mod:`rx90tui.protocols.numbers`; integer fields
  accept integral reals (``1.0``).
- A ``10`` line takes 11 or 19 values; the trailing eight states are ignored but must be
  integers of the grammar (their values are not checked: the daemon owns the states).
- A ``1000`` line carries nothing else; a ``100`` line exactly three values; a ``10000``
  line exactly eight.
- A move order's duration must be finite and > 0 (negative is SPEC's bad input; zero is no
  duration at all).
- Reals are written with ``repr`` (shortest exact text), integers as integers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from rx90tui.protocols.addresses import validate_address, validate_platform_number
from rx90tui.protocols.errors import BadLine, show_token
from rx90tui.protocols.ihm_param import (
    FIELD_BY_NAME,
    FIELDS,
    PARAM_NAMES,
    STATE_NAMES,
    ParamValueError,
    validate_param,
)
from rx90tui.protocols.numbers import parse_int, parse_real, split_fields

CMD_SET_PARAMS = "10"
CMD_SET_PLATFORM = "100"
CMD_ASK_STATES = "1000"
CMD_MOVE_ORDER = "10000"

#: ``10000`` move order ``type``: V1..V6 are the joints q1..q6 (rad).
MOVE_JOINTS = 0
#: ``10000`` move order ``type``: V1..V6 are the tool's ``x y z`` (m) ``phi theta psi`` (rad).
MOVE_CARTESIAN = 1


def _number_text(value: int | float) -> str:
    """An int as an int; a float with ``repr`` (reads back as the same double)."""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, int):
        return str(value)
    if not math.isfinite(value):
        raise ValueError(f"cannot send a non-finite value: {value!r}")
    return repr(float(value))


def _real(name: str, token: str) -> float:
    try:
        return parse_real(token)
    except BadLine as error:
        raise BadLine(f"{name}: {error.reason}") from None


def _int(name: str, token: str) -> int:
    try:
        return parse_int(token)
    except BadLine as error:
        raise BadLine(f"{name}: {error.reason}") from None


@dataclass(frozen=True)
class SetParams:
    """``10``: the eleven parameters ``IHM_Telem … Retard``, in wire order.

    ``values`` are validated and coerced on construction (:func:`validate_param`): ints for
    the flags and ``SiteM``, floats for ``CoefDem`` (scale) and ``Retard`` (seconds); a bad
    value raises :class:`BadLine`.
    """

    values: tuple[int | float, ...]

    def __post_init__(self) -> None:
        values = tuple(self.values)
        if len(values) != len(PARAM_NAMES):
            raise BadLine(f"expected {len(PARAM_NAMES)} parameters, got {len(values)}")
        coerced = []
        for name, value in zip(PARAM_NAMES, values, strict=True):
            if not isinstance(value, int | float):
                raise BadLine(f"{name} must be a number, got {value!r}")
            try:
                coerced.append(validate_param(name, value))
            except (ParamValueError, OverflowError) as error:
                raise BadLine(
                    f"{name}: {error}" if isinstance(error, OverflowError) else str(error)
                ) from None
        object.__setattr__(self, "values", tuple(coerced))

    def as_dict(self) -> dict[str, int | float]:
        """``{name: value}`` for the eleven parameters, in wire order."""
        return dict(zip(PARAM_NAMES, self.values, strict=True))

    @classmethod
    def from_mapping(cls, params: Mapping[str, int | float]) -> SetParams:
        """From a mapping holding exactly the eleven parameter names; raises :class:`BadLine`."""
        missing = [name for name in PARAM_NAMES if name not in params]
        extra = [name for name in params if name not in PARAM_NAMES]
        if missing or extra:
            raise BadLine(f"parameters missing: {missing}, unknown: {extra}")
        return cls(tuple(params[name] for name in PARAM_NAMES))


@dataclass(frozen=True)
class SetPlatform:
    """``100 N Port AddIP``: platform ``number`` (0..4) is at ``host``:``port``.

    For a master site it is where the daemon connects; for 3 (Ihm) and 4 (DREAMS) where it
    listens (SPEC §2.2). Validated on construction with the one address rule of
    :mod:`rx90tui.protocols.addresses`; raises :class:`BadLine`.
    """

    number: int
    port: int
    host: str

    def __post_init__(self) -> None:
        validate_platform_number(self.number, "N")
        validate_address(self.host, self.port, host_label="AddIP", port_label="Port")


@dataclass(frozen=True)
class AskStates:
    """``1000``: the IHM asks for the states; the reply is :func:`format_states_reply`."""


@dataclass(frozen=True)
class MoveOrder:
    """``10000 type V1..V6 tps``: a move order.

    ``kind`` :data:`MOVE_JOINTS` (0): ``values`` are joint angles q1..q6 in radians;
    :data:`MOVE_CARTESIAN` (1): the tool pose
    ``x y z`` (metres) ``phi theta psi`` (radians). ``duration_s`` seconds, finite and > 0.
    Validated on construction; raises :class:`BadLine`.
    """

    kind: int
    values: tuple[float, ...]
    duration_s: float

    def __post_init__(self) -> None:
        if isinstance(self.kind, bool) or self.kind not in (MOVE_JOINTS, MOVE_CARTESIAN):
            raise BadLine(f"type must be 0 (joints) or 1 (Cartesian), got {self.kind!r}")
        values = tuple(self.values)
        if len(values) != 6:
            raise BadLine(f"a move order takes 6 values, got {len(values)}")
        for value in values:
            if not isinstance(value, int | float) or not math.isfinite(value):
                raise BadLine(f"move order values must be finite numbers, got {value!r}")
        duration = self.duration_s
        if not isinstance(duration, int | float) or not math.isfinite(duration):
            raise BadLine(f"tps must be a finite number of seconds, got {duration!r}")
        if duration <= 0:
            raise BadLine(f"tps must be > 0 seconds, got {duration!r}")
        object.__setattr__(self, "kind", int(self.kind))
        object.__setattr__(self, "values", tuple(float(v) for v in values))
        object.__setattr__(self, "duration_s", float(duration))


IhmCommand = SetParams | SetPlatform | AskStates | MoveOrder

_STATE_COUNT = len(STATE_NAMES)
_ALL_COUNT = len(FIELDS)


def _parse_set_params(args: list[str]) -> SetParams:
    if len(args) not in (len(PARAM_NAMES), _ALL_COUNT):
        raise BadLine(
            f"expected {len(PARAM_NAMES)} or {_ALL_COUNT} values after 10, got {len(args)}"
        )
    values: list[int | float] = []
    for name, token in zip(PARAM_NAMES, args, strict=False):
        reader = _real if FIELD_BY_NAME[name].kind == "real" else _int
        values.append(reader(name, token))
    # The trailing states are the daemon's: ignored, but the line must still be well formed.
    for name, token in zip(STATE_NAMES, args[len(PARAM_NAMES) :], strict=False):
        _int(name, token)
    return SetParams(tuple(values))


def _parse_set_platform(args: list[str]) -> SetPlatform:
    if len(args) != 3:
        raise BadLine(f"expected 3 values after 100 (N Port AddIP), got {len(args)}")
    return SetPlatform(number=_int("N", args[0]), port=_int("Port", args[1]), host=args[2])


def _parse_move_order(args: list[str]) -> MoveOrder:
    if len(args) != 8:
        raise BadLine(f"expected 8 values after 10000 (type V1..V6 tps), got {len(args)}")
    kind = _int("type", args[0])
    values = tuple(_real(f"V{i}", token) for i, token in enumerate(args[1:7], start=1))
    return MoveOrder(kind=kind, values=values, duration_s=_real("tps", args[7]))


def parse_ihm_line(line: str) -> IhmCommand:
    """Read one IHM line (terminator optional) into its command; raise :class:`BadLine`.

    The whole line is checked before anything is returned, so a bad line changes nothing.
    """
    tokens = split_fields(line)
    if not tokens:
        raise BadLine("empty line")
    command, args = tokens[0], tokens[1:]
    if command == CMD_SET_PARAMS:
        return _parse_set_params(args)
    if command == CMD_SET_PLATFORM:
        return _parse_set_platform(args)
    if command == CMD_ASK_STATES:
        if args:
            raise BadLine(f"expected no values after 1000, got {len(args)}")
        return AskStates()
    if command == CMD_MOVE_ORDER:
        return _parse_move_order(args)
    raise BadLine(
        f"unknown command {show_token(command)}: the first token must be 10, 100, 1000 or 10000"
    )


def format_ihm_line(cmd: IhmCommand) -> str:
    """The wire line of ``cmd``, ending in ``\\n``; ``parse_ihm_line`` reads it back equal."""
    if isinstance(cmd, SetParams):
        words = [CMD_SET_PARAMS, *(_number_text(v) for v in cmd.values)]
    elif isinstance(cmd, SetPlatform):
        words = [CMD_SET_PLATFORM, str(cmd.number), str(cmd.port), cmd.host]
    elif isinstance(cmd, AskStates):
        words = [CMD_ASK_STATES]
    elif isinstance(cmd, MoveOrder):
        words = [
            CMD_MOVE_ORDER,
            str(cmd.kind),
            *(_number_text(v) for v in cmd.values),
            _number_text(cmd.duration_s),
        ]
    else:
        raise TypeError(f"not an IHM command: {cmd!r}")
    return " ".join(words) + "\n"


def format_states_reply(values: Sequence[int | float]) -> str:
    """The ``1000`` reply: ``V1 V2 … V8\\n`` (the eight states, fields 12-19), or all nineteen
    fields when the daemon is configured so.

    Ints are written as ints (a bool as 0/1), floats with ``repr`` — the shortest text that
    reads back as the same double (``1.0``, ``0.25``, ``1e-05``). Raises ``ValueError`` for a
    count other than 8 or 19 or a non-finite value.
    """
    if len(values) not in (_STATE_COUNT, _ALL_COUNT):
        raise ValueError(
            f"a states reply has {_STATE_COUNT} or {_ALL_COUNT} values, got {len(values)}"
        )
    return " ".join(_number_text(v) for v in values) + "\n"


def parse_states_reply(line: str) -> tuple[int | float, ...]:
    """Read a ``1000`` reply (for the script client and tests): 8 states, or all 19 fields.

    Each value is validated for its field (:func:`validate_param`: states -1/0/1, etc.).
    Raises :class:`BadLine`.
    """
    tokens = split_fields(line)
    if len(tokens) == _STATE_COUNT:
        names = STATE_NAMES
    elif len(tokens) == _ALL_COUNT:
        names = tuple(f.name for f in FIELDS)
    else:
        raise BadLine(
            f"expected {_STATE_COUNT} or {_ALL_COUNT} values in a states reply, got {len(tokens)}"
        )
    values: list[int | float] = []
    for name, token in zip(names, tokens, strict=True):
        reader = _real if FIELD_BY_NAME[name].kind == "real" else _int
        try:
            values.append(validate_param(name, reader(name, token)))
        except ParamValueError as error:
            raise BadLine(str(error)) from None
    return tuple(values)
