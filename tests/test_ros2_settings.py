"""``[ros2]``: loopback by default, leaving it only when asked, the domain from ROS_DOMAIN_ID."""

from __future__ import annotations

import pytest

from rx90tui.config import parse_config
from rx90tui.errors import ConfigError
from rx90tui.ros2.dds import cyclone_config, network_description
from rx90tui.ros2.settings import Ros2Settings


def test_the_default_is_loopback_only_with_unicast_discovery(monkeypatch):
    monkeypatch.delenv("CYCLONEDDS_URI", raising=False)
    settings = parse_config({}).ros2
    assert settings.interfaces == ("lo",) and not settings.remote
    assert not settings.accept_commands and not settings.enabled
    xml = cyclone_config(settings)
    assert '<NetworkInterface name="lo"/>' in xml
    assert "<AllowMulticast>false</AllowMulticast>" in xml
    assert '<Peer address="127.0.0.1"/>' in xml
    assert "<ParticipantIndex>auto</ParticipantIndex>" in xml
    assert network_description(settings).startswith("loopback only")


def test_a_lan_interface_needs_allow_remote_and_the_start_line_warns(monkeypatch):
    monkeypatch.delenv("CYCLONEDDS_URI", raising=False)
    with pytest.raises(ConfigError, match=r"ros2\.interfaces.*allow_remote"):
        parse_config({"ros2": {"interfaces": ["eth0"]}})
    settings = parse_config(
        {"ros2": {"interfaces": ["eth0"], "allow_remote": True, "accept_commands": True}}
    ).ros2
    xml = cyclone_config(settings)
    assert '<NetworkInterface name="eth0"/>' in xml and "AllowMulticast" not in xml
    assert "WARNING: DDS leaves this machine" in network_description(settings)
    assert "command it" in network_description(settings)
    address = cyclone_config(Ros2Settings(interfaces=("192.168.1.20",), allow_remote=True))
    assert '<NetworkInterface address="192.168.1.20"/>' in address


def test_an_explicit_cyclonedds_uri_wins(monkeypatch):
    monkeypatch.setenv("CYCLONEDDS_URI", "file:///etc/cyclone.xml")
    assert "CYCLONEDDS_URI" in network_description(parse_config({}).ros2)


def test_the_domain_defaults_to_ros_domain_id(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert parse_config({}).ros2.domain_id == 42
    assert parse_config({"ros2": {"domain_id": 7}}).ros2.domain_id == 7
    monkeypatch.setenv("ROS_DOMAIN_ID", "not a number")
    assert parse_config({}).ros2.domain_id == 0
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert parse_config({}).ros2.domain_id == 0


@pytest.mark.parametrize(
    ("table", "key"),
    [
        ({"domain_id": 233}, "ros2.domain_id"),
        ({"namespace": "cell 1"}, "ros2.namespace"),
        ({"master_site": "ihm"}, "ros2.master_site"),
        ({"joint_rate_hz": 0}, "ros2.joint_rate_hz"),
        ({"interfaces": []}, "ros2.interfaces"),
        ({"accept_commands": "yes"}, "ros2.accept_commands"),
        ({"topics": 1}, "ros2.topics"),
    ],
)
def test_bad_values_name_their_key(table, key):
    with pytest.raises(ConfigError) as error:
        parse_config({"ros2": table})
    assert key in str(error.value)


def test_the_namespace_is_normalised():
    assert parse_config({"ros2": {"namespace": "cell1/"}}).ros2.namespace == "/cell1"
    assert parse_config({"ros2": {"namespace": "/"}}).ros2.namespace == ""
