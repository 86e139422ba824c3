"""``rx90tui daemon --foxglove [PORT]``: the live cell on the Foxglove SDK's WebSocket server.

Through the real program: a WebSocket client on loopback (the Foxglove protocol, as the
Foxglove app speaks it) receives every topic's advertisement with its schema, subscribes, and
receives the arm's joints and frames while the arm follows the simulated Optotrak. And the
bus subscriber, on the control loop's path, only appends to a bounded buffer.
"""

from __future__ import annotations

import asyncio
import json
import re
import struct

import websockets

from rx90tui.clock import MonotonicClock
from rx90tui.config import parse_config
from rx90tui.core.events import EventBus, JointsSampled, LogNoted
from rx90tui.record.live import LivePublisher
from rx90tui.record.settings import LiveSettings
from tests.conftest import free_port
from tests.procs import Program, ports_config, rx90tui

SUBPROTOCOL = "foxglove.sdk.v1"  # the protocol the SDK's server speaks


async def watch(port: int, wanted: set[str], timeout: float = 20.0) -> tuple[dict, dict]:
    """Connect, collect the advertised channels, subscribe to all, and read messages until
    every topic of ``wanted`` has delivered one; (channels by topic, first message by topic)."""
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL]) as ws:
        channels: dict[str, dict] = {}
        async with asyncio.timeout(timeout):
            while not wanted <= set(channels):
                message = await ws.recv()
                if isinstance(message, str) and json.loads(message)["op"] == "advertise":
                    for channel in json.loads(message)["channels"]:
                        channels[channel["topic"]] = channel
            by_id = {c["id"]: c["topic"] for c in channels.values()}
            subscriptions = [{"id": cid, "channelId": cid} for cid in by_id]
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
            first: dict[str, dict] = {}
            while not wanted <= set(first):
                message = await ws.recv()
                if isinstance(message, bytes) and message[0] == 1:  # a message data frame
                    sub_id, _stamp_ns = struct.unpack_from("<IQ", message, 1)
                    first.setdefault(by_id[sub_id], json.loads(message[13:]))
        return channels, first


def test_a_websocket_client_gets_the_topics_and_the_arm_live(tmp_path):
    ports = {"ihm": free_port(), "dreams": 0, "opto": free_port()}
    config = ports_config(tmp_path / "cell.toml", ports, "[foxglove]\nrate_hz = 10\n")
    program = Program("daemon", "--demo", "--config", str(config), "--foxglove", "0")
    try:
        line = program.wait_line(r"foxglove live view on ws://127\.0\.0\.1:\d+")
        port = int(re.search(r":(\d+) ", line).group(1))
        program.wait_line("daemon running")
        # the simulated Optotrak as master site, robot on: its samples flow, the arm follows
        selected = rx90tui("ihm", "--port", str(ports["ihm"]), "10 0 1 0 1 0 0 0 0 0 1 0")
        assert selected.returncode == 0, selected.stderr
        wanted = {"/rx90/joints", "/tf", "/robot_description", "/rx90/sample"}
        channels, first = asyncio.run(watch(port, wanted))
    finally:
        program.stop()
    for kind in ("joints", "sample", "param", "hold", "safety", "move", "log", "teleop"):
        channel = channels[f"/rx90/{kind}"]
        assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
        assert json.loads(channel["schema"])["type"] == "object"
    assert channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
    assert channels["/rx90/sample_delayed"]["schemaName"] == "rx90tui.SampleDelayed"
    assert len(first["/rx90/joints"]["measured"]) == 6
    assert {tf["child_frame_id"] for tf in first["/tf"]["transforms"]} >= {"link1", "flange"}
    assert "<robot" in first["/robot_description"]["data"]
    assert program.wait(20) == 0
    assert "foxglove live view stopped" in program.text


def test_the_subscriber_only_fills_a_bounded_buffer_when_the_publisher_is_stuck():
    """Not started: nothing drains the buffer. 100,000 events later the daemon's side has
    kept at most ``buffer_events`` of them, counted the rest, and held one joints slot."""
    bus = EventBus(MonotonicClock())
    live = LivePublisher(bus, bus.clock, parse_config({}).arm, LiveSettings(buffer_events=100))
    bus.subscribe(live._on_event)  # as start() does, without the thread that drains it
    for i in range(100_000):
        bus.publish(LogNoted("info", f"line {i}"), "test")
        bus.publish(JointsSampled(float(i), (0.0,) * 6, (0.0,) * 6), "arm")
    assert len(live._events) == 100 and live.dropped == 100_000 - 100
    assert live._latest_joints is not None and live._latest_joints.payload.tick_t_s == 99_999.0
