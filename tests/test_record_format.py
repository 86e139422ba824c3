"""The session file format: what is written reads back, and damaged files still read."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.core.events import (
    KINDS,
    ConnectionChanged,
    Event,
    EventBus,
    JointsSampled,
    LogNoted,
    MoveReported,
    OrderedMove,
    SafetyActed,
    SampleReceived,
    UnknownEvent,
)
from rx90tui.core.state import DaemonState
from rx90tui.record.format import (
    FORMAT_NAME,
    FORMAT_VERSION,
    SessionFormatError,
    encode_event,
    encode_header,
    part_path,
    read_session,
    session_parts,
)
from rx90tui.record.recorder import Recorder, RecordingSource
from rx90tui.record.settings import RecordSettings

GOLDEN = Path(__file__).parent / "data" / "every-kind.jsonl"


def header(part: int = 0) -> bytes:
    return encode_header(
        part=part, t=10.0, wall=1.7e9, config={"params": {"SiteM": 0}}, project_version="9.9"
    )


def sample(i: int) -> Event:
    return Event(10.0 + i, 1.7e9 + i, "site 0", SampleReceived(0, f"{i} 0 0 0 0 0 0", (i, 0.0)))


def test_numpy_tuples_and_non_finite_values_are_written_as_plain_json(tmp_path):
    joints = JointsSampled(
        np.float64(12.5),
        commanded_rad=np.array([0.1, -0.2, 0.3, 0.0, 1.5, -3.0]),
        measured_rad=(np.float64(0.25), 1, float("nan")),
    )
    line = encode_event(Event(12.5, 1.7e9, "arm", joints))
    assert line.endswith(b"\n") and line.count(b"\n") == 1
    obj = json.loads(line)  # strict JSON: no NaN token anywhere
    assert b"NaN" not in line and b"Infinity" not in line
    assert obj["data"] == {
        "t": 12.5,
        "commanded": [0.1, -0.2, 0.3, 0.0, 1.5, -3.0],
        "measured": [0.25, 1, None],
    }
    assert (obj["t"], obj["wall"], obj["kind"], obj["source"]) == (12.5, 1.7e9, "joints", "arm")
    odd = {
        "count": np.int64(7),
        "raw": b"\xff1 2",
        "nested": {"inf": [math.inf, -math.inf, 1.0]},
    }
    obj = json.loads(encode_event(Event(1.0, 2.0, "x", UnknownEvent("future", odd))))
    assert obj["kind"] == "future"
    assert obj["data"] == {"count": 7, "raw": "\\xff1 2", "nested": {"inf": [None, None, 1.0]}}


class SetClock:
    """A clock the test sets before each event (so every stamp is the golden file's)."""

    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def wall(self) -> float:
        return self.t + 1.7e9


def not_started(fn, *args) -> None:
    raise RuntimeError("daemon not started")


def test_the_on_disk_format_is_the_one_recorded_before_the_events_were_typed(tmp_path):
    """Every kind, recorded now, reads as JSON equal (keys, names, values) to the golden file
    ``tests/data/every-kind.jsonl``, which the code of commit 1259e7c (string kinds and dict
    data) recorded from the same sequence of events."""
    clock = SetClock()
    bus = EventBus(clock)
    state = DaemonState(bus)
    config = {"params": {"SiteM": 3}, "daemon": {"telemetry_rate_hz": 50.0}}
    source = RecordingSource(bus, clock, state, lambda: config, RecordSettings(), not_started)
    path = tmp_path / "s.jsonl"
    recorder = Recorder(source, path)
    recorder.start()
    opto = "site Opto 192.168.1.20:6001"
    values = (0.001, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03)
    order = OrderedMove(0, (0.1, 0.2, 0.3, 0.0, 0.5, 0.0), 2.0)
    refusal = "move orders run only while the IHM is the master site (SiteM=3); SiteM is 0"
    plan = dict(
        move_id=1,
        cartesian=False,
        requested_duration_s=2.0,
        duration_s=2.5,
        slowed=True,
        target_rad=(0.1, 0.2, 0.3, 0.0, 0.5, 0.0),
        description="joint move, 2.500 s (slowed from 2.000 s)",
    )
    q = (0.1, 0.2, 0.3, 0.0, 0.5, 0.0)
    steps = [
        (100.5, lambda: state.set_params({"CoefDem": 0.5, "SiteM": 0}, "ihm 127.0.0.1:4000")),
        (101.0, lambda: state.set_state("RX90_Stat", 1)),
        (101.5, lambda: state.set_platform(0, "192.168.1.20", 6001, "console")),
        (102.0, lambda: state.add_hold("watchdog", "transient", "no sample for 120 ms", "teleop")),
        (102.25, lambda: state.clear_hold("watchdog", "teleop")),
        (102.5, lambda: state.set_teleop("engaged", "position relative, orientation relative, CoefDem 0.5")),
        (103.0, lambda: bus.publish(SampleReceived(0, "0.001 0.1 0.2 0.3 0.01 0.02 0.03", values), opto)),
        (103.5, lambda: state.reject("p3", "ihm 127.0.0.1:4000", "expected 12 fields, got 2", b"10 \xff")),
        (104.0, lambda: state.add_client("ihm", "127.0.0.1:4000")),
        (104.25, lambda: state.remove_client(next(iter(state.clients)), "closed by the client")),
        (104.5, lambda: bus.publish(ConnectionChanged("site", opto, False, "connection lost: reset"), opto)),
        (104.75, lambda: bus.publish(ConnectionChanged("igrip", "127.0.0.1:7000", True, ""), "igrip 127.0.0.1:7000")),
        (105.0, lambda: bus.publish(MoveReported("rejected", order, refusal), "ihm 127.0.0.1:4000")),
        (105.5, lambda: bus.publish(MoveReported("slowed", order, **plan), "console")),
        (108.0, lambda: bus.publish(MoveReported("finished", **plan), "arm")),
        (108.5, lambda: bus.publish(JointsSampled(108.5, q, (*q[:5], math.nan)), "arm")),
        (109.0, lambda: bus.publish(SafetyActed("jump", "sample jumped 0.2 m"), "teleop")),
        (109.5, lambda: bus.publish(LogNoted("info", "engaged: position relative"), "teleop")),
        (110.0, recorder.stop),
    ]  # fmt: skip
    for t, step in steps:
        clock.t = t
        step()

    recorded = [json.loads(line) for line in path.read_text().splitlines()]
    golden = [json.loads(line) for line in GOLDEN.read_text().splitlines()]
    assert recorded == golden
    assert {line["kind"] for line in golden} == {"header", *KINDS}  # every kind is in there
    # and the golden file reads back as typed events, none unknown
    assert not [e for e in read_session(GOLDEN).events if isinstance(e.payload, UnknownEvent)]


@settings(max_examples=60, deadline=None)
@given(
    values=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=7),
    raw=st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=60),
    t=st.floats(0, 1e9),
)
def test_every_finite_value_reads_back_exactly(tmp_path_factory, values, raw, t):
    path = tmp_path_factory.mktemp("s") / "s.jsonl"
    event = Event(t, t + 1.7e9, "site 0", SampleReceived(0, raw, tuple(values)))
    path.write_bytes(header() + encode_event(event))
    session = read_session(path)
    assert session.events == [event] and session.problems == []


def test_the_header_says_format_version_config_and_project_version(tmp_path):
    path = tmp_path / "s.jsonl"
    path.write_bytes(header() + encode_event(sample(0)))
    session = read_session(path)
    assert session.header["format"] == FORMAT_NAME
    assert session.header["version"] == FORMAT_VERSION
    assert session.header["rx90tui_version"] == "9.9"
    assert session.header["config"] == {"params": {"SiteM": 0}}


def test_a_partial_last_line_is_skipped_and_reported(tmp_path):
    path = tmp_path / "s.jsonl"
    whole = b"".join(encode_event(sample(i)) for i in range(5))
    cut = encode_event(sample(5))[:-9]  # killed in the middle of writing it
    path.write_bytes(header() + whole + cut)
    session = read_session(path)
    assert [e.payload.raw for e in session.events] == [f"{i} 0 0 0 0 0 0" for i in range(5)]
    assert len(session.problems) == 1
    problem = session.problems[0]
    assert problem.partial_last_line and problem.line == 7


def test_a_damaged_line_in_the_middle_is_skipped_reported_and_not_called_partial(tmp_path):
    path = tmp_path / "s.jsonl"
    path.write_bytes(
        header()
        + encode_event(sample(0))
        + b"{garbage\n"
        + b'{"kind":"x"}\n'
        + encode_event(sample(1))
    )
    session = read_session(path)
    assert [e.payload.raw[0] for e in session.events] == ["0", "1"]
    assert [(p.line, p.partial_last_line) for p in session.problems] == [(3, False), (4, False)]


def test_rotated_and_compressed_parts_are_read_in_order(tmp_path):
    path = tmp_path / "s.jsonl"
    part_path(path, 0, compressed=True).write_bytes(
        gzip.compress(header(0) + encode_event(sample(0)))
    )
    part_path(path, 1, compressed=True).write_bytes(
        gzip.compress(header(1) + encode_event(sample(1)))
    )
    part_path(path, 2).write_bytes(
        header(2) + encode_event(sample(2)) + encode_event(sample(3))[:5]
    )
    assert [p.name for p in session_parts(path)] == ["s.jsonl.gz", "s.jsonl.1.gz", "s.jsonl.2"]
    for given_name in (path, part_path(path, 0, compressed=True)):
        session = read_session(given_name)
        assert [e.t for e in session.events] == [10.0, 11.0, 12.0]
        assert [p.partial_last_line for p in session.problems] == [True]


def test_a_gzip_part_cut_short_keeps_what_it_holds(tmp_path):
    path = tmp_path / "s.jsonl"
    data = gzip.compress(header() + b"".join(encode_event(sample(i)) for i in range(2000)))
    part_path(path, 0, compressed=True).write_bytes(data[: len(data) // 2])
    session = read_session(path)
    assert 0 < len(session.events) < 2000
    assert [e.t for e in session.events] == [10.0 + i for i in range(len(session.events))]
    assert session.problems and session.problems[-1].partial_last_line


def test_a_file_that_is_not_a_session_is_refused_with_a_reason(tmp_path):
    with pytest.raises(SessionFormatError, match="no such session"):
        read_session(tmp_path / "missing.jsonl")
    other = tmp_path / "other.jsonl"
    other.write_text('{"hello": 1}\n')
    with pytest.raises(SessionFormatError, match="not an rx90tui session header"):
        read_session(other)
    newer = tmp_path / "newer.jsonl"
    newer.write_text(
        json.dumps({"kind": "header", "format": FORMAT_NAME, "version": FORMAT_VERSION + 1}) + "\n"
    )
    with pytest.raises(SessionFormatError, match="newer"):
        read_session(newer)
    empty = tmp_path / "empty.jsonl"
    empty.write_bytes(b"")
    with pytest.raises(SessionFormatError, match="empty"):
        read_session(empty)
