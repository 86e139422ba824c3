"""Property tests of the wire codecs: random and mutated lines get a valid result or a BadLine,
never another exception; every line type round-trips through format and parse."""

from __future__ import annotations

import math
import re
import string
from collections.abc import Mapping

from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.ihm_param import COEFDEM_MAX, COEFDEM_MIN, RETARD_MAX, RETARD_MIN
from rx90tui.protocols.lines import MAX_LINE_BYTES, decode_line
from rx90tui.protocols.numbers import parse_int, parse_real
from rx90tui.protocols.p1_site import PoseSample, format_pose_line, parse_pose_line
from rx90tui.protocols.p2_telemetry import (
    IgripFormat,
    TelemetryFormat,
    format_igrip_line,
    format_telemetry,
    parse_igrip_line,
    parse_telemetry,
)
from rx90tui.protocols.p3_ihm import (
    AskStates,
    IhmCommand,
    MoveOrder,
    SetParams,
    SetPlatform,
    format_ihm_line,
    format_states_reply,
    parse_ihm_line,
    parse_states_reply,
)

# SPEC §3's real grammar, copied from the SPEC text (not imported), as the oracle.
SPEC_REAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", re.ASCII)

FAST = settings(max_examples=300, deadline=None)

finite = st.floats(allow_nan=False, allow_infinity=False)
poses = st.builds(PoseSample, *[finite] * 7)

VOCABULARY = [
    "0", "1", "2", "3", "4", "7", "9", "10", "-1", "1.0", "1.", "0.5", ".5", "+.5e-3", "1e3",
    "1e-3", "100", "101", "65535", "65536", "70000", "-0", "1e999", "nan", "inf", "-inf",
    "0x10", "1_0", "1e", "--1", "+", ".", "tabasco", "127.0.0.1", "256.0.0.1", "a" * 30,
    "a-b.c", "-a", "\u00e9", "\x00", "\r", "1000", "10000", "TM", "Telemetrie", ";", ",",
]  # fmt: skip
COMMAND_WORDS = ["10", "100", "1000", "10000"] * 4 + ["+10", "010", "10.0", "11", "", "x"]
IHM_COUNTS = {"10": [11, 19], "100": [3], "1000": [0], "10000": [8]}
INSERTABLE = list(string.digits + " \t.eE+-x,;n") + ["\r", "\n", "\x00", "\u00e9", "\u0661"]

tokens = st.one_of(st.sampled_from(VOCABULARY), st.text(max_size=6))


@st.composite
def token_lines(
    draw: st.DrawFn,
    first: st.SearchStrategy[str],
    max_count: int = 21,
    counts: Mapping[str, list[int]] | list[int] | None = None,
) -> str:
    """A line of a first word and 0..max_count tokens, joined by random white space.

    ``counts`` gives the value counts the line takes (per first word, for the IHM): drawn
    half of the time, so that the values themselves get checked, not only the count.
    """
    head = draw(first)
    expected = counts.get(head, [0]) if isinstance(counts, Mapping) else counts or [0]
    count = draw(st.one_of(st.sampled_from(expected), st.integers(0, max_count)))
    words = [head, *draw(st.lists(tokens, min_size=count, max_size=count))]
    separators = draw(st.lists(st.sampled_from([" ", "  ", "\t", " \t "]), min_size=len(words)))
    return "".join(w + s for w, s in zip(words, separators, strict=False))


@st.composite
def mutated(draw: st.DrawFn, lines: st.SearchStrategy[str]) -> str:
    """A valid line with 1-3 edits: a character deleted or inserted, a token replaced,
    dropped, duplicated or swapped."""
    line = draw(lines)
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["delete", "insert", "replace", "drop", "dup", "swap"]))
        if op in ("delete", "insert"):
            at = draw(st.integers(0, len(line)))
            if op == "delete":
                line = line[:at] + line[at + 1 :]
            else:
                line = line[:at] + draw(st.sampled_from(INSERTABLE)) + line[at:]
            continue
        words = line.split(" ")
        at = draw(st.integers(0, len(words) - 1))
        if op == "replace":
            words[at] = draw(tokens)
        elif op == "drop" and len(words) > 1:
            del words[at]
        elif op == "dup":
            words.insert(at, words[at])
        elif op == "swap":
            other = draw(st.integers(0, len(words) - 1))
            words[at], words[other] = words[other], words[at]
        line = " ".join(words)
    return line


# --- commands, written independently of the codec's own checks -------------------------------

flags = st.sampled_from([0, 1])
set_params = st.builds(
    lambda f, site, coef, delay: SetParams((*f[:2], site, *f[2:], coef, delay)),
    st.lists(flags, min_size=8, max_size=8),
    st.integers(0, 3),
    st.floats(COEFDEM_MIN, COEFDEM_MAX),
    st.floats(RETARD_MIN, RETARD_MAX),
)
host_names = st.from_regex(
    r"[A-Za-z0-9]([A-Za-z0-9-]{0,8}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,4}[A-Za-z0-9])?){0,2}",
    fullmatch=True,
).filter(lambda h: len(h) <= 29 and not re.fullmatch(r"[0-9.]+", h))
hosts = st.one_of(host_names, st.ip_addresses(v=4).map(str))
set_platforms = st.builds(SetPlatform, st.integers(0, 4), st.integers(1, 65535), hosts)
move_orders = st.builds(
    MoveOrder,
    st.sampled_from([0, 1]),
    st.tuples(*[finite] * 6),
    st.floats(min_value=0.0, exclude_min=True, allow_infinity=False),
)
ihm_commands = st.one_of(set_params, set_platforms, st.just(AskStates()), move_orders)
ihm_lines = ihm_commands.map(format_ihm_line)

HOST_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?")


def assert_valid_ihm_command(cmd: IhmCommand) -> None:
    """What a server may rely on for any command the parser returns."""
    if isinstance(cmd, SetParams):
        values = cmd.values
        assert len(values) == 11
        assert all(type(v) is int and v in (0, 1) for i, v in enumerate(values[:9]) if i != 2)
        assert type(values[2]) is int and 0 <= values[2] <= 3
        assert type(values[9]) is float and COEFDEM_MIN <= values[9] <= COEFDEM_MAX
        assert type(values[10]) is float and RETARD_MIN <= values[10] <= RETARD_MAX
    elif isinstance(cmd, SetPlatform):
        assert 0 <= cmd.number <= 4 and 1 <= cmd.port <= 65535
        assert 1 <= len(cmd.host) <= 29
        assert all(HOST_LABEL.fullmatch(label) for label in cmd.host.split("."))
    elif isinstance(cmd, MoveOrder):
        assert cmd.kind in (0, 1) and len(cmd.values) == 6
        assert all(math.isfinite(v) for v in cmd.values)
        assert math.isfinite(cmd.duration_s) and cmd.duration_s > 0
    else:
        assert cmd == AskStates()
    assert parse_ihm_line(format_ihm_line(cmd)) == cmd


def parse_ihm_or_bad(line: str) -> None:
    try:
        cmd = parse_ihm_line(line)
    except BadLine as error:
        assert error.reason
        return
    assert_valid_ihm_command(cmd)


# --- the number grammar against the SPEC's regex ---------------------------------------------


@FAST
@given(st.text(alphabet="0123456789+-.eE_xXnaif \u0661", max_size=12))
def test_parse_real_accepts_exactly_the_spec_grammar(token: str) -> None:
    in_grammar = SPEC_REAL.fullmatch(token) is not None and math.isfinite(float(token))
    try:
        value = parse_real(token)
    except BadLine:
        assert not in_grammar
        return
    assert in_grammar and value == float(token)


@FAST
@given(st.from_regex(SPEC_REAL, fullmatch=True))
def test_every_real_of_the_grammar_is_read_or_overflows(token: str) -> None:
    expected = float(token)
    try:
        assert parse_real(token) == expected
    except BadLine as error:
        assert math.isinf(expected) and "overflows" in error.reason


@FAST
@given(st.one_of(st.integers().map(str), finite.map(repr), st.text(max_size=8)))
def test_parse_int_is_an_integer_or_bad(token: str) -> None:
    try:
        value = parse_int(token)
    except BadLine:
        return
    # an integer literal is exact; an integral real is its double's value
    exact = int(token) if re.fullmatch(r"[+-]?[0-9]+", token) else float(token)
    assert type(value) is int and value == exact


# --- framing ---------------------------------------------------------------------------------


@FAST
@given(st.one_of(st.binary(max_size=80), st.binary(min_size=4090, max_size=4100)))
def test_decode_line_returns_clean_ascii_or_bad(raw: bytes) -> None:
    try:
        text = decode_line(raw)
    except BadLine:
        return
    assert len(text) <= MAX_LINE_BYTES
    assert all(ch == "\t" or " " <= ch <= "~" for ch in text)
    assert raw in (text.encode(), text.encode() + b"\n", text.encode() + b"\r\n")


# --- P3 --------------------------------------------------------------------------------------


@FAST
@given(token_lines(st.sampled_from(COMMAND_WORDS), counts=IHM_COUNTS))
def test_ihm_random_token_lines(line: str) -> None:
    parse_ihm_or_bad(line)


@FAST
@given(mutated(ihm_lines))
def test_ihm_mutated_lines(line: str) -> None:
    parse_ihm_or_bad(line)


@FAST
@given(st.text(max_size=60))
def test_ihm_random_text(line: str) -> None:
    parse_ihm_or_bad(line)


@FAST
@given(ihm_commands)
def test_ihm_round_trip(cmd: IhmCommand) -> None:
    line = format_ihm_line(cmd)
    assert line.endswith("\n") and decode_line(line.encode()) == line[:-1]
    assert parse_ihm_line(line) == cmd


@FAST
@given(st.one_of(st.lists(st.sampled_from([-1, 0, 1]), min_size=8, max_size=8), set_params.flatmap(
    lambda p: st.lists(st.sampled_from([-1, 0, 1]), min_size=8, max_size=8).map(
        lambda s: [*p.values, *s]))))  # fmt: skip
def test_states_reply_round_trip(values: list[int | float]) -> None:
    assert parse_states_reply(format_states_reply(values)) == tuple(values)


@FAST
@given(
    st.one_of(
        token_lines(st.sampled_from(["0", "1", "-1", "1.0", "x"]), 20, [7, 18]),
        st.text(max_size=40),
    )
)
def test_states_reply_random_lines(line: str) -> None:
    try:
        values = parse_states_reply(line)
    except BadLine:
        return
    assert len(values) in (8, 19)
    assert parse_states_reply(format_states_reply(values)) == values


# --- P1 --------------------------------------------------------------------------------------


def without_terminator(line: str) -> str:
    """The line without its one terminator (``\n`` or ``\r\n``): a second ``\n`` is content."""
    if line.endswith("\n"):
        line = line[:-1]
        if line.endswith("\r"):
            line = line[:-1]
    return line


def pose_oracle(line: str) -> bool:
    words = without_terminator(line).split()
    return len(words) == 7 and all(
        SPEC_REAL.fullmatch(w) and math.isfinite(float(w)) for w in words
    )


@FAST
@given(
    st.one_of(
        token_lines(tokens, 8, [6]), mutated(poses.map(format_pose_line)), st.text(max_size=40)
    )
)
def test_pose_lines_are_accepted_exactly_when_of_the_grammar(line: str) -> None:
    # Only spaces and tabs separate fields: other white space stays in a token and is bad.
    expected = pose_oracle(line) and not re.search(r"[^\S \t]", without_terminator(line))
    try:
        sample = parse_pose_line(line)
    except BadLine:
        assert not expected
        return
    assert expected
    assert all(math.isfinite(v) for v in vars(sample).values())


@FAST
@given(poses)
def test_pose_round_trip_is_exact(sample: PoseSample) -> None:
    assert parse_pose_line(format_pose_line(sample)) == sample


# --- P2 and IGRIP ----------------------------------------------------------------------------

# number format -> (absolute, relative) tolerance of its rounding, in wire units
NUMBER_FORMATS = {
    "%.6f": (5e-7, 0.0),
    "%.3f": (5e-4, 0.0),
    "%12.4f": (5e-5, 0.0),
    "% f": (5e-7, 0.0),
    "%.17g": (0.0, 0.0),
    "%+.3e": (0.0, 5e-4),
    "%.9G": (0.0, 5e-9),
}
telemetry_formats = st.builds(
    TelemetryFormat,
    packet_name=st.from_regex(r"[A-Za-z][A-Za-z0-9_]{0,10}", fullmatch=True),
    prefix=st.sampled_from(["", "TM TmPacket", "TM"]),
    time_separator=st.sampled_from([" ", ", ", ",", " | ", ":"]),
    joint_separator=st.sampled_from([" ", ", ", ",", "; ", " | "]),
    terminator=st.sampled_from(["", ";", "%;", "|"]),
    number_format=st.sampled_from(sorted(NUMBER_FORMATS)),
    unit=st.sampled_from(["rad", "deg"]),
)
joint_angles = st.tuples(*[st.floats(-10.0, 10.0)] * 6)


def close(wire_value: float, back: float, number_format: str, unit: str) -> bool:
    abs_tol, rel_tol = NUMBER_FORMATS[number_format]
    if unit == "deg":
        back, wire_value = math.degrees(back), math.degrees(wire_value)
    return math.isclose(back, wire_value, rel_tol=rel_tol + 1e-12, abs_tol=abs_tol * 1.0001 + 1e-12)


@FAST
@given(telemetry_formats, st.floats(0.0, 1e5), joint_angles)
def test_telemetry_round_trip_within_the_number_format(
    fmt: TelemetryFormat, t_s: float, q_rad: tuple[float, ...]
) -> None:
    line = format_telemetry(fmt, t_s, q_rad)
    assert line.endswith("\n") and decode_line(line.encode()) == line[:-1]
    t_back, q_back = parse_telemetry(fmt, line)
    abs_tol, rel_tol = NUMBER_FORMATS[fmt.number_format]
    assert math.isclose(t_back, t_s, rel_tol=rel_tol + 1e-12, abs_tol=abs_tol * 1.0001)
    assert all(close(q, b, fmt.number_format, fmt.unit) for q, b in zip(q_rad, q_back, strict=True))


@FAST
@given(telemetry_formats, st.floats(0.0, 1e5), joint_angles, st.data())
def test_telemetry_mutated_lines(
    fmt: TelemetryFormat, t_s: float, q_rad: tuple[float, ...], data: st.DataObject
) -> None:
    line = data.draw(mutated(st.just(format_telemetry(fmt, t_s, q_rad))))
    try:
        t_back, q_back = parse_telemetry(fmt, line)
    except BadLine:
        return
    assert math.isfinite(t_back) and len(q_back) == 6 and all(map(math.isfinite, q_back))


@FAST
@given(
    st.builds(
        IgripFormat,
        number_format=st.sampled_from(sorted(NUMBER_FORMATS)),
        separator=st.sampled_from([" ", ",", ", ", ";"]),
        unit=st.sampled_from(["rad", "deg"]),
        prefix=st.sampled_from(["", "J", "IGRIP joints"]),
    ),
    joint_angles,
    st.data(),
)
def test_igrip_round_trip_and_mutations(
    fmt: IgripFormat, q_rad: tuple[float, ...], data: st.DataObject
) -> None:
    line = format_igrip_line(q_rad, fmt)
    back = parse_igrip_line(line, fmt)
    assert all(close(q, b, fmt.number_format, fmt.unit) for q, b in zip(q_rad, back, strict=True))
    try:
        q_mutated = parse_igrip_line(data.draw(mutated(st.just(line))), fmt)
    except BadLine:
        return
    assert len(q_mutated) == 6 and all(map(math.isfinite, q_mutated))
