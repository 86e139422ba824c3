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
from dataclasses import asdict, dataclass, field
from typing import Any

from rx90tui.errors import ConfigError
from rx90tui.settings_util import boolean, check_unknown, integer, real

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


@dataclass(frozen=True)
class Ros2Settings:
    """The ``[ros2]`` table (module docstring)."""

    enabled: bool = False
    domain_id: int = field(default_factory=default_domain_id)
    namespace: str = ""
    frame_prefix: str = ""
    joint_rate_hz: float = 100.0
    tf_rate_hz: float = 30.0
    diagnostics_rate_hz: float = 1.0
    interfaces: tuple[str, ...] = ("lo",)
    allow_remote: bool = False
    peers: tuple[str, ...] = ()
    accept_commands: bool = False
    master_site: str = ""
    incoming_command_timeout_s: float = 0.1
    servo_rate_hz: float = 100.0

    @property
    def remote(self) -> bool:
        """Whether DDS leaves this machine (an interface other than loopback)."""
        return any(i not in LOOPBACK_INTERFACES for i in self.interfaces)

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], source: str | None = None) -> Ros2Settings:
        check_unknown("ros2", table, set(cls.__dataclass_fields__), source)
        kw: dict[str, Any] = {}
        for key, value in table.items():
            k = f"ros2.{key}"
            if key in ("enabled", "allow_remote", "accept_commands"):
                kw[key] = boolean(k, value, source)
            elif key == "domain_id":
                kw[key] = integer(k, value, source, 0, MAX_DOMAIN_ID)
            elif key == "namespace":
                name = _name(k, value, source, "a ROS namespace").strip("/")
                kw[key] = f"/{name}" if name else ""
            elif key == "frame_prefix":
                kw[key] = _name(k, value, source, "a frame prefix")
            elif key in ("joint_rate_hz", "tf_rate_hz", "servo_rate_hz"):
                kw[key] = real(k, value, source, 1.0, 1000.0)
            elif key == "diagnostics_rate_hz":
                kw[key] = real(k, value, source, 0.1, 10.0)
            elif key == "incoming_command_timeout_s":
                kw[key] = real(k, value, source, 0.01, 10.0)
            elif key in ("interfaces", "peers"):
                if not isinstance(value, list) or not all(
                    isinstance(v, str) and v.strip() for v in value
                ):
                    raise ConfigError(k, "must be a list of names or addresses (strings)", source)
                if key == "interfaces" and not value:
                    raise ConfigError(k, 'must name at least one interface (e.g. ["lo"])', source)
                kw[key] = tuple(v.strip() for v in value)
            elif key == "master_site":
                if value not in ("", *MASTER_SITES):
                    raise ConfigError(
                        k, f'must be "", "opto", "fob" or "souris", got {value!r}', source
                    )
                kw[key] = value
        settings = cls(**kw)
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
