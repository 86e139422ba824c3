"""``[robot]``: which robot backend drives the arm, and how the V+ serial link behaves."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from rx90tui.errors import ConfigError
from rx90tui.settings_util import check_unknown, integer, real

BACKENDS = ("sim", "vplus", "stream")
STREAM_UNITS = ("rad", "deg")
#: The default setpoint line of ``--robot stream``: the time, then six joints.
STREAM_FORMAT = "{t:.4f} {q1:.6f} {q2:.6f} {q3:.6f} {q4:.6f} {q5:.6f} {q6:.6f}"
TELEOP_MODES = ("moves", "stream")
BAUDS = (1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200)


@dataclass(frozen=True)
class RobotSettings:
    """The ``[robot]`` table. Times s, speed % of the controller's maximum."""

    backend: str = "sim"  # "sim": the simulated arm; "vplus": a Stäubli controller, V+ terminal;
    # "stream": a real-time controller over TCP (one setpoint line per control cycle)
    device: str = ""  # the serial port of the V+ terminal (e.g. /dev/ttyS0)
    baud: int = 9600  # 8N1 (the controller's default: 9600)
    command_timeout_s: float = 2.0  # a reply not finished by then: the controller is silent
    power_timeout_s: float = 30.0  # `en po`: time to press HIGH POWER on the controller
    calibrate_timeout_s: float = 120.0  # `calibrate` moves every joint: it takes a while
    wake_tries: int = 3  # bare CRs sent to get a prompt before the link is declared dead
    poll_period_s: float = 0.25  # `where` polls: the measured joints' refresh period
    speed_percent: float = 10.0  # `speed N` set at connect (the monitor speed)
    stream_period_s: float = 0.5  # teleop = "moves": at most one controller move this often
    teleop: str = "moves"  # teleoperation: "moves" (one `do move` at a time, the arm stops at
    # each) or "stream" (the rx90stream V+ program blends through setpoints; it must be loaded)
    stream_program: str = "rx90stream"  # the V+ program started by `ex NAME` for teleop = "stream"
    calibrate_answer: str = "Y"  # the answer to calibrate's Y/N question
    not_calibrated_text: str = "not calibrated"  # in the `*` reply to a move before calibrate
    move_timeout_margin: float = 2.0  # a move's reply deadline: its time at the monitor speed
    # (largest joint travel) × this + command_timeout_s (`do move` replies when it is done)
    arrival_tolerance_deg: float = 0.05  # `where` after a move: each joint this near the target
    # --- backend = "stream" (a real-time controller over TCP) ---
    host: str = "127.0.0.1"  # the controller's address
    port: int = 0  # its port (required for the stream backend)
    stream_format: str = STREAM_FORMAT  # one setpoint line: {t} (s) and {q1}..{q6}
    stream_units: str = "rad"  # the joints' unit on the wire, both ways
    silence_timeout_s: float = 0.5  # no measured line for this long: the link is in fault
    connect_timeout_s: float = 2.0  # one connection attempt
    reconnect_initial_s: float = 0.2  # backoff after a fault: first wait, doubled to the max
    reconnect_max_s: float = 5.0

    @property
    def real(self) -> bool:
        """A real arm (SPEC §6: ``RobotRX90`` starts at 0; power only on request)."""
        return self.backend != "sim"

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> RobotSettings:
        check_unknown("robot", table, set(cls.__dataclass_fields__), source)
        kw: dict[str, Any] = {}
        for key, value in table.items():
            k = f"robot.{key}"
            if key == "backend":
                if value not in BACKENDS:
                    raise ConfigError(k, f"must be one of {', '.join(BACKENDS)}", source)
                kw[key] = value
            elif key == "teleop":
                if value not in TELEOP_MODES:
                    raise ConfigError(k, f"must be one of {', '.join(TELEOP_MODES)}", source)
                kw[key] = value
            elif key == "stream_program":
                if not isinstance(value, str) or not value.isidentifier():
                    raise ConfigError(k, "must be a V+ program name (letters, digits, _)", source)
                kw[key] = value
            elif key == "stream_units":
                if value not in STREAM_UNITS:
                    raise ConfigError(k, f"must be one of {', '.join(STREAM_UNITS)}", source)
                kw[key] = value
            elif key == "stream_format":
                kw[key] = _check_stream_format(k, value, source)
            elif key == "port":
                kw[key] = integer(k, value, source, 0, 65535)
            elif key in ("device", "host", "calibrate_answer", "not_calibrated_text"):
                if not isinstance(value, str):
                    raise ConfigError(k, "must be a string", source)
                kw[key] = value
            elif key == "baud":
                if value not in BAUDS:
                    raise ConfigError(k, f"must be one of {BAUDS}", source)
                kw[key] = int(value)
            elif key == "wake_tries":
                kw[key] = integer(k, value, source, 1, 20)
            elif key == "speed_percent":
                kw[key] = real(k, value, source, 0.1, 100.0)
            elif key == "move_timeout_margin":
                kw[key] = real(k, value, source, 1.0, 10.0)
            elif key == "arrival_tolerance_deg":
                kw[key] = real(k, value, source, 0.001, 5.0)
            elif key in ("power_timeout_s", "calibrate_timeout_s"):
                kw[key] = real(k, value, source, 0.1, 600.0)
            else:
                kw[key] = real(k, value, source, 0.01, 60.0)
        settings = cls(**kw)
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
