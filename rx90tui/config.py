"""Configuration: one TOML file, every key optional (SPEC §6, issue 2).

The defaults are those of the shipped ``config/rx90tui.toml`` (everything on 127.0.0.1); a
file holding only the ports is a valid configuration. A bad file raises one
:class:`~rx90tui.errors.ConfigError` naming the key and the problem, and nothing starts.

Sections:

- ``[daemon]`` — rates, limits, allow-lists, the ``1000`` reply's content, backoff.
- ``[params]`` — initial ``IHM_Param`` parameters (fields 1-11), by their legacy names.
- ``[platforms.<opto|fob|souris|ihm|dreams>]`` — ``host`` and ``port`` of each platform
  (for ``ihm`` and ``dreams`` the address the daemon listens on).
- ``[telemetry]`` — the P2 line's format (packet name, separators, number format, unit).
- ``[igrip]`` — the IGRIP mirror's ``host``/``port`` and line format.
- ``[arm]`` — the RX90 model, joint convention, limits, start pose (see docs/motion.md, "The arm").
- ``[teleop]`` — the teleoperation pipeline and its safety rules.
- ``[record]`` — session recording.
- ``[demo]`` — the in-process simulated master site of ``--demo``.
- ``[optotrak]`` — the Optotrak driver's rigid body (markers, fit rules; drivers/optotrak.py).
- ``[foxglove]`` — the live Foxglove view of ``--foxglove`` (see ``rx90tui.record.live``).
- ``[control]`` — the local control socket attached consoles use (control/settings.py).
- ``[ros2]`` — the cell on ROS 2 over DDS, ``--ros2`` (ros2/settings.py).
- ``[scene]`` — the cell's obstacles and the proximity rules (scene/settings.py,
  docs/scene.md); checked against the arm at READY here.
"""

from __future__ import annotations

import ipaddress
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rx90tui.core.holds import HOLD_SHOWS_AS
from rx90tui.core.platforms import (
    PLATFORM_KEYS,
    listen_addresses_clash,
    validate_host,
    validate_port,
)
from rx90tui.errors import ConfigError
from rx90tui.protocols.ihm_param import DEFAULT_PARAMS, PARAM_NAMES, ParamValueError, validate_param
from rx90tui.settings_util import boolean, check_unknown, integer, real

DEFAULT_PLATFORMS: dict[str, tuple[str, int]] = {
    "opto": ("127.0.0.1", 5001),
    "fob": ("127.0.0.1", 5002),
    "souris": ("127.0.0.1", 5003),
    "ihm": ("127.0.0.1", 7031),
    "dreams": ("127.0.0.1", 7032),
}

KNOWN_SECTIONS = {
    "daemon",
    "params",
    "platforms",
    "telemetry",
    "igrip",
    "arm",
    "teleop",
    "record",
    "demo",
    "optotrak",
    "robot",
    "foxglove",
    "control",
    "ros2",
    "scene",
}


@dataclass(frozen=True)
class DaemonSettings:
    """``[daemon]``: how the servers and loops behave."""

    telemetry_rate_hz: float = 50.0
    states_reply: str = "states"  # "states": the eight states; "all": all nineteen fields
    max_clients: int = 16  # per listening port
    client_buffer_bytes: int = 256 * 1024  # a telemetry client that lets more pile up is dropped
    ihm_allow: tuple[str, ...] = ()  # allow-list of client addresses (empty: any)
    dreams_allow: tuple[str, ...] = ()
    site_backoff_initial_s: float = 0.1
    site_backoff_max_s: float = 1.0  # a site that comes back is reconnected within 2 s
    real_arm: bool = False  # SPEC §6: on a real arm RobotRX90 always starts at 0
    log_file: str = ""  # also log to this file, rotated ("": no file; --log FILE overrides)
    log_max_bytes: int = 10_000_000  # rotate the log file at this size
    log_backups: int = 5  # rotated files kept (FILE.1 … FILE.5)
    # a legacy ``100 3|4 …`` line may move a listener off loopback only when this is true
    remote_listen: bool = False
    # true: a connection's first ``10`` line never releases Susp nor changes SiteM
    first_line_keeps_clutch: bool = False
    # what RX90_Stat says to a legacy client while a latched hold is on (core.holds)
    hold_shows_as: str = "fault"


@dataclass(frozen=True)
class DemoSettings:
    """``[demo]``: the simulated master site started in-process by ``--demo``."""

    site: str = "opto"  # which platform's address the simulated site serves
    rate_hz: float = 100.0
    amplitude_m: float = 0.08
    period_s: float = 8.0


@dataclass(frozen=True)
class Config:
    """The whole configuration, parsed and validated."""

    daemon: DaemonSettings = field(default_factory=DaemonSettings)
    params: dict[str, int | float] = field(default_factory=lambda: dict(DEFAULT_PARAMS))
    platforms: dict[str, tuple[str, int]] = field(default_factory=lambda: dict(DEFAULT_PLATFORMS))
    telemetry: Any = None  # TelemetryFormat
    igrip_address: tuple[str, int] = ("127.0.0.1", 7040)
    igrip: Any = None  # IgripFormat
    arm: Any = None  # ArmSettings
    teleop: Any = None  # TeleopSettings
    record: Any = None  # RecordSettings
    demo: DemoSettings = field(default_factory=DemoSettings)
    optotrak: Any = None  # BodyLayout
    robot: Any = None  # RobotSettings (the [robot] table: which backend drives the arm)
    foxglove: Any = None  # LiveSettings
    control: Any = None  # ControlSettings (the [control] table: the local control socket)
    ros2: Any = None  # Ros2Settings (the [ros2] table: the cell on ROS 2)
    scene: Any = None  # SceneSettings (the [scene] table: obstacles, proximity distances)
    source: str | None = None
    raw: dict[str, Any] = field(default_factory=dict)

    def to_mapping(self) -> dict[str, Any]:
        """The configuration in force, as a JSON/TOML-able mapping (for session headers)."""

        def plain(obj: Any) -> Any:
            if hasattr(obj, "to_mapping"):
                return obj.to_mapping()
            if hasattr(obj, "__dataclass_fields__"):
                return {k: plain(getattr(obj, k)) for k in obj.__dataclass_fields__}
            if isinstance(obj, dict):
                return {k: plain(v) for k, v in obj.items()}
            if isinstance(obj, tuple | list):
                return [plain(v) for v in obj]
            if isinstance(obj, Path):
                return str(obj)
            return obj

        return {
            "daemon": plain(self.daemon),
            "params": dict(self.params),
            "platforms": {k: {"host": h, "port": p} for k, (h, p) in self.platforms.items()},
            "telemetry": plain(self.telemetry),
            "igrip": {
                "host": self.igrip_address[0],
                "port": self.igrip_address[1],
                **(plain(self.igrip) or {}),
            },
            "arm": plain(self.arm),
            "teleop": plain(self.teleop),
            "record": plain(self.record),
            "demo": plain(self.demo),
            "optotrak": plain(self.optotrak),
            "robot": plain(self.robot),
            "foxglove": plain(self.foxglove),
            "ros2": plain(self.ros2),
            "scene": plain(self.scene),
            "source": self.source,
        }


def _check_host(key: str, value: Any, source: str | None) -> str:
    """The one address rule of the platform table (as for a ``100`` line), nothing stripped."""
    try:
        return validate_host(value, "host")
    except ValueError as exc:
        raise ConfigError(key, str(exc), source) from None


def _check_port(key: str, value: Any, source: str | None, listen: bool = False) -> int:
    """A port 1..65535; a listening port may also be 0 (any free port, shown once bound)."""
    try:
        return validate_port(value, "port", any_port=listen)
    except ValueError as exc:
        raise ConfigError(key, str(exc), source) from None


def _check_table(key: str, value: Any, source: str | None) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(key, "must be a table", source)
    return value


def _allow_list(key: str, value: Any, source: str | None) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(key, "must be a list of IP addresses or networks (strings)", source)
    for v in value:
        try:
            ipaddress.ip_network(v, strict=False)
        except ValueError:
            raise ConfigError(key, f"{v!r} is not an IP address or network", source) from None
    return tuple(value)


def _parse_daemon(table: dict[str, Any], source: str | None) -> DaemonSettings:
    d = DaemonSettings()
    known = set(DaemonSettings.__dataclass_fields__)
    check_unknown("daemon", table, known, source)
    kw: dict[str, Any] = {}
    for key, value in table.items():
        k = f"daemon.{key}"
        if key == "telemetry_rate_hz":
            kw[key] = real(k, value, source, 1.0, 1000.0)
        elif key == "states_reply":
            if value not in ("states", "all"):
                raise ConfigError(k, f'must be "states" or "all", got {value!r}', source)
            kw[key] = value
        elif key == "max_clients":
            kw[key] = integer(k, value, source, 1, 1024)
        elif key == "client_buffer_bytes":
            kw[key] = integer(k, value, source, 4096, 64 * 1024 * 1024)
        elif key in ("ihm_allow", "dreams_allow"):
            kw[key] = _allow_list(k, value, source)
        elif key in ("site_backoff_initial_s", "site_backoff_max_s"):
            kw[key] = real(k, value, source, 0.01, 1.9)
        elif key in ("real_arm", "remote_listen", "first_line_keeps_clutch"):
            kw[key] = boolean(k, value, source)
        elif key == "hold_shows_as":
            if value not in HOLD_SHOWS_AS:
                choices = ", ".join(f'"{c}"' for c in HOLD_SHOWS_AS)
                raise ConfigError(k, f"must be one of {choices}, got {value!r}", source)
            kw[key] = value
        elif key == "log_file":
            if not isinstance(value, str):
                raise ConfigError(k, "must be a file path (a string)", source)
            kw[key] = value
        elif key == "log_max_bytes":
            kw[key] = integer(k, value, source, 10_000, 1 << 40)
        elif key == "log_backups":
            kw[key] = integer(k, value, source, 0, 1000)
    d = DaemonSettings(**{**d.__dict__, **kw})
    if d.site_backoff_initial_s > d.site_backoff_max_s:
        raise ConfigError(
            "daemon.site_backoff_initial_s", "must not exceed site_backoff_max_s", source
        )
    return d


def _parse_params(table: dict[str, Any], source: str | None) -> dict[str, int | float]:
    params = dict(DEFAULT_PARAMS)
    check_unknown("params", table, set(PARAM_NAMES), source)
    for key, value in table.items():
        if isinstance(value, bool):
            value = int(value)
        if not isinstance(value, int | float):
            raise ConfigError(f"params.{key}", f"must be a number, got {value!r}", source)
        try:
            params[key] = validate_param(key, value)
        except ParamValueError as exc:
            raise ConfigError(f"params.{key}", str(exc), source) from None
    return params


def _parse_platforms(table: dict[str, Any], source: str | None) -> dict[str, tuple[str, int]]:
    platforms = dict(DEFAULT_PLATFORMS)
    check_unknown("platforms", table, set(PLATFORM_KEYS), source)
    for name, entry in table.items():
        entry = _check_table(f"platforms.{name}", entry, source)
        check_unknown(f"platforms.{name}", entry, {"host", "port"}, source)
        host, port = platforms[name]
        if "host" in entry:
            host = _check_host(f"platforms.{name}.host", entry["host"], source)
        if "port" in entry:
            port = _check_port(
                f"platforms.{name}.port", entry["port"], source, listen=name in ("ihm", "dreams")
            )
        platforms[name] = (host, port)
    # two listeners on one address would fail at start with "address already in use", as if
    # another program held the port: say which two keys clash instead
    if listen_addresses_clash(platforms["ihm"], platforms["dreams"]):
        host, port = platforms["dreams"]
        raise ConfigError(
            "platforms.dreams",
            f"listens on {host}:{port}, the address platforms.ihm listens on "
            f"({platforms['ihm'][0]}:{platforms['ihm'][1]}): give the two listeners "
            "different ports",
            source,
        )
    return platforms


def _parse_demo(table: dict[str, Any], source: str | None) -> DemoSettings:
    check_unknown("demo", table, set(DemoSettings.__dataclass_fields__), source)
    kw: dict[str, Any] = {}
    for key, value in table.items():
        k = f"demo.{key}"
        if key == "site":
            if value not in ("opto", "fob", "souris"):
                raise ConfigError(k, f'must be "opto", "fob" or "souris", got {value!r}', source)
            kw[key] = value
        elif key == "rate_hz":
            kw[key] = real(k, value, source, 1.0, 2000.0)
        elif key == "amplitude_m":
            kw[key] = real(k, value, source, 0.0, 0.5)
        elif key == "period_s":
            kw[key] = real(k, value, source, 0.5, 600.0)
    return DemoSettings(**kw)


def parse_config(data: dict[str, Any], source: str | None = None) -> Config:
    """Validate a parsed TOML document into a :class:`Config`, or raise ConfigError."""
    from rx90tui.arm.collision import validate_scene
    from rx90tui.arm.model import ArmModel
    from rx90tui.arm.settings import ArmSettings
    from rx90tui.control.settings import ControlSettings
    from rx90tui.drivers.optotrak import BodyLayout
    from rx90tui.protocols.p2_telemetry import IgripFormat, TelemetryFormat
    from rx90tui.record.settings import LiveSettings, RecordSettings
    from rx90tui.robots.settings import RobotSettings
    from rx90tui.ros2.settings import Ros2Settings
    from rx90tui.scene.settings import SceneSettings
    from rx90tui.teleop.settings import TeleopSettings

    for key in data:
        if key not in KNOWN_SECTIONS:
            raise ConfigError(
                key, f"unknown section (known: {', '.join(sorted(KNOWN_SECTIONS))})", source
            )
    sections = {k: _check_table(k, data.get(k, {}), source) for k in KNOWN_SECTIONS}
    igrip_table = dict(sections["igrip"])
    igrip_host = _check_host("igrip.host", igrip_table.pop("host", "127.0.0.1"), source)
    igrip_port = _check_port("igrip.port", igrip_table.pop("port", 7040), source)
    arm = ArmSettings.from_mapping(sections["arm"], source)
    teleop = TeleopSettings.from_mapping(sections["teleop"], source)
    scene = SceneSettings.from_mapping(sections["scene"], source, floor_z_m=teleop.floor_z_m)
    validate_scene(ArmModel(arm), scene, source)
    return Config(
        daemon=_parse_daemon(sections["daemon"], source),
        params=_parse_params(sections["params"], source),
        platforms=_parse_platforms(sections["platforms"], source),
        telemetry=TelemetryFormat.from_mapping(sections["telemetry"], source),
        igrip_address=(igrip_host, igrip_port),
        igrip=IgripFormat.from_mapping(igrip_table, source),
        arm=arm,
        teleop=teleop,
        record=RecordSettings.from_mapping(sections["record"], source),
        demo=_parse_demo(sections["demo"], source),
        optotrak=BodyLayout.from_mapping(sections["optotrak"], source),
        robot=RobotSettings.from_mapping(sections["robot"], source),
        foxglove=LiveSettings.from_mapping(sections["foxglove"], source),
        control=ControlSettings.from_mapping(sections["control"], source),
        ros2=Ros2Settings.from_mapping(sections["ros2"], source),
        scene=scene,
        source=source,
        raw=data,
    )


def load_config(path: str | Path | None) -> Config:
    """Read and validate a TOML configuration file (``None``: the built-in defaults)."""
    if path is None:
        return parse_config({}, None)
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError("(file)", f"cannot read: {exc.strerror or exc}", source) from None
    text = _config_text(raw, source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("(syntax)", f"not valid TOML: {exc}", source) from None
    except RecursionError:
        raise ConfigError(*_deepest_line(text), source) from None
    try:
        return parse_config(data, source)
    except RecursionError:  # a value nested deep, but within tomllib's reach
        raise ConfigError(*_deepest_line(text), source) from None


def _config_text(raw: bytes, source: str) -> str:
    """The file's text: UTF-8 (a UTF-8 byte-order mark is allowed), as TOML requires; else a
    :class:`ConfigError` saying where it is not, and what it looks like instead."""
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
            looks = "it is UTF-16 (it starts with a UTF-16 byte-order mark): save it as UTF-8"
        elif b"\0" in raw[:4096]:
            looks = "it holds NUL bytes: not a text file"
        else:
            looks = "TOML files are UTF-8 text"
        line = raw[: exc.start].count(b"\n") + 1
        problem = f"not UTF-8: byte 0x{raw[exc.start]:02x} on line {line}; {looks}"
        raise ConfigError("(file)", problem, source) from None


def _deepest_line(text: str) -> tuple[str, str]:
    """The key and the problem for a file nested too deep to read: the line with the most
    brackets, and the key it sets (``(line N)`` when it sets none)."""
    lines = text.splitlines() or [""]
    number = max(range(len(lines)), key=lambda i: lines[i].count("{") + lines[i].count("["))
    key = lines[number].split("=", 1)[0].strip() if "=" in lines[number] else ""
    shown = key[:40] if key and key[0] not in "[{" else f"(line {number + 1})"
    return shown, f"nested too deep to read (line {number + 1}); a configuration needs a few levels"
