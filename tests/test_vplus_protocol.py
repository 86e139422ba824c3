"""The V+ terminal dialect as pure functions: replies, prompts, questions, errors, ``where``."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import ArmModel
from rx90tui.arm.rotations import matrix_to_zyz
from rx90tui.arm.settings import ArmSettings
from rx90tui.robots.vplus_protocol import (
    MAX_LINE_CHARS,
    VPlusReplyError,
    Where,
    cartesian_move_commands,
    format_where,
    joint_move_commands,
    parse_listl,
    parse_stream_joints,
    parse_where,
    split_reply,
    stream_setpoint_line,
    tool_commands,
)

WHERE_CRLF = (
    "where\r\n\r\n     X         Y         Z         y         p         r      Hand\r\n"
    "   -0.077     0.000   985.000   179.999     0.008   179.995     0.000\r\n"
    "    J1        J2        J3        J4        J5        J6\r\n"
    "    0.000   -90.001    89.993     0.000    -0.000    -0.005\r\n."
)


@pytest.mark.parametrize("text", [WHERE_CRLF, WHERE_CRLF.replace("\r\n", "\n")])
def test_where_parses_with_either_line_ending(text: str) -> None:
    reply, rest = split_reply("where", text)
    where = parse_where(reply.lines)
    assert where.joints_deg == (0.0, -90.001, 89.993, 0.0, -0.0, -0.005)
    assert where.xyz_mm == (-0.077, 0.0, 985.0)
    assert where.ypr_deg == (179.999, 0.008, 179.995)
    assert rest == "" and reply.ok


def test_reply_is_incomplete_until_the_prompt_and_a_dot_in_a_number_is_no_prompt() -> None:
    # the text cut anywhere before the final prompt is not a reply yet (partial lines)
    for cut in range(len(WHERE_CRLF) - 1):
        assert split_reply("where", WHERE_CRLF[:cut]) is None, WHERE_CRLF[:cut]
    assert split_reply("where", "where\r\n  -0.5   .5\r\n") is None


def test_unindented_columns_and_stray_output_before_the_echo() -> None:
    text = "*E-STOP asserted*\r\n.where\n\nX Y Z y p r Hand\n1 2 3 4 5 6 0\nJ1 J2 J3 J4 J5 J6\n1 2 3 4 5 6\n."
    reply, _ = split_reply("where", text)
    assert reply.stray == ("*E-STOP asserted*",)
    assert parse_where(reply.lines).joints_deg == (1, 2, 3, 4, 5, 6)


def test_an_error_reply_is_recognised_by_its_star_and_read_to_the_prompt() -> None:
    reply, _ = split_reply("do move #p", "do move #p\r\n*Robot not calibrated*\r\nsecond line\r\n.")
    assert not reply.ok
    assert reply.error == "*Robot not calibrated* second line"
    reply, _ = split_reply("speed 10", "speed 10\r\n.")
    assert reply.ok


@pytest.mark.parametrize("question", ["Calibrate the robot? (Y/N) ", "Calibrate? (Y/N)\r\n"])
def test_a_question_ends_the_reply_whether_or_not_its_line_ended(question: str) -> None:
    reply, _ = split_reply("calibrate", "calibrate\r\n" + question)
    assert reply.question is not None and reply.question.startswith("Calibrate")


@pytest.mark.parametrize(
    "lines",
    [
        ["X Y Z y p r Hand", "1 2 3 4 5 6"],  # no joint block
        ["X Y Z y p r Hand", "1 2 3 4 5 6", "J1 J2 J3 J4 J5 J6", "1 2 3 4 5"],  # short row
        ["X Y Z y p r Hand", "1 2 3 4 5 6", "J1 J2 J3 J4 J5 J6", "1 2 x 4 5 6"],  # not a number
        ["X Y Z y p r Hand", "1 2 3 4 5 6", "J1 J2 J3 J4 J5 J6", "1 2 nan 4 5 6"],
        ["X Y Z y p r Hand", "1 2 3", "J1 J2 J3 J4 J5 J6", "1 2 3 4 5 6"],
        ["J1 J2 J3 J4 J5 J6"],
    ],
)
def test_malformed_where_is_rejected_not_guessed(lines: list[str]) -> None:
    with pytest.raises(VPlusReplyError):
        parse_where(lines)


def test_where_round_trips_through_its_printed_form() -> None:
    where = Where((1.5, -2.25, 3.0), (10.0, 20.0, 30.0), 0.0, (1.0, -90.0, 90.0, 0.0, 5.5, -6.0))
    assert parse_where(format_where(where)) == where


def test_commands_are_compact_and_refuse_non_finite() -> None:
    assert joint_move_commands([0, -90, 90, 0, 0, 0.12345]) == [
        "do set #rxj = #PPOINT(0,-90,90,0,0,0.123)",
        "do move #rxj",
    ]
    assert cartesian_move_commands([1, 2, 3], [4, 5, 6]) == [
        "do set rxp = trans(1,2,3,4,5,6)",
        "do moves rxp",
    ]
    with pytest.raises(ValueError):
        joint_move_commands([0, 0, 0, 0, 0, float("nan")])
    assert stream_setpoint_line([1, 2, 3, 4, 5, 6]) == "S 1.000 2.000 3.000 4.000 5.000 6.000"
    assert parse_stream_joints("J 1 2 3 4 5 6") == (1, 2, 3, 4, 5, 6)
    with pytest.raises(VPlusReplyError):
        parse_stream_joints("J 1 2 3")


# --- lines of at most 80 characters (the V+ terminal's input limit, p. 202) --------------
_ARM = ArmSettings()
_JOINTS = st.tuples(
    *[
        st.floats(lo, hi, allow_nan=False)
        for lo, hi in zip(_ARM.joint_min_deg, _ARM.joint_max_deg, strict=True)
    ]
)


def _sent_values(command: str) -> list[float]:
    inside = command[command.index("(") + 1 : command.rindex(")")]
    return [float(v) for v in inside.split(",")]


@settings(max_examples=300, deadline=None)
@given(_JOINTS)
def test_every_joint_move_fits_the_line_and_rounds_under_a_thousandth_of_a_degree(q) -> None:
    commands = joint_move_commands(list(q))
    assert all(len(c) <= MAX_LINE_CHARS for c in commands), commands
    assert np.max(np.abs(np.array(_sent_values(commands[0])) - q)) < 0.001
    worst = [-159.123, -226.457, -51.123, -269.457, -104.457, -269.457]  # 8 characters each
    assert len(joint_move_commands(worst)[0]) <= MAX_LINE_CHARS


@settings(max_examples=300, deadline=None)
@given(_JOINTS)
def test_every_straight_line_target_in_the_workspace_fits_the_line(q) -> None:
    model = ArmModel(_ARM)
    pose = model.fk(np.radians(q))
    xyz = (pose.position_m * 1000.0).tolist()
    ypr = np.degrees(matrix_to_zyz(pose.rotation)).tolist()
    commands = cartesian_move_commands(xyz, ypr)
    assert all(len(c) <= MAX_LINE_CHARS for c in commands), commands
    assert np.max(np.abs(np.array(_sent_values(commands[0])) - [*xyz, *ypr])) < 0.001
    assert all(len(c) <= MAX_LINE_CHARS for c in tool_commands(xyz, ypr))


def test_the_longest_values_fit_and_a_line_over_80_is_refused() -> None:
    assert len(cartesian_move_commands([-1234.5678] * 3, [-179.9999] * 3)[0]) <= MAX_LINE_CHARS
    with pytest.raises(ValueError, match="longer than the V\\+ line"):
        joint_move_commands([-123456.789] * 6)


# --- echo tolerated, not required; CR LF or LF ---------------------------------------
@pytest.mark.parametrize("eol", ["\r\n", "\n"])
@pytest.mark.parametrize("echo", [True, False])
def test_where_and_moves_parse_with_or_without_echo(eol: str, echo: bool) -> None:
    where = Where((1.0, 2.0, 3.0), (4.0, 5.0, 6.0), 0.0, (1.0, -90.0, 90.0, 0.0, 5.5, -6.0))
    body = eol.join(format_where(where)) + eol + "."
    text = ("where" + eol if echo else "") + body
    reply, rest = split_reply("where", text)
    assert parse_where(reply.lines) == where and rest == "" and reply.echoed is echo
    reply, _ = split_reply("do move #rxj", ("do move #rxj" + eol if echo else "") + ".")
    assert reply.ok and reply.lines == ()
    reply, _ = split_reply(
        "do set #rxj = x", ("do set #rxj = x" + eol if echo else "") + "hm" + eol + "."
    )
    assert reply.lines == ("hm",) and reply.ok  # text without '*': the link's caller decides


def test_once_the_controller_echoes_a_prompt_before_the_echo_is_stray() -> None:
    text = (
        "*E-STOP*\r\n.\r\n.where\r\n"
        + "\r\n".join(
            format_where(Where((1.0, 2.0, 3.0), (4.0, 5.0, 6.0), 0.0, (1, 2, 3, 4, 5, 6)))
        )
        + "\r\n."
    )
    reply, _ = split_reply("where", text, expect_echo=True)
    assert reply.stray == ("*E-STOP*",)
    assert parse_where(reply.lines).joints_deg == (1, 2, 3, 4, 5, 6)


def test_listl_reads_six_values_with_or_without_the_name() -> None:
    assert parse_listl(["   1.000  2.000  3.000  0.000  90.000  0.000"]) == (1, 2, 3, 0, 90, 0)
    assert parse_listl(["rxtool", "rxtool 1 2 3 4 5 6"]) == (1, 2, 3, 4, 5, 6)
    with pytest.raises(VPlusReplyError):
        parse_listl(["*Undefined value*"])
