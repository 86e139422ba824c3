"""The V+ terminal dialect as pure functions: replies, prompts, questions, errors, ``where``."""

from __future__ import annotations

import pytest

from rx90tui.robots.vplus_protocol import (
    VPlusReplyError,
    Where,
    cartesian_move_commands,
    format_where,
    joint_move_commands,
    parse_stream_joints,
    parse_where,
    split_reply,
    stream_setpoint_line,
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


def test_commands_are_formatted_with_three_decimals_and_refuse_non_finite() -> None:
    assert joint_move_commands([0, -90, 90, 0, 0, 0.12345]) == [
        "do set #rx90j = #PPOINT(0.000, -90.000, 90.000, 0.000, 0.000, 0.123)",
        "do move #rx90j",
    ]
    assert cartesian_move_commands([1, 2, 3], [4, 5, 6])[1] == "do moves rx90p"
    with pytest.raises(ValueError):
        joint_move_commands([0, 0, 0, 0, 0, float("nan")])
    assert stream_setpoint_line([1, 2, 3, 4, 5, 6]) == "S 1.000 2.000 3.000 4.000 5.000 6.000"
    assert parse_stream_joints("J 1 2 3 4 5 6") == (1, 2, 3, 4, 5, 6)
    with pytest.raises(VPlusReplyError):
        parse_stream_joints("J 1 2 3")
