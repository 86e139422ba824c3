"""``[ros2]``: the cell on ROS 2 over DDS (see :mod:`rx90tui.ros2`).

``enabled`` (false; ``--ros2`` turns it on); ``domain_id`` (the ``ROS_DOMAIN_ID`` environment
variable when set, else 0); ``namespace`` ("": topics at the root; "/cell1": ``/cell1/joint_states``);
``frame_prefix`` (prepended to every frame id of ``/tf``, as robot_state_publisher's parameter);
``joint_rate_hz`` (100), ``tf_rate_hz`` (30, RViz's frame rate), ``diagnostics_rate_hz`` (1);
``interfaces`` (["lo"]: DDS stays on this machine) with ``allow_remote`` (false: any other
interface is refused) and ``peers`` (unicast discovery peers beyond 127.0.0.1);
``accept_commands`` (false: every command topic is ignored); ``master_site`` (the platform slot,
"opto", "fob" or "souris", whose samples come from ROS 2 instead of its TCP site; "": none);
``incoming_command_timeout_s`` (0.1, as MoveIt Servo's parameter); ``servo_rate_hz`` (100).
An explicit ``CYCLONEDDS_URI`` in the environment wins over ``interfaces``/``peers``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

from rx90tui.errors import ConfigError
from rx90tui.settings_util import parse_table, setting

#: DDS domain ids a ROS 2 participant may use (ROS 2 "The ROS_DOMAIN_ID": 0..232 on Linux).
MAX_DOMAIN_ID = 232
#: Interface names that keep DDS on this machine.
LOOPBACK_INTERFACES = frozenset({"lo", "lo0", "127.0.0.1", "localhost"})
#: The slots a ROS 2 master site may take (their SiteM numbers keep their legacy meaning).
MASTER_SITES = ("opto", "fob", "souris")


def default_domain_id() -> int:
    """``ROS_DOMAIN_ID`` when it holds a valid id, else 0 (as ROS 2 does)."""
    value = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if value.isdigit() and int(value) <= MAX_DOMAIN_ID:
        return int(value)
    return 0


def _name(key: str, value: Any, source: str | None, what: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(key, f"must be {what} (a string), got {value!r}", source)
    allowed = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_/")
    bad = sorted(set(value) - allowed)
    if bad:
        raise ConfigError(
            key, f"{what} may hold letters, digits, _ and / only, got {value!r}", source
        )
    return value


def _namespace(key: str, value: Any, source: str | None) -> str:
    name = _name(key, value, source, "a ROS namespace").strip("/")
    return f"/{name}" if name else ""


def _frame_prefix(key: str, value: Any, source: str | None) -> str:
    return _name(key, value, source, "a frame prefix")


def _names(key: str, value: Any, source: str | None) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
        raise ConfigError(key, "must be a list of names or addresses (strings)", source)
    return tuple(v.strip() for v in value)


def _interfaces(key: str, value: Any, source: str | None) -> tuple[str, ...]:
    names = _names(key, value, source)
    if not names:
        raise ConfigError(key, 'must name at least one interface (e.g. ["lo"])', source)
    return names


def _master_site(key: str, value: Any, source: str | None) -> str:
    if value not in ("", *MASTER_SITES):
        raise ConfigError(key, f'must be "", "opto", "fob" or "souris", got {value!r}', source)
    return value


@dataclass(frozen=True)
class Ros2Settings:
    """The ``[ros2]`` table (module docstring)."""

    enabled: bool = setting(False, doc="--ros2 turns it on")
    domain_id: int = setting(
        default_factory=default_domain_id,
        lo=0,
        hi=MAX_DOMAIN_ID,
        doc="the DDS domain (default: ROS_DOMAIN_ID, else 0)",
    )
    namespace: str = setting("", check=_namespace, doc='"": topics at the root; "/cell1"')
    frame_prefix: str = setting("", check=_frame_prefix, doc="before every frame id of /tf")
    joint_rate_hz: float = setting(100.0, lo=1.0, hi=1000.0, doc="joint_states a second")
    tf_rate_hz: float = setting(30.0, lo=1.0, hi=1000.0, doc="/tf a second (RViz's rate)")
    diagnostics_rate_hz: float = setting(1.0, lo=0.1, hi=10.0, doc="/diagnostics a second")
    interfaces: tuple[str, ...] = setting(
        ("lo",), check=_interfaces, doc="where DDS runs (lo: this machine only)"
    )
    allow_remote: bool = setting(False, doc="false: an interface but loopback is refused")
    peers: tuple[str, ...] = setting((), check=_names, doc="unicast discovery peers")
    accept_commands: bool = setting(False, doc="false: every command topic is ignored")
    master_site: str = setting(
        "", check=_master_site, doc='the slot whose samples come from ROS 2 ("": none)'
    )
    incoming_command_timeout_s: float = setting(
        0.1, lo=0.01, hi=10.0, doc="as MoveIt Servo's parameter (s)"
    )
    servo_rate_hz: float = setting(100.0, lo=1.0, hi=1000.0, doc="servo twists a second")

    @property
    def remote(self) -> bool:
        """Whether DDS leaves this machine (an interface other than loopback)."""
        return any(i not in LOOPBACK_INTERFACES for i in self.interfaces)

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> Ros2Settings:
        settings = parse_table(cls, "ros2", table, source)
        if settings.remote and not settings.allow_remote:
            others = ", ".join(i for i in settings.interfaces if i not in LOOPBACK_INTERFACES)
            raise ConfigError(
                "ros2.interfaces",
                f"{others} leaves this machine: anyone on that network can read the cell "
                "(and command it with accept_commands); set allow_remote = true to allow it",
                source,
            )
        return settings

    def to_mapping(self) -> dict[str, Any]:
        return asdict(self)


__all__ = ["LOOPBACK_INTERFACES", "MASTER_SITES", "Ros2Settings", "default_domain_id"]
