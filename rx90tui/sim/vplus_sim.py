"""A Stäubli V+ controller emulator on a pseudo-terminal: the stand-in for ``--robot vplus``.

It models the controller as the evidence shows it (the published driver that moves a real
RX90 over this terminal, ``sdobz/staubli_robot`` ``staubli/robot/machine.py``; the Adept V+
Language User's Guide v17): it echoes each command (or not: ``echo=False``), prints its
output, then the ``.`` prompt; lines end CR LF (or LF). ``en po`` (after the HIGH POWER line;
the emulated button is pressed after ``power_press_s``), ``dis po``, ``calibrate`` with its
Y/N question, ``speed N``, ``where`` in the real format (the tool's pose through the
controller's TOOL), ``do set`` of ``#PPOINT`` and ``trans`` variables, ``tool NAME`` and
``listl NAME``, ``abort``, the streaming program (``ex rx90stream``; see
``rx90tui/data/rx90stream.v2``), and:

- **``do move`` / ``do moves`` / ``do ready`` block**: the prompt comes when the motion is done
  (each joint at most ``speed``% of its VMAX, a smooth profile);
- while a command runs, the terminal reads **only Ctrl-C**: it aborts the command (the arm
  stops where it is) and the prompt follows; every other byte is type-ahead, read after the
  prompt;
- ``misread=True``: a controller that misread a command: ``do set`` and a move of a variable
  it does not know answer text **without** ``*`` and change nothing.

What the sources do not show is modelled as assumed, and listed in ``docs/real-arm.md``,
"Check on the controller", with the test to run there: the text Ctrl-C prints (here only the
prompt), what type-ahead does during a move (here: run after the prompt), the words of the
errors (``*Line too long*``, ``*Undefined value*``, ``*Location out of range*``, the
"not calibrated" refusal, the E-stop line), ``LISTL``'s layout (one row of six numbers), and
the smooth (cosine) profile of a move at the monitor speed.

Every byte in and out takes 10 bit times at ``baud``, as on the real 8N1 line, so the link's
throughput can be measured against it.

Joints in degrees (V+ convention), positions mm; times wall-clock seconds (it is a stand-in
for another machine, not part of the daemon).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import re
import select
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass

import numpy as np

from rx90tui.arm import ik
from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.rotations import matrix_to_zyz, zyz_to_matrix
from rx90tui.arm.settings import ArmSettings
from rx90tui.robots.vplus_protocol import (
    MAX_LINE_CHARS,
    STREAM_QUIT,
    STREAM_SETPOINT,
    Where,
    format_where,
    stream_setpoint_line,
)

log = logging.getLogger(__name__)

READY_DEG = (0.0, -90.0, 90.0, 0.0, 0.0, 0.0)
STREAM_PROGRAM = "rx90stream"
_NUMBER = r"\s*(-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*"
_SIX = ",".join([_NUMBER] * 6)
_SET_PPOINT = re.compile(rf"^do set (#\w+(?:\.\w+)?) = #ppoint\({_SIX}\)$")
_SET_TRANS = re.compile(rf"^do set (\w+(?:\.\w+)?) = trans\({_SIX}\)$")
_MOVE = re.compile(r"^do (move|moves) (#?\w+(?:\.\w+)?)$")
_TOOL = re.compile(r"^tool (\w+(?:\.\w+)?)$")
_LISTL = re.compile(r"^listl (#?\w+(?:\.\w+)?)$")
#: The controller's answer, without ``*``, to a command it misread (``misread=True``).
MISREAD_TEXT = "(command not understood: nothing done)"
CTRL_C = "\x03"


@dataclass
class _Segment:
    q_from: np.ndarray
    q_to: np.ndarray
    duration_s: float
    started: float | None = None


class VPlusEmulator:
    """An emulated controller on a new pty; :attr:`path` is the device to open."""

    def __init__(
        self,
        arm: ArmSettings | None = None,
        *,
        baud: int = 9600,
        powered: bool = False,
        calibrated: bool = False,
        power_press_s: float = 0.2,
        line_ending: str = "\r\n",
        start_deg: tuple[float, ...] | None = None,
        echo: bool = True,
        misread: bool = False,
    ) -> None:
        self.arm = arm or ArmSettings()
        # the controller's kinematics are of the flange; its TOOL (null until set) is its own
        self.model = ArmModel(
            dataclasses.replace(self.arm, tool_xyz_m=(0.0, 0.0, 0.0), tool_rpy_rad=(0.0, 0.0, 0.0))
        )
        self.echo = echo
        self.misread = misread
        self.tool = Pose(np.zeros(3), np.eye(3))  # tool in flange (m)
        self.tool_values: tuple[float, ...] = (0.0,) * 6  # as set: mm and Z-Y-Z degrees
        self._busy: str | None = None  # the command that holds the terminal (a move)
        self.interrupts = 0  # Ctrl-C received
        self.interrupt_times: list[float] = []  # time.monotonic() of each Ctrl-C received
        self.move_log: list[tuple[str, float, float | None]] = []  # (command, start, end)
        #: (time.monotonic(), line) as each input line's end arrived (type-ahead included)
        self.arrivals: list[tuple[float, str]] = []
        self.baud = int(baud)
        self.powered = powered
        self.calibrated = calibrated
        self.power_press_s = power_press_s
        self.eol = line_ending
        self.speed_percent = 10.0
        self._q = np.array(start_deg or self.arm.start_pose_deg, dtype=float)
        self._queue: deque[_Segment] = deque()
        self._vars: dict[str, tuple[str, tuple[float, ...]]] = {}
        self._streaming = False
        self._stream_target: np.ndarray | None = None
        self._stream_t: float | None = None
        self.silent = False  # true: reads and ignores everything (a controller that hangs)
        self.commands: list[str] = []  # every command line received, in order
        self.moves_started = 0
        self.stream_setpoints: list[tuple[float, ...]] = []
        self._lock = threading.Lock()
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no line discipline: bytes pass as they are
        self.path = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._inbuf = ""
        self._waiting_answer: str | None = None  # the question asked ("calibrate")

    # --- life --------------------------------------------------------------------------
    def start(self) -> VPlusEmulator:
        self._thread = threading.Thread(target=self._serve, name="vplus-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def drop_cable(self) -> None:
        """The cable pulled: the controller's end closes; the client's reads fail or go silent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        with contextlib.suppress(OSError):
            os.close(self._master)

    def say(self, text: str) -> None:
        """Print an unsolicited message (an E-stop report …) on the terminal."""
        self._write(self.eol + text + self.eol + ".")

    def estop(self) -> None:
        """The E-stop pressed on the controller: power off, motion stops, a message."""
        with self._lock:
            self._halt()
            self.powered = False
            self._busy = None  # a move in flight ends with the message and the prompt
        self.say("*E-STOP asserted: arm power is off*")

    # --- the arm -----------------------------------------------------------------------
    def joints_deg(self) -> tuple[float, ...]:
        """Where the emulated arm is now (degrees)."""
        with self._lock:
            self._advance(time.monotonic())
            return tuple(float(v) for v in self._q)

    @property
    def moving(self) -> bool:
        with self._lock:
            self._advance(time.monotonic())
            return bool(self._queue)

    def _advance(self, now: float) -> None:
        while self._queue:
            seg = self._queue[0]
            if seg.started is None:
                seg.started = now
            s = 1.0 if seg.duration_s <= 0 else (now - seg.started) / seg.duration_s
            if s >= 1.0:
                self._q = seg.q_to.copy()
                self._queue.popleft()
                if self._queue:
                    self._queue[0].started = seg.started + seg.duration_s
                continue
            # smooth (cosine) blend: zero speed at both ends, as a controller move stops
            w = 0.5 - 0.5 * math.cos(math.pi * s)
            self._q = seg.q_from + w * (seg.q_to - seg.q_from)
            return
        if self._streaming and self._stream_target is not None and self._stream_t is not None:
            dt = max(0.0, now - self._stream_t)
            step = np.asarray(self._max_speed_deg_s()) * dt
            delta = np.clip(self._stream_target - self._q, -step, step)
            self._q = self._q + delta
        self._stream_t = now

    def _max_speed_deg_s(self) -> np.ndarray:
        return np.asarray(self.arm.vmax_deg_s, dtype=float) * self.speed_percent / 100.0

    def _halt(self) -> None:
        self._advance(time.monotonic())
        self._queue.clear()
        self._stream_target = None

    def _queue_move(self, q_to: np.ndarray) -> str | None:
        if not self.powered:
            return "*Arm power is off*"
        if not self.calibrated:
            return "*Robot not calibrated*"
        lo, hi = np.asarray(self.arm.joint_min_deg), np.asarray(self.arm.joint_max_deg)
        if np.any(q_to < lo - 1e-6) or np.any(q_to > hi + 1e-6):
            return "*Location out of range*"
        self._advance(time.monotonic())
        q_from = self._queue[-1].q_to if self._queue else self._q.copy()
        # the cosine blend peaks at π/2 × the mean speed: keep the peak within the speed
        duration = float(np.max(np.abs(q_to - q_from) * (math.pi / 2) / self._max_speed_deg_s()))
        self._queue.append(_Segment(q_from, q_to.copy(), duration))
        self.moves_started += 1
        return None

    # --- the terminal ------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], 0.005 if self._busy else 0.05)
            except (OSError, ValueError):
                return
            try:
                if ready:
                    data = os.read(self._master, 1024)
                    if not data:
                        return
                    received = time.monotonic()
                    self._line_time(len(data))
                    if not self.silent:
                        self._take_input(data.decode("ascii", errors="replace"), received)
                self._finish_busy()
                self._run_lines()
            except OSError:
                return

    def _take_input(self, text: str, received: float) -> None:
        """Bytes from the terminal: Ctrl-C acts at once; the rest waits its turn."""
        for char in text:
            if char == CTRL_C:
                self.interrupts += 1
                self.interrupt_times.append(received)
                self._interrupt()
            else:
                if char in "\r\n":
                    tail = self._inbuf.replace("\n", "\r").rsplit("\r", 1)[-1]
                    self.arrivals.append((received, tail))
                self._inbuf += char

    def _interrupt(self) -> None:
        """Ctrl-C: abort the monitor command in progress (a move stops where it is)."""
        with self._lock:
            self._halt()
            if self._streaming:
                self._streaming = False
                self._stream_target = None
            busy, self._busy = self._busy, None
        if busy is not None:
            self._end_move_log()
        self._write(self.eol + ".")  # the prompt again, a command or not

    def _finish_busy(self) -> None:
        if self._busy is None:
            return
        with self._lock:
            self._advance(time.monotonic())
            if self._queue:
                return
            self._busy = None
        self._end_move_log()
        self._write(".")  # the move's prompt: the motion is done

    def _end_move_log(self) -> None:
        if self.move_log and self.move_log[-1][2] is None:
            command, start, _ = self.move_log[-1]
            self.move_log[-1] = (command, start, time.monotonic())

    def _run_lines(self) -> None:
        """Complete lines of type-ahead, one by one, while the terminal is free."""
        while self._busy is None and ("\r" in self._inbuf or "\n" in self._inbuf):
            cut = min(i for i in (self._inbuf.find("\r"), self._inbuf.find("\n")) if i >= 0)
            line, self._inbuf = self._inbuf[:cut], self._inbuf[cut + 1 :]
            if line == "" and self._inbuf.startswith("\n"):
                continue  # the LF of a CRLF
            self._on_line(line)

    def _line_time(self, nbytes: int) -> None:
        """Every byte takes 10 bit times on an 8N1 line."""
        time.sleep(nbytes * 10.0 / self.baud)

    def _write(self, text: str) -> None:
        data = text.encode("ascii")
        self._line_time(len(data))
        os.write(self._master, data)

    def _reply(self, lines: list[str], prompt: bool = True) -> None:
        if prompt:
            self._write("".join(line + self.eol for line in lines) + ".")
        else:  # a question: the cursor stays after it
            self._write(self.eol.join(lines))

    def _on_line(self, line: str) -> None:
        self.commands.append(line)
        if not self._streaming and self.echo:
            self._write(line + self.eol)  # the echo, before any output
        if self._streaming:
            self._stream_line(line)
            return
        command = " ".join(line.strip().lower().split())
        if len(line) > MAX_LINE_CHARS:  # the terminal's input limit (V+ User's Guide p. 202)
            self._reply(["*Line too long*"])
            return
        if self._waiting_answer is not None:
            self._waiting_answer = None
            if command in ("y", "yes"):
                with self._lock:
                    if not self.powered:
                        self._reply(["*Arm power is off*"])
                        return
                    self.calibrated = True
                    self._q = np.array(self._q)
                self._reply(["Calibration complete"])
            else:
                self._reply([])
            return
        with self._lock:
            lines, prompt = self._execute(command)
            if prompt == "busy":
                self._busy = command  # the prompt comes when the motion is done
                self.move_log.append((command, time.monotonic(), None))
        if prompt != "busy":
            self._reply(lines, bool(prompt))

    def _execute(self, command: str) -> tuple[list[str], bool | str]:
        """Output lines for a monitor command, and whether the prompt follows (``"busy"``:
        when the motion it started is done)."""
        if command == "":
            return [], True
        if command in ("en po", "enable power"):
            if not self.powered:
                self._write("Press HIGH POWER button on the controller" + self.eol)
                time.sleep(self.power_press_s)
                self.powered = True
            return [], True
        if command in ("dis po", "disable power"):
            self._halt()
            self.powered = False
            return [], True
        if command == "calibrate":
            if not self.powered:
                return ["*Arm power is off*"], True
            self._waiting_answer = "calibrate"
            return ["Calibrate the robot? (Y/N) "], False
        if command.startswith("speed"):
            parts = command.split()
            try:
                value = float(parts[1])
            except (IndexError, ValueError):
                return ["*Invalid argument*", "speed <percent>"], True
            if not 0.0 < value <= 100.0:
                return ["*Invalid argument*"], True
            self.speed_percent = value
            return [], True
        if command == "where":
            self._advance(time.monotonic())
            return format_where(self._where()), True
        if command == "abort":
            self._halt()
            return [], True
        if command == "do ready":
            problem = self._queue_move(np.asarray(READY_DEG))
            return ([problem], True) if problem else ([], "busy")
        if command in (f"ex {STREAM_PROGRAM}", f"execute {STREAM_PROGRAM}"):
            if not (self.powered and self.calibrated):
                return ["*Robot not ready: power and calibration needed*"], True
            self._halt()
            self._streaming = True
            self._stream_t = time.monotonic()
            return ["rx90stream ready", ""], False  # the program TYPEs it: a whole line
        m = _SET_PPOINT.match(command) or _SET_TRANS.match(command)
        if m:
            if self.misread:
                return [MISREAD_TEXT], True
            kind = "joints" if m.re is _SET_PPOINT else "trans"
            self._vars[m.group(1)] = (kind, tuple(float(v) for v in m.groups()[1:]))
            return [], True
        m = _MOVE.match(command)
        if m:
            problem = self._move(m.group(1), m.group(2))
            return ([problem], True) if problem else ([], "busy")
        m = _TOOL.match(command)
        if m:
            return self._set_tool(m.group(1)), True
        m = _LISTL.match(command)
        if m:
            if m.group(1) not in self._vars:
                return ["*Undefined value*"], True
            values = self._vars[m.group(1)][1]
            return [" ".join(f"{v:9.3f}" for v in values)], True
        return ["*Unknown command*"], True

    def _set_tool(self, name: str) -> list[str]:
        if name not in self._vars or self._vars[name][0] != "trans":
            return ["*Undefined value*"]
        values = self._vars[name][1]
        self.tool = Pose(np.asarray(values[:3]) / 1000.0, zyz_to_matrix(*np.radians(values[3:])))
        self.tool_values = tuple(values)
        return []

    def flange_for(self, tool_pose: Pose) -> Pose:
        """The flange pose that puts the controller's tool at ``tool_pose``."""
        rotation = tool_pose.rotation @ self.tool.rotation.T
        return Pose(tool_pose.position_m - rotation @ self.tool.position_m, rotation)

    def tool_pose(self) -> Pose:
        """Where the controller's tool is now (what ``where`` prints)."""
        flange = self.model.fk(np.radians(self._q))
        return Pose(
            flange.position_m + flange.rotation @ self.tool.position_m,
            flange.rotation @ self.tool.rotation,
        )

    def _move(self, how: str, name: str) -> str | None:
        """Start the move to variable ``name``; the problem that refuses it, if any."""
        if name not in self._vars:
            return MISREAD_TEXT if self.misread else "*Undefined value*"
        kind, values = self._vars[name]
        if kind == "joints":
            q_to = np.asarray(values)
        else:
            rotation = zyz_to_matrix(*np.radians(values[3:]))
            pose = self.flange_for(Pose(np.asarray(values[:3]) / 1000.0, rotation))
            near = self._queue[-1].q_to if self._queue else self._q
            try:
                q_to = np.degrees(ik.solve_nearest(self.model, pose, np.radians(near)))
            except ik.IKError:
                return "*Location not reachable*"
        return self._queue_move(q_to)

    def _where(self) -> Where:
        pose = self.tool_pose()
        ypr = np.degrees(matrix_to_zyz(pose.rotation))
        xyz = pose.position_m * 1000.0
        return Where(
            (float(xyz[0]), float(xyz[1]), float(xyz[2])),
            (float(ypr[0]), float(ypr[1]), float(ypr[2])),
            0.0,
            tuple(float(v) for v in self._q),
        )

    # --- the streaming program ---------------------------------------------------------
    def _stream_line(self, line: str) -> None:
        cells = line.split()
        with self._lock:
            self._advance(time.monotonic())
            if cells and cells[0] == STREAM_QUIT:
                self._streaming = False
                self._stream_target = None
                self._write(self.eol + ".")
                return
            if cells and cells[0] == "H":
                self._stream_target = None
            elif cells and cells[0] == STREAM_SETPOINT and len(cells) == 7:
                try:
                    target = np.array([float(c) for c in cells[1:]])
                except ValueError:
                    self._write("*bad setpoint*" + self.eol)
                    return
                if not self.powered:
                    self._write("*Arm power is off*" + self.eol)
                    return
                self._stream_target = target
                self.stream_setpoints.append(tuple(target.tolist()))
            else:
                self._write("*bad setpoint*" + self.eol)
                return
            joints = stream_setpoint_line(self._q).replace(STREAM_SETPOINT, "J", 1)
        self._write(joints + self.eol)
