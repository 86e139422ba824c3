"""The V+ monitor terminal's dialect, as pure functions: split the controller's output into
replies, recognise its prompt, its questions and its errors, parse ``where``, and format the
commands the link sends.

Facts (docs/real-arm.md; sources: ``sdobz/staubli_robot``
``staubli/robot/machine.py``, Colorado State's Adept V+ lab guide): a command ends with CR; the
controller echoes it, prints its output, then its prompt, a ``.`` **at the start of a line** (a
``.`` inside ``-0.5`` is not one); lines end LF or CRLF; columns may or may not be indented; an
error reply starts with ``*`` and may span several lines; ``calibrate`` asks a Y/N question.

Joints are in degrees (V+ convention), positions mm, angles degrees (Z-Y-Z Euler in World).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

#: The monitor prompt: a line holding only a dot (trailing spaces allowed).
_PROMPT = re.compile(r"^\.\s*$")
#: A question waiting for an answer: a line ending in ``?`` or offering ``(Y/N)``.
_QUESTION = re.compile(r"(\?\s*$)|(\(\s*y\s*/\s*n\s*\)\s*$)", re.IGNORECASE)


class VPlusReplyError(Exception):
    """The controller's output could not be understood (malformed ``where``, …)."""


@dataclass(frozen=True)
class Reply:
    """The controller's answer to one command, up to its prompt or its question.

    ``lines``: the output lines (echo removed, blank lines kept out); ``error``: the ``*``
    error text (its lines joined) or None; ``question``: the question line when the reply
    stopped at one (the controller waits for an answer), else None; ``stray``: lines printed
    before the echo (unsolicited messages, e.g. an E-stop report).
    """

    command: str
    lines: tuple[str, ...]
    error: str | None = None
    question: str | None = None
    stray: tuple[str, ...] = field(default=())
    echoed: bool = False  # the controller echoed the command
    interrupted: bool = False  # Ctrl-C went out while the command was in flight
    #: wall seconds from the command's write to its reply's end, on the link's thread: the
    #: controller's time for a ``do move`` (with the line's, not the event loop's, delays)
    elapsed_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.error is None


def normalise(text: str) -> str:
    """Both line endings (CRLF, lone CR, LF) to LF."""
    return text.replace("\r\n", "\n").replace("\r", "\n")


def is_prompt(line: str) -> bool:
    """True for the monitor prompt: a ``.`` at the start of a line, alone."""
    return bool(_PROMPT.match(line))


def is_question(line: str) -> bool:
    return bool(_QUESTION.search(line.strip()))


def split_reply(command: str, text: str, *, expect_echo: bool = False) -> tuple[Reply, str] | None:
    """The reply to ``command`` at the head of ``text`` (all the controller printed since the
    command was sent), and what follows it; None while it is incomplete.

    A reply ends at a prompt line (complete or as the pending partial line) or at a question
    (a partial line that asks). The echo is the first line equal to the command (compared
    case-insensitively, spaces squeezed); lines before it are stray output.

    The echo is tolerated, not required (the real driver discards one line per command,
    whatever it is): without ``expect_echo`` a prompt ends the reply even when no echo came.
    ``expect_echo`` (the link has seen this controller echo) keeps a prompt that arrives
    before the echo as the end of stray output (an unsolicited message), not of the reply.
    """
    text = normalise(text)
    parts = text.split("\n")
    want = _squeeze(command)
    echoed = want == ""  # a bare CR (wake-up) has no echo to wait for
    stray: list[str] = []
    lines: list[str] = []
    consumed = 0
    for i, raw in enumerate(parts):
        last = i == len(parts) - 1
        consumed += len(raw) + (0 if last else 1)
        line = raw.strip()
        # the echo may follow the previous prompt on its line (".where")
        echo = line[1:] if line.startswith(".") else line
        if not echoed and not last and _squeeze(echo) == want:
            echoed = True
            if not expect_echo:
                lines, stray = [], stray + lines  # what came before the echo was not ours
            continue
        if is_prompt(line):
            if not echoed and expect_echo:
                # a prompt before our echo closes stray output (an earlier reply), not ours
                stray.append(line)
                continue
            return _make_reply(command, lines, None, stray, echoed), text[consumed:]
        answered = echoed or not expect_echo
        if last:
            if answered and line and is_question(line):
                return _make_reply(command, lines, line, stray, echoed), ""
            if answered and not line and lines and is_question(lines[-1]):
                # the question ended its line: nothing came after it, the controller waits
                return _make_reply(command, lines[:-1], lines[-1], stray, echoed), ""
            return None
        if not line:
            continue
        (lines if answered else stray).append(line)
    return None


def _make_reply(
    command: str, lines: list[str], question: str | None, stray: list[str], echoed: bool
) -> Reply:
    error_lines = _error_lines(lines)
    error = " ".join(error_lines) if error_lines else None
    kept = tuple(s for s in stray if s != ".")
    return Reply(command, tuple(lines), error, question, kept, echoed and command != "")


def _error_lines(lines: Sequence[str]) -> list[str]:
    """The error: from the first line that starts with ``*`` to the end of the reply."""
    for i, line in enumerate(lines):
        if line.startswith("*"):
            return list(lines[i:])
    return []


def _squeeze(text: str) -> str:
    return " ".join(text.lower().split())


@dataclass(frozen=True)
class Where:
    """A ``where`` read-out: the tool in World (mm, Z-Y-Z degrees), the hand, the joints (°)."""

    xyz_mm: tuple[float, float, float]
    ypr_deg: tuple[float, float, float]
    hand: float | None
    joints_deg: tuple[float, ...]


def parse_where(lines: Sequence[str]) -> Where:
    """Parse ``where``'s output (echo and prompt already removed): a header ``X Y Z y p r
    Hand``, its values, a header ``J1 … J6``, the joints. Raises :class:`VPlusReplyError`
    for anything else (a missing block, a short row, a value that is not a finite number)."""
    rows = [line.split() for line in lines if line.strip()]
    cart_at = _header_index(rows, ["x", "y", "z", "y", "p", "r"])
    joint_at = _header_index(rows, ["j1", "j2", "j3", "j4", "j5", "j6"])
    if cart_at is None or joint_at is None:
        raise VPlusReplyError(f"'where' output without its two headers: {list(lines)!r}")
    cart = _numbers(rows, cart_at + 1, "tool position")
    joints = _numbers(rows, joint_at + 1, "joint")
    if len(cart) not in (6, 7):
        raise VPlusReplyError(f"'where': {len(cart)} tool values, expected 6 or 7: {cart}")
    if len(joints) != 6:
        raise VPlusReplyError(f"'where': {len(joints)} joint values, expected 6: {joints}")
    return Where(
        (cart[0], cart[1], cart[2]),
        (cart[3], cart[4], cart[5]),
        cart[6] if len(cart) == 7 else None,
        tuple(joints),
    )


def _header_index(rows: list[list[str]], names: list[str]) -> int | None:
    for i, row in enumerate(rows):
        if [c.lower() for c in row[:6]] == names:
            return i
    return None


def _numbers(rows: list[list[str]], at: int, what: str) -> list[float]:
    if at >= len(rows):
        raise VPlusReplyError(f"'where': no {what} values after the header")
    return _finite_numbers(rows[at], f"'where': {what} value ")


def _finite_numbers(cells: list[str], context: str) -> list[float]:
    """Each cell as a finite number; :class:`VPlusReplyError` naming the first that is not
    (after ``context``: which reply, which value)."""
    values: list[float] = []
    for cell in cells:
        try:
            value = float(cell)
        except ValueError:
            raise VPlusReplyError(f"{context}{cell!r} is not a number") from None
        if not math.isfinite(value):
            raise VPlusReplyError(f"{context}{cell!r} is not finite")
        values.append(value)
    return values


def format_where(where: Where) -> list[str]:
    """``where``'s output as the controller prints it (for the emulator and the tests)."""
    hand = "" if where.hand is None else f" {where.hand:9.3f}"
    return [
        "",
        "     X         Y         Z         y         p         r      Hand",
        " ".join(f"{v:9.3f}" for v in (*where.xyz_mm, *where.ypr_deg)) + hand,
        "    J1        J2        J3        J4        J5        J6",
        " ".join(f"{v:9.3f}" for v in where.joints_deg),
    ]


#: The V+ terminal takes input lines of at most 80 characters (V+ Language User's Guide v17,
#: the terminal, p. 202): every command the link sends is formatted to fit.
MAX_LINE_CHARS = 80
#: Joints are sent with three decimals at most: a rounding error under 0.0005°.
SEND_DECIMALS = 3


def compact_number(value: float) -> str:
    """``value`` with at most three decimals and no trailing zeros (``-227.5``, ``0``)."""
    if not math.isfinite(value):
        raise ValueError(f"a value to send is not finite: {value!r}")
    text = f"{value:.{SEND_DECIMALS}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _numbers_text(values: Sequence[float]) -> str:
    return ",".join(compact_number(float(v)) for v in values)


def _fits(command: str) -> str:
    if len(command) > MAX_LINE_CHARS:
        raise ValueError(f"{len(command)} characters: longer than the V+ line ({command!r})")
    return command


#: The location variables the link sets (short names keep every line within 80 characters).
JOINT_VARIABLE = "#rxj"
POSE_VARIABLE = "rxp"
TOOL_VARIABLE = "rxtool"


def joint_move_commands(joints_deg: Sequence[float], variable: str = JOINT_VARIABLE) -> list[str]:
    """A joint move: ``do set #rxj = #PPOINT(j1,…,j6)`` then ``do move #rxj`` (degrees)."""
    if len(joints_deg) != 6:
        raise ValueError(f"six joints expected, got {len(joints_deg)}")
    return [
        _fits(f"do set {variable} = #PPOINT({_numbers_text(joints_deg)})"),
        f"do move {variable}",
    ]


def trans_text(xyz_mm: Sequence[float], ypr_deg: Sequence[float]) -> str:
    """``trans(x,y,z,y,p,r)``: a transformation, mm and Z-Y-Z degrees."""
    if len(xyz_mm) != 3 or len(ypr_deg) != 3:
        raise ValueError("a pose is three positions and three angles")
    return f"trans({_numbers_text([*xyz_mm, *ypr_deg])})"


def cartesian_move_commands(
    xyz_mm: Sequence[float], ypr_deg: Sequence[float], variable: str = POSE_VARIABLE
) -> list[str]:
    """A straight line: ``do set rxp = trans(x,y,z,y,p,r)`` then ``do moves rxp``."""
    return [_fits(f"do set {variable} = {trans_text(xyz_mm, ypr_deg)}"), f"do moves {variable}"]


def tool_commands(
    xyz_mm: Sequence[float], ypr_deg: Sequence[float], variable: str = TOOL_VARIABLE
) -> list[str]:
    """Set the controller's tool (as the real driver does: ``do set`` a transformation, then
    the ``TOOL`` monitor command), then read it back with ``LISTL``."""
    return [
        _fits(f"do set {variable} = {trans_text(xyz_mm, ypr_deg)}"),
        f"tool {variable}",
        f"listl {variable}",
    ]


def parse_listl(lines: Sequence[str]) -> tuple[float, ...]:
    """``LISTL``'s read-out of one transformation: the first row of six numbers (a name or
    a header may come before it). Raises :class:`VPlusReplyError`."""
    for line in lines:
        cells = line.replace(",", " ").split()
        try:
            values = [float(c) for c in cells]
        except ValueError:
            # a row that starts with the variable's name, then its six values
            try:
                values = [float(c) for c in cells[1:]]
            except ValueError:
                continue
        if len(values) == 6 and all(math.isfinite(v) for v in values):
            return tuple(values)
    raise VPlusReplyError(f"'listl': no six values in {list(lines)!r}")


# --- the streaming program's protocol (rx90tui/data/rx90stream.v2) ----------------------------
#: A setpoint line to the program: ``S j1 j2 j3 j4 j5 j6`` (degrees); ``Q`` ends the program.
STREAM_SETPOINT = "S"
STREAM_QUIT = "Q"
#: The program's reply to each setpoint: ``J j1 … j6``, the joints it measured (degrees).
STREAM_JOINTS = "J"


def stream_setpoint_line(joints_deg: Sequence[float]) -> str:
    """One setpoint for the streaming program (degrees, %.3f, space separated)."""
    if len(joints_deg) != 6:
        raise ValueError(f"six joints expected, got {len(joints_deg)}")
    _numbers_text(joints_deg)  # every value finite
    return STREAM_SETPOINT + " " + " ".join(f"{v:.3f}" for v in joints_deg)


def parse_stream_joints(line: str) -> tuple[float, ...]:
    """The program's ``J j1 … j6`` reply; :class:`VPlusReplyError` for anything else."""
    cells = line.split()
    if len(cells) != 7 or cells[0] != STREAM_JOINTS:
        raise VPlusReplyError(f"streaming program: expected 'J j1 … j6', got {line!r}")
    return tuple(_finite_numbers(cells[1:], "streaming program: "))


#: The program's hold (brake to rest, stay in the program).
STREAM_HOLD = "H"
#: What the program prints once it runs (``TYPE "rx90stream ready"``).
STREAM_READY = "rx90stream ready"
#: The longest setpoint line: ``S`` and six `` -270.000`` (9 characters each), then CR.
STREAM_SETPOINT_CHARS = 1 + 6 * 9 + 1
#: The longest reply: ``J`` and six values, then CR LF.
STREAM_REPLY_CHARS = 1 + 6 * 9 + 2
#: One setpoint's budget on the line: the setpoint, its echo (V+'s ``PROMPT`` may echo what
#: it reads: CR LF after it) and the reply, as if the line carried one direction at a time
#: (the worst case; RS-232 is full duplex, the emulator is not).
STREAM_BUDGET_CHARS = STREAM_SETPOINT_CHARS + (STREAM_SETPOINT_CHARS + 1) + STREAM_REPLY_CHARS


def stream_period_s(baud: int) -> float:
    """The shortest period between streamed setpoints the line carries at ``baud`` (8N1: ten
    bit times a character): 170 characters, 0.177 s (5.6/s) at 9600, 0.0443 s (22.6/s) at
    38400. The line's budget only: V+ plans one motion ahead, so the program's next ``MOVE``
    waits for the motion before it, and a setpoint's reply can come later than this (the
    rate is also at most one setpoint per motion; see ``rx90stream.v2``)."""
    return STREAM_BUDGET_CHARS * 10.0 / float(baud)
