"""``rx90tui session info|export|plot``: what an operator reads out of a recorded session."""

from __future__ import annotations

import argparse
import csv
import struct
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from rx90tui.commands import session as record_cli
from rx90tui.config import parse_config
from rx90tui.core.events import EventBus, JointsSampled, MoveReported, SafetyActed, SampleReceived
from rx90tui.core.state import DaemonState
from rx90tui.record.format import read_session
from rx90tui.record.plot import MEASURED_COLOR, plot_session
from rx90tui.record.recorder import Recorder, RecordingSource
from rx90tui.record.session import CSV_COLUMNS, collapse_repeats, format_summary, summarize


class ManualClock:
    """Time that moves only when the test says (the session's timeline is then exact)."""

    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t

    def wall(self) -> float:
        return 1.7e9 + self.t


class ScriptedDaemon:
    def __init__(self) -> None:
        self.clock = ManualClock()
        self.bus = EventBus(self.clock)
        self.config = parse_config({})
        self.state = DaemonState(self.bus)

    def call_soon(self, fn, *args) -> None:
        raise RuntimeError("daemon not started")

    def recording_source(self) -> RecordingSource:
        return RecordingSource(
            self.bus,
            self.clock,
            self.state,
            self.config.to_mapping,
            self.config.record,
            self.call_soon,
        )


@pytest.fixture
def session_path(tmp_path):
    """A 3-second session: samples at 100 Hz, telemetry at 50 Hz, changes, a hold, a move."""
    daemon = ScriptedDaemon()
    path = tmp_path / "demo.jsonl"
    recorder = Recorder(daemon.recording_source(), path)
    recorder.start()
    bus, clock = daemon.bus, daemon.clock
    for i in range(300):
        clock.t = 100.0 + i * 0.01
        x = 0.001 * i
        values = (clock.t, x, 0.0, 0.0, 0.0, 0.0, 0.0)
        bus.publish(SampleReceived(0, f"{x!r} 0 0 0 0 0 0", values), "site 0")
        if i % 2 == 0:
            q = (0.0, -1.0 + x, 2.0, 0.0, 1.0, -x)
            bus.publish(JointsSampled(clock.t, tuple(v + 0.01 for v in q), q), "arm")
        if i == 50:
            daemon.state.set_params({"CoefDem": 0.5}, "ihm 127.0.0.1:4000")
        if i == 120:
            daemon.state.set_params({"Susp": 1}, "console")
            daemon.state.add_hold("watchdog", "transient", "no sample for 120 ms")
            bus.publish(SafetyActed("watchdog", "no sample for 120 ms"), "teleop")
        if i == 200:
            daemon.state.clear_hold("watchdog")
            bus.publish(MoveReported("rejected", reason="SiteM is 0"), "console")
            daemon.state.reject("p3", "ihm 127.0.0.1:4000", "unknown first token", "42 1 2")
    clock.t = 103.0
    recorder.stop()
    return path


def test_info_gives_duration_counts_parameter_timeline_and_safety_events(session_path):
    summary = summarize(session_path)
    assert summary.duration_s == pytest.approx(3.0)
    assert summary.counts["sample"] == 300 and summary.counts["joints"] == 150
    assert (
        summary.counts["param"] == 2
        and summary.counts["hold"] == 2
        and summary.counts["safety"] == 1
    )
    assert summary.initial_params["CoefDem"] == 1.0 and summary.initial_params["Susp"] == 0
    assert [
        (round(t, 3), source, name, old, new) for t, source, name, old, new in summary.param_changes
    ] == [
        (0.5, "ihm 127.0.0.1:4000", "CoefDem", 1.0, 0.5),
        (1.2, "console", "Susp", 0, 1),
    ]
    assert [(round(t, 3), what) for t, _, what in summary.safety] == [
        (1.2, "hold watchdog (transient) set: no sample for 120 ms"),
        (1.2, "safety watchdog: no sample for 120 ms"),
        (2.0, "hold watchdog (transient) cleared: no sample for 120 ms"),
    ]
    assert summary.moves == {"rejected": 1} and summary.rejected == {"p3": 1}
    text = format_summary(summary)
    assert "duration: 3.000 s" in text
    assert "0.500 s  CoefDem 1.0 -> 0.5  (ihm 127.0.0.1:4000)" in text
    assert "safety watchdog: no sample for 120 ms" in text


def test_the_csv_export_has_one_row_per_joints_or_sample_event_with_the_recorded_values(
    session_path, tmp_path
):
    parser = argparse.ArgumentParser()
    record_cli.add_parsers(parser.add_subparsers())
    out = tmp_path / "demo.csv"
    args = parser.parse_args(["session", "export", str(session_path), "--csv", str(out)])
    assert args.func(args) == 0
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0].keys()) == CSV_COLUMNS
    session = read_session(session_path)
    recorded = [e for e in session.events if isinstance(e.payload, JointsSampled | SampleReceived)]
    assert len(rows) == len(recorded) == 450
    start = session.header["t"]
    for row, event in zip(rows, recorded, strict=True):
        assert row["kind"] == event.kind
        assert float(row["t_s"]) == event.t - start and float(row["wall_s"]) == event.wall
        if isinstance(event.payload, JointsSampled):
            for i in range(6):
                assert float(row[f"commanded_q{i + 1}_rad"]) == event.payload.commanded_rad[i]
                assert float(row[f"measured_q{i + 1}_rad"]) == event.payload.measured_rad[i]
            assert row["x_m"] == "" and row["site"] == ""
        else:
            names = ["site_time_s", "x_m", "y_m", "z_m", "phi_rad", "theta_rad", "psi_rad"]
            assert tuple(float(row[n]) for n in names) == event.payload.values
            assert row["site"] == "0" and row["measured_q1_rad"] == ""


def test_the_svg_plot_has_six_joint_panels_and_the_hand_live_and_delayed(session_path, tmp_path):
    out = tmp_path / "joints.svg"
    assert plot_session(session_path, out) == 150
    root = ET.parse(out).getroot()  # a well-formed SVG document
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    texts = {"".join(t.itertext()).strip() for t in root.iter("{http://www.w3.org/2000/svg}text")}
    assert {f"J{i} (deg)" for i in range(1, 7)} <= texts  # labels stay text (editable, searchable)
    assert {"measured", "commanded", "x live", "x delayed", "site 0 hand (mm)"} <= texts
    assert "safety event / hold set" in texts
    assert 20_000 < out.stat().st_size < 2_000_000


def test_the_png_plot_is_a_sane_png_with_the_curves_on_it(session_path, tmp_path):
    out = tmp_path / "joints.png"
    parser = argparse.ArgumentParser()
    record_cli.add_parsers(parser.add_subparsers())
    args = parser.parse_args(["session", "plot", str(session_path), "--out", str(out)])
    assert args.func(args) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    kind = data[12:16]
    width, height = struct.unpack(">II", data[16:24])
    assert (kind, width, height) == (b"IHDR", 1200, 1000)
    assert 20_000 < len(data) < 2_000_000
    import matplotlib.image

    rgb = (matplotlib.image.imread(out)[:, :, :3] * 255).round().astype(int)
    measured = [int(MEASURED_COLOR[i : i + 2], 16) for i in (1, 3, 5)]
    assert (abs(rgb - measured).sum(axis=2) < 30).sum() > 500  # the measured curves are drawn


def test_without_matplotlib_the_plot_names_the_extra_to_install(session_path, tmp_path):
    out = tmp_path / "joints.png"
    blocked = (
        "import sys; sys.modules['matplotlib'] = None;"  # import matplotlib raises ImportError
        "from rx90tui.commands import main; sys.exit(main(sys.argv[1:]))"
    )
    result = subprocess.run(
        [sys.executable, "-c", blocked, "session", "plot", str(session_path), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1
    assert result.stderr.startswith("rx90tui session plot: matplotlib is not installed")
    assert "pip install 'rx90tui[plot]'" in result.stderr and "Traceback" not in result.stderr
    assert not out.exists()


def test_bad_requests_get_a_clear_error_and_an_exit_code(session_path, tmp_path, capsys):
    parser = argparse.ArgumentParser()
    record_cli.add_parsers(parser.add_subparsers())
    args = parser.parse_args(
        ["session", "plot", str(session_path), "--out", str(tmp_path / "x.jpg")]
    )
    assert args.func(args) == 2
    args = parser.parse_args(["session", "info", str(tmp_path / "missing.jsonl")])
    assert args.func(args) == 1
    assert "no such session file" in capsys.readouterr().err
    args = parser.parse_args(
        ["session", "export", str(session_path), "--csv", str(tmp_path / "no" / "x.csv")]
    )
    assert args.func(args) == 1
    args = parser.parse_args(["session", "info", str(session_path)])
    assert args.func(args) == 0
    assert "parameter timeline" in capsys.readouterr().out


def test_info_collapses_a_stretch_of_repeated_holds_into_one_line_each(tmp_path):
    """Issue 9: 24 s of a watchdog flapping printed 3,400 lines; now one line per event of
    the repeating cycle, with its count and its first and last time."""
    daemon = ScriptedDaemon()
    path = tmp_path / "flapping.jsonl"
    recorder = Recorder(daemon.recording_source(), path)
    recorder.start()
    state, bus, clock = daemon.state, daemon.bus, daemon.clock
    clock.t = 101.0
    bus.publish(SafetyActed("jump", "sample jumped 0.2 m"), "teleop")  # before the stretch
    for i in range(1200):  # 24 s: every 20 ms the watchdog trips and clears again
        clock.t = 102.0 + i * 0.02
        bus.publish(SafetyActed("watchdog", "no sample for 120 ms"), "teleop")
        state.add_hold("watchdog", "transient", "no sample for 120 ms", "teleop")
        clock.t += 0.01
        state.clear_hold("watchdog", "teleop")
    clock.t = 127.0
    state.add_hold("operator_stop", "latched", "stop requested from console", "console")
    recorder.stop()

    result = subprocess.run(
        [sys.executable, "-m", "rx90tui", "session", "info", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    safety = result.stdout.split("safety events:\n", 1)[1].splitlines()
    assert safety == [
        "       1.000 s  safety jump: sample jumped 0.2 m  (teleop)",
        "       2.000 s  safety watchdog: no sample for 120 ms  (teleop)  1200 times, last at 25.980 s",
        "       2.000 s  hold watchdog (transient) set: no sample for 120 ms  (teleop)  1200 times, last at 25.980 s",
        "       2.010 s  hold watchdog (transient) cleared: no sample for 120 ms  (teleop)  1200 times, last at 25.990 s",
        "      27.000 s  hold operator_stop (latched) set: stop requested from console  (console)",
    ]  # fmt: skip
    assert len(result.stdout.splitlines()) < 60
    assert "  hold        2401\n" in result.stdout  # every event is still counted


def test_repeats_collapse_only_when_they_follow_each_other():
    entries = [
        (0.0, "teleop", "a"),
        (1.0, "teleop", "a"),
        (2.0, "teleop", "b"),
        (3.0, "teleop", "a"),
    ]
    assert [(r.what, r.count, r.first_t, r.last_t) for r in collapse_repeats(entries)] == [
        ("a", 2, 0.0, 1.0),
        ("b", 1, 2.0, 2.0),
        ("a", 1, 3.0, 3.0),
    ]
    other_source = [(0.0, "teleop", "a"), (1.0, "console", "a")]
    assert [r.count for r in collapse_repeats(other_source)] == [1, 1]
