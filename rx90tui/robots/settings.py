"""``[robot]``: which robot backend drives the arm, and how the V+ serial link behaves."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rx90tui.errors import ConfigError
from rx90tui.settings_util import parse_table, setting

BACKENDS = ("sim", "vplus", "stream")
STREAM_UNITS = ("rad", "deg")
#: The default setpoint line of ``--robot stream``: the time, then six joints.
STREAM_FORMAT = "{t:.4f} {q1:.6f} {q2:.6f} {q3:.6f} {q4:.6f} {q5:.6f} {q6:.6f}"
TELEOP_MODES = ("moves", "stream")
BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)


def _program_name(key: str, value: Any, source: str | None) -> str:
    if not isinstance(value, str) or not value.isidentifier():
        raise ConfigError(key, "must be a V+ program name (letters, digits, _)", source)
    return value


@dataclass(frozen=True)
class RobotSettings:
    """The ``[robot]`` table. Times s, speed % of the controller's maximum."""

    backend: str = setting(
        "sim",
        choices=BACKENDS,
        doc='"sim": the simulated arm; "vplus": a Stäubli controller, V+ terminal; "stream": '
        "a real-time controller over TCP (one setpoint line per control cycle)",
    )
    device: str = setting("", doc="the serial port of the V+ terminal (e.g. /dev/ttyS0)")
    baud: int = setting(9600, choices=BAUDS, doc="8N1 (the controller's default: 9600)")
    command_timeout_s: float = setting(
        2.0, lo=0.01, hi=60.0, doc="a reply not finished by then: the controller is silent"
    )
    power_timeout_s: float = setting(
        30.0, lo=0.1, hi=600.0, doc="`en po`: time to press HIGH POWER on the controller"
    )
    calibrate_timeout_s: float = setting(
        120.0, lo=0.1, hi=600.0, doc="`calibrate` moves every joint: it takes a while"
    )
    wake_tries: int = setting(
        3, lo=1, hi=20, doc="bare CRs sent to get a prompt before the link is declared dead"
    )
    poll_period_s: float = setting(
        0.25, lo=0.01, hi=60.0, doc="`where` polls: the measured joints' refresh period"
    )
    speed_percent: float = setting(
        10.0, lo=0.1, hi=100.0, doc="`speed N` set at connect (the monitor speed)"
    )
    stream_period_s: float = setting(
        0.5, lo=0.01, hi=60.0, doc='teleop = "moves": at most one controller move this often'
    )
    teleop: str = setting(
        "moves",
        choices=TELEOP_MODES,
        doc='teleoperation: "moves" (one `do move` at a time, the arm stops at each) or '
        '"stream" (the rx90stream V+ program blends through setpoints; it must be loaded)',
    )
    stream_program: str = setting(
        "rx90stream", check=_program_name, doc='the V+ program `ex NAME` starts (teleop = "stream")'
    )
    calibrate_answer: str = setting("Y", doc="the answer to calibrate's Y/N question")
    not_calibrated_text: str = setting(
        "not calibrated", doc="in the `*` reply to a move before calibrate"
    )
    move_timeout_margin: float = setting(
        2.0,
        lo=1.0,
        hi=10.0,
        doc="a move's reply deadline: its time at the monitor speed (largest joint travel) × "
        "this + command_timeout_s (`do move` replies when the motion is done)",
    )
    arrival_tolerance_deg: float = setting(
        0.05, lo=0.001, hi=5.0, doc="`where` after a move: each joint this near the target"
    )
    # --- backend = "stream" (a real-time controller over TCP) ---
    host: str = setting("127.0.0.1", doc="the controller's address")
    port: int = setting(0, lo=0, hi=65535, doc="its port (required for the stream backend)")
    stream_format: str = setting(
        STREAM_FORMAT,
        check=lambda k, v, s: _check_stream_format(k, v, s),
        doc="one setpoint line: {t} (s) and {q1}..{q6}",
    )
    stream_units: str = setting("rad", choices=STREAM_UNITS, doc="the joints' unit on the wire")
    silence_timeout_s: float = setting(
        0.5, lo=0.01, hi=60.0, doc="no measured line for this long: the link is in fault"
    )
    connect_timeout_s: float = setting(2.0, lo=0.01, hi=60.0, doc="one connection attempt")
    reconnect_initial_s: float = setting(
        0.2, lo=0.01, hi=60.0, doc="backoff after a fault: first wait, doubled to the max"
    )
    reconnect_max_s: float = setting(5.0, lo=0.01, hi=60.0, doc="the backoff's longest wait")

    @property
    def real(self) -> bool:
        """A real arm (SPEC §6: ``RobotRX90`` starts at 0; power only on request)."""
        return self.backend != "sim"

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> RobotSettings:
        settings = parse_table(cls, "robot", table, source)
        if settings.backend == "vplus" and not settings.device:
            raise ConfigError("robot.device", "the vplus backend needs a serial device", source)
        if settings.backend == "stream" and not settings.port:
            raise ConfigError(
                "robot.port", "the stream backend needs the controller's port", source
            )
        return settings


def _check_stream_format(key: str, value: Any, source: str | None) -> str:
    """A Python format string with ``{t}`` and ``{q1}``..``{q6}``, printable ASCII, one line."""
    if not isinstance(value, str):
        raise ConfigError(key, "must be a string", source)
    try:
        text = value.format(t=1.0, q1=1.0, q2=2.0, q3=3.0, q4=4.0, q5=5.0, q6=6.0)
    except (KeyError, IndexError, ValueError) as exc:
        raise ConfigError(key, f"not a format of t, q1..q6: {exc!r}", source) from None
    if not all(f"{{q{i}" in value for i in range(1, 7)):
        raise ConfigError(key, "must contain {q1} .. {q6}", source)
    if not text.isascii() or not text.isprintable():
        raise ConfigError(key, "must give one line of printable ASCII", source)
    return value
