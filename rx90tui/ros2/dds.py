"""Cyclone DDS set up as a ROS 2 node would have it: the domain, the network, the QoS.

The Python binding of Eclipse Cyclone DDS (``cyclonedds`` on PyPI, the extra
``rx90tui[ros2]``) is imported here only, on demand: a missing extra is one clear line
(:func:`require_cyclonedds`).

The network (:func:`cyclone_config`): with the default ``interfaces = ["lo"]`` DDS stays on
this machine — the loopback interface, no multicast, discovery by unicast to 127.0.0.1 with
``ParticipantIndex auto``: the configuration Cyclone DDS documents for a single host, which a
plain Cyclone DDS or ROS 2 process configured the same way discovers (Cyclone DDS manual,
"Configuration": ``General/Interfaces``, ``General/AllowMulticast``, ``Discovery/Peers``,
``Discovery/ParticipantIndex``). Other interfaces need ``allow_remote`` and keep Cyclone's
multicast discovery. An explicit ``CYCLONEDDS_URI`` in the environment wins, as Cyclone users
expect: then no configuration is given here at all.

The QoS (ROS 2 "About Quality of Service settings", ``rmw_qos_profile_default``): streams are
reliable, volatile, keep-last 10 (``/tf`` keep-last 100, as tf2's broadcaster);
``/robot_description`` and ``/tf_static`` are reliable, transient-local, keep-last 1, so that a
late subscriber (RViz started later) still gets them. Command subscriptions for streams are
best-effort (they match reliable and best-effort publishers alike: a teleoperation stream wants
the newest sample, not a retransmission); ``joint_trajectory`` is reliable. Every writer and
reader asks for the XCDR1 data representation (classic CDR), the one ROS 2's RMWs use.
"""

from __future__ import annotations

import ipaddress
import os
from types import ModuleType
from typing import Any
from xml.sax.saxutils import quoteattr

from rx90tui.record.extras import MissingExtraError, import_extra
from rx90tui.ros2.settings import LOOPBACK_INTERFACES, Ros2Settings

#: How the extra is installed; named in every message about the missing binding.
ROS2_EXTRA = "pip install 'rx90tui[ros2]'"


def require_cyclonedds() -> ModuleType:
    """The ``cyclonedds`` package, or :class:`MissingExtraError` naming the extra."""
    return import_extra("cyclonedds", "Cyclone DDS's Python binding (cyclonedds)", ROS2_EXTRA)


def _interface(name: str) -> str:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return f"<NetworkInterface name={quoteattr(name)}/>"
    return f"<NetworkInterface address={quoteattr(name)}/>"


def cyclone_config(settings: Ros2Settings) -> str:
    """The Cyclone DDS XML configuration of ``[ros2] interfaces`` / ``peers``."""
    interfaces = "".join(_interface(i) for i in settings.interfaces)
    loopback_only = all(i in LOOPBACK_INTERFACES for i in settings.interfaces)
    peers = ("127.0.0.1", *settings.peers) if loopback_only else settings.peers
    general = f"<Interfaces>{interfaces}</Interfaces>"
    if loopback_only:
        general += "<AllowMulticast>false</AllowMulticast>"
    discovery = ""
    if peers:
        listed = "".join(f"<Peer address={quoteattr(p)}/>" for p in dict.fromkeys(peers))
        discovery = f"<ParticipantIndex>auto</ParticipantIndex><Peers>{listed}</Peers>"
    return (
        '<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any">'
        f"<General>{general}</General><Discovery>{discovery}</Discovery>"
        "</Domain></CycloneDDS>"
    )


def network_description(settings: Ros2Settings) -> str:
    """One phrase for the start line: where DDS goes."""
    uri = os.environ.get("CYCLONEDDS_URI", "").strip()
    if uri:
        return f"network from CYCLONEDDS_URI ({uri[:80]})"
    if settings.remote:
        return (
            f"interfaces {', '.join(settings.interfaces)} — WARNING: DDS leaves this machine "
            "(allow_remote): anyone on that network can read the cell"
            + (" and command it" if settings.accept_commands else "")
        )
    return "loopback only (lo, unicast to 127.0.0.1, no multicast)"


class Participant:
    """One DDS domain participant on ``settings.domain_id`` with the cell's network, and the
    factories of ROS 2 style writers and readers on it."""

    def __init__(self, settings: Ros2Settings) -> None:
        require_cyclonedds()
        from cyclonedds.domain import Domain, DomainParticipant

        self.settings = settings
        self._domain: Any = None
        if not os.environ.get("CYCLONEDDS_URI", "").strip():
            self._domain = Domain(settings.domain_id, cyclone_config(settings))
        self.participant = DomainParticipant(settings.domain_id)
        self._topics: dict[str, Any] = {}

    def topic(self, ros_topic: str, data_type: type) -> Any:
        from cyclonedds.topic import Topic

        from rx90tui.ros2.messages import dds_topic

        name = dds_topic(ros_topic)
        topic = self._topics.get(name)
        if topic is None:
            topic = Topic(self.participant, name, data_type)
            self._topics[name] = topic
        return topic

    def writer(
        self, ros_topic: str, data_type: type, *, latched: bool = False, depth: int = 10
    ) -> Any:
        from cyclonedds.pub import DataWriter

        return DataWriter(
            self.participant, self.topic(ros_topic, data_type), qos(latched=latched, depth=depth)
        )

    def reader(
        self,
        ros_topic: str,
        data_type: type,
        *,
        best_effort: bool = False,
        latched: bool = False,
        depth: int = 10,
    ) -> Any:
        from cyclonedds.sub import DataReader

        return DataReader(
            self.participant,
            self.topic(ros_topic, data_type),
            qos(latched=latched, depth=depth, best_effort=best_effort),
        )

    def close(self) -> None:
        """Delete the participant and everything on it (its writers say goodbye)."""
        self._topics.clear()
        participant, self.participant = self.participant, None
        if participant is not None:
            participant.__del__()  # dds_delete: its writers and readers go with it
        domain, self._domain = self._domain, None
        if domain is not None:
            domain.__del__()  # the domain id may be opened again in this process


def write_cdr(writer: Any, sample: bytes) -> None:
    """Write a sample already in CDR (encapsulation header included, a multiple of 4 bytes;
    :class:`rx90tui.ros2.messages.JointStateEncoder`) to ``writer``, skipping cyclonedds'
    generic serializer. ``DataWriter.write`` does the same call after serializing."""
    from cyclonedds._clayer import ddspy_write
    from cyclonedds.core import DDSException

    ret = ddspy_write(writer._ref, sample)
    if ret < 0:
        raise DDSException(ret, f"Occurred while writing a CDR sample in {writer!r}")


def qos(*, latched: bool = False, depth: int = 10, best_effort: bool = False) -> Any:
    """ROS 2 style QoS (module docstring), XCDR1."""
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    reliability = (
        Policy.Reliability.BestEffort
        if best_effort
        else Policy.Reliability.Reliable(duration(milliseconds=100))
    )
    return Qos(
        reliability,
        Policy.Durability.TransientLocal if latched else Policy.Durability.Volatile,
        Policy.History.KeepLast(1 if latched else depth),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


__all__ = [
    "ROS2_EXTRA",
    "MissingExtraError",
    "Participant",
    "cyclone_config",
    "network_description",
    "qos",
    "require_cyclonedds",
    "write_cdr",
]
