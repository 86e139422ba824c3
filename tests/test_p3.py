"""P3, the legacy IHM protocol: ``10``, ``100``, ``1000``, ``10000`` and the ``1000`` reply."""

from __future__ import annotations

import math
import re
import shlex
from pathlib import Path

import pytest

from rx90tui.protocols.errors import BadLine
from rx90tui.protocols.ihm_param import DEFAULT_PARAMS, PARAM_NAMES
from rx90tui.protocols.lines import MAX_LINE_BYTES, decode_line
from rx90tui.protocols.p3_ihm import (
    AskStates,
    MoveOrder,
    SetParams,
    SetPlatform,
    format_ihm_line,
    format_states_reply,
    parse_ihm_line,
    parse_states_reply,
)

PARAMS_11 = "10 0 1 3 1 0 0 0 0 0 1.0 0.0"
STATES_8 = "0 0 0 0 0 0 0 0"
GRAMMAR_VIOLATIONS = ["nan", "inf", "-inf", "0x10", "1_0", "1e", "--1", "1e999", "abc", "1,0"]


def bad_reason(line: str) -> str:
    with pytest.raises(BadLine) as caught:
        parse_ihm_line(line)
    return caught.value.reason


def params_line(**changes: str) -> str:
    tokens = PARAMS_11.split()[1:]
    for name, token in changes.items():
        tokens[PARAM_NAMES.index(name)] = token
    return "10 " + " ".join(tokens)


# --- 10: set the parameters ------------------------------------------------------------------


def test_10_sets_the_eleven_parameters_in_wire_order() -> None:
    cmd = parse_ihm_line("10 1 0 2 1 1 0 1 0 1 2.5 0.2")
    assert isinstance(cmd, SetParams)
    assert cmd.as_dict() == {
        "IHM_Telem": 1, "DREAMS_Telem": 0, "SiteM": 2, "RobotRX90": 1, "IGRIP": 1,
        "ABS_POS": 0, "ABS_ORI": 1, "Susp": 0, "ArtCart": 1, "CoefDem": 2.5, "Retard": 0.2,
    }  # fmt: skip
    assert [type(v) for v in cmd.values] == [int] * 9 + [float] * 2


def test_10_with_nineteen_values_ignores_the_states() -> None:
    with_states = parse_ihm_line(f"{PARAMS_11} 1 1 -1 0 1 0 0 1")
    assert with_states == parse_ihm_line(PARAMS_11)
    # ignored means not range-checked either: the daemon owns the states
    assert parse_ihm_line(f"{PARAMS_11} 5 0 0 0 0 0 0 99") == with_states


@pytest.mark.parametrize("bad", [*GRAMMAR_VIOLATIONS, "1.5"])
def test_10_trailing_states_must_still_be_integers_of_the_grammar(bad: str) -> None:
    reason = bad_reason(f"{PARAMS_11} 0 0 0 0 0 0 0 {bad}")
    assert reason.startswith(f"SockListen_Stat: token {bad!r}")


@pytest.mark.parametrize("count", [0, 1, 10, 12, 18, 20, 30])
def test_10_takes_11_or_19_values_only(count: int) -> None:
    line = "10 " + " ".join(["0"] * count)
    assert bad_reason(line) == f"expected 11 or 19 values after 10, got {count}"


def test_10_integer_fields_take_integral_reals() -> None:
    cmd = parse_ihm_line("10 0.0 1.0 3.0 1e0 0 0 0 0 0 1 0")
    assert cmd == parse_ihm_line(PARAMS_11)
    assert isinstance(cmd, SetParams)
    assert [type(v) for v in cmd.values] == [int] * 9 + [float] * 2


@pytest.mark.parametrize(
    ("name", "token", "reason"),
    [
        ("SiteM", "7", "SiteM must be one of (0, 1, 2, 3), got 7"),
        ("SiteM", "4", "SiteM must be one of (0, 1, 2, 3), got 4"),
        ("SiteM", "-1", "SiteM must be one of (0, 1, 2, 3), got -1"),
        ("IHM_Telem", "2", "IHM_Telem must be one of (0, 1), got 2"),
        ("Susp", "-1", "Susp must be one of (0, 1), got -1"),
        ("ArtCart", "1.5", "ArtCart: token '1.5' is not an integer (its value is not integral)"),
        ("CoefDem", "0", "CoefDem must be within [0.001, 100], got 0"),
        ("CoefDem", "-2", "CoefDem must be within [0.001, 100], got -2"),
        ("CoefDem", "101", "CoefDem must be within [0.001, 100], got 101"),
        ("Retard", "-0.1", "Retard must be within [0, 10], got -0.1"),
        ("Retard", "10.5", "Retard must be within [0, 10], got 10.5"),
    ],
)
def test_10_out_of_range_values_are_bad(name: str, token: str, reason: str) -> None:
    assert bad_reason(params_line(**{name: token})) == reason


@pytest.mark.parametrize(("name", "token"), [("CoefDem", "1e-3"), ("CoefDem", "100"),
                                             ("Retard", "0"), ("Retard", "10")])  # fmt: skip
def test_10_range_bounds_are_inclusive(name: str, token: str) -> None:
    cmd = parse_ihm_line(params_line(**{name: token}))
    assert isinstance(cmd, SetParams)
    assert cmd.as_dict()[name] == float(token)


@pytest.mark.parametrize("bad", GRAMMAR_VIOLATIONS)
@pytest.mark.parametrize("name", ["IHM_Telem", "SiteM", "CoefDem", "Retard"])
def test_10_tokens_outside_the_grammar_are_bad_and_named(bad: str, name: str) -> None:
    assert bad_reason(params_line(**{name: bad})).startswith(f"{name}: token {bad!r}")


@pytest.mark.parametrize("token", ["1.", ".5", "+.5e-3", "5E-1", "+1"])
def test_10_reals_in_every_spelling_of_the_grammar(token: str) -> None:
    cmd = parse_ihm_line(params_line(Retard=token))
    assert isinstance(cmd, SetParams)
    assert cmd.as_dict()["Retard"] == float(token)


@pytest.mark.parametrize(
    "line",
    [
        "10\t0\t1\t3\t1\t0\t0\t0\t0\t0\t1.0\t0.0",
        "  10   0 1 3 1    0 0 0 0 0 1.0 0.0   ",
        "10 0 1 3 1 0 0 0 0 0 1.0 0.0\r\n",
        "10 \t 0 1 3 1 0 0 0 0 0 1.0 0.0 \n",
    ],
)
def test_tabs_multiple_spaces_and_crlf_are_accepted(line: str) -> None:
    assert parse_ihm_line(line) == parse_ihm_line(PARAMS_11)


# --- 100: set a platform's address -----------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "cmd"),
    [
        ("100 0 5001 tabasco", SetPlatform(0, 5001, "tabasco")),
        ("100 2 5003 satan", SetPlatform(2, 5003, "satan")),
        ("100 4 7032 127.0.0.1", SetPlatform(4, 7032, "127.0.0.1")),
        ("100 4 65535 my-host.lab.example", SetPlatform(4, 65535, "my-host.lab.example")),
        ("100 1.0 1 a", SetPlatform(1, 1, "a")),
        ("100 3 7031 " + "a" * 29, SetPlatform(3, 7031, "a" * 29)),
        ("100 0 5001 Tabasco2", SetPlatform(0, 5001, "Tabasco2")),
    ],
)
def test_100_sets_a_platform_address(line: str, cmd: SetPlatform) -> None:
    assert parse_ihm_line(line) == cmd


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("100 0 0 tabasco", "Port must be within 1..65535, got 0"),
        ("100 0 70000 tabasco", "Port must be within 1..65535, got 70000"),
        ("100 0 -5 tabasco", "Port must be within 1..65535, got -5"),
        ("100 0 5001.5 tabasco", "Port: token '5001.5' is not an integer (its value is not integral)"),
        ("100 5 5001 tabasco", "N must be one of 0..4 (0 Opto, 1 FoB, 2 Souris, 3 Ihm, 4 DREAMS), got 5"),  # room in the original's table, never assigned
        ("100 9 5000 host", "N must be one of 0..4 (0 Opto, 1 FoB, 2 Souris, 3 Ihm, 4 DREAMS), got 9"),
        ("100 10 5001 tabasco", "N must be one of 0..4 (0 Opto, 1 FoB, 2 Souris, 3 Ihm, 4 DREAMS), got 10"),
        ("100 -1 5001 tabasco", "N must be one of 0..4 (0 Opto, 1 FoB, 2 Souris, 3 Ihm, 4 DREAMS), got -1"),
        ("100 nan 5001 tabasco", "N: token 'nan' is not an integer"),
        ("100 0 5001", "expected 3 values after 100 (N Port AddIP), got 2"),
        ("100 0 5001 tabasco extra", "expected 3 values after 100 (N Port AddIP), got 4"),
        ("100", "expected 3 values after 100 (N Port AddIP), got 0"),
        ("100 0 5001 " + "a" * 30, "AddIP must be at most 29 characters (the original's char[30]), got 30"),
    ],
)  # fmt: skip
def test_100_bad_lines(line: str, reason: str) -> None:
    assert bad_reason(line) == reason


@pytest.mark.parametrize(
    "host",
    ["a_b", "-a", "a-", "a..b", "tabasco.", ".tabasco", "::1", "[::1]", "256.1.1.1",
     "01.2.3.4", "1.2.3", "123", "1.2.3.4.5", "host:80", "h\u00f4te", "a/b"],
)  # fmt: skip
def test_100_host_must_be_ipv4_or_an_rfc1123_name(host: str) -> None:
    assert "AddIP" in bad_reason(f"100 0 5001 {host}")


# --- 1000: ask for the states ----------------------------------------------------------------


@pytest.mark.parametrize("line", ["1000", "1000 ", " 1000\t", "1000\r\n", "1000 \n"])
def test_1000_asks_for_the_states(line: str) -> None:
    assert parse_ihm_line(line) == AskStates()


def test_1000_takes_nothing_else() -> None:
    assert bad_reason("1000 1") == "expected no values after 1000, got 1"


# --- 10000: move order -----------------------------------------------------------------------


def test_10000_joint_move() -> None:
    cmd = parse_ihm_line("10000 0 0 -1.5708 1.5708 0 0.5 0 2")
    assert cmd == MoveOrder(0, (0.0, -1.5708, 1.5708, 0.0, 0.5, 0.0), 2.0)


def test_10000_cartesian_move_metres_radians() -> None:
    cmd = parse_ihm_line("10000 1 0.5 0.1 0.3 3.14159 0 0 1.5\n")
    assert cmd == MoveOrder(1, (0.5, 0.1, 0.3, 3.14159, 0.0, 0.0), 1.5)
    assert parse_ihm_line("10000 1.0 0.5 0.1 0.3 3.14159 0 0 1.5") == cmd


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("10000 0 0 0 0 0 0 0 -1", "tps must be > 0 seconds, got -1.0"),
        ("10000 0 0 0 0 0 0 0 0", "tps must be > 0 seconds, got 0.0"),
        ("10000 0 0 0 0 0 0 0 -0.0", "tps must be > 0 seconds, got -0.0"),
        ("10000 0 0 0 0 0 0 0 1e999", "tps: token '1e999' overflows a double"),
        ("10000 0 0 0 0 0 0 0 nan", "tps: token 'nan' is not a number"),
        ("10000 2 0 0 0 0 0 0 1", "type must be 0 (joints) or 1 (Cartesian), got 2"),
        ("10000 0.5 0 0 0 0 0 0 1", "type: token '0.5' is not an integer (its value is not integral)"),
        ("10000 0 0 0 inf 0 0 0 1", "V3: token 'inf' is not a number"),
        ("10000 0 0 0 0 0 0 1", "expected 8 values after 10000 (type V1..V6 tps), got 7"),
        ("10000 0 0 0 0 0 0 0 1 1", "expected 8 values after 10000 (type V1..V6 tps), got 9"),
        ("10000", "expected 8 values after 10000 (type V1..V6 tps), got 0"),
    ],
)  # fmt: skip
def test_10000_bad_lines(line: str, reason: str) -> None:
    assert bad_reason(line) == reason


# --- the first token -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "token", ["11", "1", "0", "abc", "+10", "-10", "010", "10.0", "1e1", "1000.", "01000", "TM"]
)
def test_an_unknown_first_token_is_bad(token: str) -> None:
    assert bad_reason(f"{token} 0 0 0") == (
        f"unknown command {token!r}: the first token must be 10, 100, 1000 or 10000"
    )


@pytest.mark.parametrize("line", ["", "   ", "\t", "\n", "\r\n"])
def test_an_empty_line_is_bad(line: str) -> None:
    assert bad_reason(line) == "empty line"


# --- framing: what a server does with the bytes before parsing -------------------------------


def test_a_line_over_4_kib_is_bad_even_if_its_fields_are_good() -> None:
    padded = PARAMS_11 + " " * (MAX_LINE_BYTES + 1 - len(PARAMS_11))
    assert parse_ihm_line(padded) == parse_ihm_line(PARAMS_11)
    with pytest.raises(BadLine, match="over the 4096-byte limit"):
        decode_line(padded.encode() + b"\n")


def test_a_non_ascii_line_is_bad() -> None:
    with pytest.raises(BadLine, match="non-ASCII"):
        decode_line("100 0 5001 h\u00f4te\n".encode())


# --- formatting: the script client's side, and the 1000 reply --------------------------------


@pytest.mark.parametrize(
    ("cmd", "line"),
    [
        (SetParams.from_mapping(DEFAULT_PARAMS), "10 0 1 3 1 0 0 0 0 0 1.0 0.0\n"),
        (SetParams((1, 1, 0, 1, 0, 1, 1, 0, 1, 0.1, 1e-05)), "10 1 1 0 1 0 1 1 0 1 0.1 1e-05\n"),
        (SetPlatform(0, 5001, "tabasco"), "100 0 5001 tabasco\n"),
        (AskStates(), "1000\n"),
        (MoveOrder(0, (0, -1.5, 1.5, 0, 0.5, 0), 2), "10000 0 0.0 -1.5 1.5 0.0 0.5 0.0 2.0\n"),
    ],
)
def test_format_ihm_line_writes_the_wire_line_and_reads_back(cmd: object, line: str) -> None:
    assert format_ihm_line(cmd) == line  # type: ignore[arg-type]
    assert parse_ihm_line(line) == cmd


def test_commands_cannot_be_built_out_of_range() -> None:
    with pytest.raises(BadLine, match="Port"):
        SetPlatform(0, 0, "tabasco")
    with pytest.raises(BadLine, match="tps"):
        MoveOrder(0, (0.0,) * 6, 0.0)
    with pytest.raises(BadLine, match="finite"):
        MoveOrder(1, (0.0, 0.0, math.nan, 0.0, 0.0, 0.0), 1.0)
    with pytest.raises(BadLine, match="SiteM"):
        SetParams.from_mapping({**DEFAULT_PARAMS, "SiteM": 7})
    with pytest.raises(BadLine, match="missing"):
        SetParams.from_mapping({"SiteM": 3})
    with pytest.raises(BadLine, match="must be a number"):
        SetParams(("1",) * 11)


def test_the_states_reply_is_eight_integers_on_one_line() -> None:
    assert format_states_reply([1, 1, 0, 0, 1, 0, 0, -1]) == "1 1 0 0 1 0 0 -1\n"
    assert format_states_reply([True, False, 0, 0, 0, 0, 0, 1]) == "1 0 0 0 0 0 0 1\n"


def test_the_states_reply_with_all_nineteen_fields() -> None:
    values = (0, 1, 3, 1, 0, 0, 0, 0, 0, 1.0, 0.25, 1, 1, 0, 0, 0, 0, 0, 0)
    line = format_states_reply(values)
    assert line == "0 1 3 1 0 0 0 0 0 1.0 0.25 1 1 0 0 0 0 0 0\n"
    assert parse_states_reply(line) == values


def test_the_states_reply_refuses_other_counts_and_non_finite_values() -> None:
    with pytest.raises(ValueError, match="8 or 19"):
        format_states_reply([0] * 7)
    with pytest.raises(ValueError, match="non-finite"):
        format_states_reply([0, 1, 3, 1, 0, 0, 0, 0, 0, math.inf, 0.0] + [0] * 8)


def test_parse_states_reply_checks_each_state() -> None:
    assert parse_states_reply(STATES_8 + "\n") == (0,) * 8
    with pytest.raises(BadLine, match="RX90_Stat must be one of"):
        parse_states_reply("2 0 0 0 0 0 0 0")
    with pytest.raises(BadLine, match="expected 8 or 19 values"):
        parse_states_reply("0 0 0")


# --- docs/protocols.md: what the README reader pastes must behave as written -----------------

DOCS = Path(__file__).resolve().parents[1] / "docs" / "protocols.md"


def doc_section(title: str) -> str:
    text = DOCS.read_text(encoding="utf-8")
    start = text.index(title)
    end = text.find("\n## ", start + len(title))
    return text[start : end if end != -1 else len(text)]


def test_every_documented_example_is_a_good_ihm_line() -> None:
    examples = [
        shlex.split(line)[2:]
        for line in doc_section("### Examples to paste").splitlines()
        if line.startswith("rx90tui ihm ")
    ]
    assert len(examples) >= 6
    for arguments in examples:
        for line in arguments:
            cmd = parse_ihm_line(decode_line(line.encode() + b"\n"))  # raises BadLine if bad
            assert isinstance(cmd, SetParams | SetPlatform | AskStates | MoveOrder)


def test_every_documented_bad_line_is_rejected_with_the_documented_reason() -> None:
    lines_table = doc_section("## Bad input").split("the framing rules")[0]
    rows = re.findall(r"^\| `([^`]+)` \| `([^`]+)` \|$", lines_table, re.M)
    assert len(rows) >= 20
    for line, reason in rows:
        assert bad_reason(line) == reason, line
