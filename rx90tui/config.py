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
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rx90tui.arm.collision import validate_scene
from rx90tui.arm.model import ArmModel
from rx90tui.arm.settings import ArmSettings
from rx90tui.control.settings import ControlSettings
from rx90tui.core.holds import HOLD_SHOWS_AS
from rx90tui.core.platforms import (
    PLATFORM_KEYS,
    listen_addresses_clash,
    validate_host,
    validate_port,
)
from rx90tui.drivers.settings import BodyLayout
from rx90tui.errors import ConfigError
from rx90tui.protocols.ihm_param import DEFAULT_PARAMS, PARAM_NAMES, ParamValueError, validate_param
from rx90tui.protocols.p2_telemetry import IgripFormat, TelemetryFormat
from rx90tui.record.settings import LiveSettings, RecordSettings
from rx90tui.robots.settings import RobotSettings
from rx90tui.ros2.settings import Ros2Settings
from rx90tui.scene.settings import SceneSettings
from rx90tui.settings_util import check_unknown, parse_table, setting, text
from rx90tui.teleop.settings import TeleopSettings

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


def _allow_list(key: str, value: Any, source: str | None) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(key, "must be a list of IP addresses or networks (strings)", source)
    for v in value:
        try:
            ipaddress.ip_network(v, strict=False)
        except ValueError:
            raise ConfigError(key, f"{v!r} is not an IP address or network", source) from None
    return tuple(value)


@dataclass(frozen=True)
class DaemonSettings:
    """``[daemon]``: how the servers and loops behave."""

    telemetry_rate_hz: float = setting(50.0, lo=1.0, hi=1000.0, doc="P2 lines a second")
    states_reply: str = setting(
        "states",
        choices=("states", "all"),
        doc='the 1000 reply: "states", the eight states; "all", all nineteen fields',
    )
    max_clients: int = setting(16, lo=1, hi=1024, doc="clients per listening port")
    client_buffer_bytes: int = setting(
        256 * 1024,
        lo=4096,
        hi=64 * 1024 * 1024,
        doc="a telemetry client that lets more pile up is dropped (bytes)",
    )
    ihm_allow: tuple[str, ...] = setting(
        (), check=_allow_list, doc="IHM clients' allowed addresses or networks (empty: any)"
    )
    dreams_allow: tuple[str, ...] = setting(
        (), check=_allow_list, doc="DREAMS clients' allowed addresses or networks (empty: any)"
    )
    site_backoff_initial_s: float = setting(
        0.1, lo=0.01, hi=1.9, doc="the site client's first wait before reconnecting (s)"
    )
    site_backoff_max_s: float = setting(
        1.0, lo=0.01, hi=1.9, doc="its longest: a site that comes back is reconnected within 2 s"
    )
    real_arm: bool = setting(False, doc="SPEC §6: on a real arm RobotRX90 always starts at 0")
    log_file: str = setting(
        "",
        check=text("a file path"),
        doc='also log to this file, rotated ("": none; --log overrides)',
    )
    log_max_bytes: int = setting(
        10_000_000, lo=10_000, hi=1 << 40, doc="rotate the log file at this size (bytes)"
    )
    log_backups: int = setting(5, lo=0, hi=1000, doc="rotated files kept (FILE.1 … FILE.5)")
    remote_listen: bool = setting(
        False, doc="a legacy `100 3|4 …` line may move a listener off loopback"
    )
    first_line_keeps_clutch: bool = setting(
        False, doc="a connection's first `10` line never releases Susp nor changes SiteM"
    )
    hold_shows_as: str = setting(
        "fault",
        choices=tuple(HOLD_SHOWS_AS),
        doc="what RX90_Stat says to a legacy client while a latched hold is on (core.holds)",
    )

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> DaemonSettings:
        settings = parse_table(cls, "daemon", table, source)
        if settings.site_backoff_initial_s > settings.site_backoff_max_s:
            raise ConfigError(
                "daemon.site_backoff_initial_s", "must not exceed site_backoff_max_s", source
            )
        return settings


@dataclass(frozen=True)
class DemoSettings:
    """``[demo]``: the simulated master site started in-process by ``--demo``."""

    site: str = setting(
        "opto", choices=("opto", "fob", "souris"), doc="the platform the simulated site serves"
    )
    rate_hz: float = setting(100.0, lo=1.0, hi=2000.0, doc="samples a second")
    amplitude_m: float = setting(0.08, lo=0.0, hi=0.5, doc="the hand's circle's radius (m)")
    period_s: float = setting(8.0, lo=0.5, hi=600.0, doc="one turn of the circle (s)")

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> DemoSettings:
        return parse_table(cls, "demo", table, source)


@dataclass(frozen=True)
class Config:
    """The whole configuration, parsed and validated."""

    daemon: DaemonSettings = field(default_factory=DaemonSettings)
    params: dict[str, int | float] = field(default_factory=lambda: dict(DEFAULT_PARAMS))
    platforms: dict[str, tuple[str, int]] = field(default_factory=lambda: dict(DEFAULT_PLATFORMS))
    telemetry: TelemetryFormat = field(default_factory=TelemetryFormat)
    igrip_address: tuple[str, int] = ("127.0.0.1", 7040)
    igrip: IgripFormat = field(default_factory=IgripFormat)
    arm: ArmSettings = field(default_factory=ArmSettings)
    teleop: TeleopSettings = field(default_factory=TeleopSettings)
    record: RecordSettings = field(default_factory=RecordSettings)
    demo: DemoSettings = field(default_factory=DemoSettings)
    optotrak: BodyLayout = field(default_factory=BodyLayout)
    robot: RobotSettings = field(default_factory=RobotSettings)  # which backend drives the arm
    foxglove: LiveSettings = field(default_factory=LiveSettings)
    control: ControlSettings = field(default_factory=ControlSettings)  # the control socket
    ros2: Ros2Settings = field(default_factory=Ros2Settings)  # the cell on ROS 2
    scene: SceneSettings = field(default_factory=SceneSettings)  # obstacles, proximity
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


def parse_config(data: dict[str, Any], source: str | None = None) -> Config:
    """Validate a parsed TOML document into a :class:`Config`, or raise ConfigError."""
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
        daemon=DaemonSettings.from_mapping(sections["daemon"], source),
        params=_parse_params(sections["params"], source),
        platforms=_parse_platforms(sections["platforms"], source),
        telemetry=TelemetryFormat.from_mapping(sections["telemetry"], source),
        igrip_address=(igrip_host, igrip_port),
        igrip=IgripFormat.from_mapping(igrip_table, source),
        arm=arm,
        teleop=teleop,
        record=RecordSettings.from_mapping(sections["record"], source),
        demo=DemoSettings.from_mapping(sections["demo"], source),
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
