"""The Optotrak driver: the rigid-body fit under random motion, occlusion and noise (never a
wrong pose), the marker file, the layouts, and the command as an operator runs it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.rotations import rotation_angle_between
from rx90tui.config import load_config, parse_config
from rx90tui.drivers.optotrak import (
    BodyLayout,
    MarkerLineError,
    fit_body,
    load_layout_file,
    marker_width_mm,
    parse_marker_line,
    rigid_fit,
)
from rx90tui.errors import ConfigError
from rx90tui.protocols.p1_site import parse_pose_line
from tests.conftest import free_port
from tests.procs import Program, ports_config, rx90tui

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
NOISE_MM = 0.1
LAYOUTS = {
    "default": BodyLayout(),
    "cube": load_layout_file(CONFIG_DIR / "optotrak_cube.toml"),
    "sphere": load_layout_file(CONFIG_DIR / "optotrak_sphere.toml"),
}


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


@settings(max_examples=300, deadline=None)
@given(
    layout_name=st.sampled_from(sorted(LAYOUTS)),
    seed=st.integers(0, 2**32 - 1),
    hide_p=st.floats(0.0, 0.9),
)
def test_the_fit_is_within_noise_when_enough_markers_are_seen_and_lost_otherwise(
    layout_name: str, seed: int, hide_p: float
) -> None:
    layout = LAYOUTS[layout_name]
    rng = np.random.default_rng(seed)
    rotation = random_rotation(rng)
    origin = rng.uniform(-2000, 2000, 3)
    model = np.asarray(layout.markers_mm)
    markers = model @ rotation.T + origin + rng.normal(0, NOISE_MM, model.shape)
    hidden = rng.random(layout.count) < hide_p
    markers[hidden] = rng.choice([-3.697314e28, np.nan, -1e28, np.inf])
    fit = fit_body(layout, markers)
    seen = model[~hidden]
    usable = len(seen) >= 3 and marker_width_mm(seen) >= layout.min_width_mm
    if not usable:
        assert fit.lost is not None and fit.rotation is None
        return
    assert fit.lost is None, fit.lost
    assert fit.visible == len(seen)
    # within noise: the error grows as the visible markers huddle; bound it by their spread
    width = marker_width_mm(seen)
    assert rotation_angle_between(fit.rotation, rotation) < 10 * NOISE_MM / width
    centroid = seen.mean(axis=0)
    lever = np.max(np.linalg.norm(seen - centroid, axis=1)) + np.linalg.norm(centroid)
    assert np.linalg.norm(fit.position_mm - origin) < 10 * NOISE_MM * (1 + lever / width)
    assert fit.rms_mm <= layout.max_rms_mm


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), marker=st.integers(0, 5), shift=st.floats(5.0, 500.0))
def test_a_marker_seen_at_the_wrong_place_is_never_a_pose(
    seed: int, marker: int, shift: float
) -> None:
    """A stray reflection taken for a marker: the residual refuses the fit, whatever it is."""
    layout = BodyLayout()
    rng = np.random.default_rng(seed)
    model = np.asarray(layout.markers_mm)
    markers = model @ random_rotation(rng).T + rng.uniform(-1000, 1000, 3)
    direction = rng.normal(size=3)
    markers[marker] += shift * direction / np.linalg.norm(direction)
    fit = fit_body(layout, markers)
    assert fit.lost is not None and "residual" in fit.lost and fit.rotation is None


def test_a_mirror_image_is_never_returned_as_a_rotation() -> None:
    """The reflection case: the body seen in a mirror (or a mirrored layout) has a perfect
    orthogonal fit of determinant −1; the fit stays a rotation and the residual refuses it."""
    layout = BodyLayout()
    model = np.asarray(layout.markers_mm)
    mirrored = model * np.array([1.0, 1.0, -1.0]) + [100.0, 0.0, -1500.0]
    rotation, _, rms = rigid_fit(model, mirrored)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert rms > 10.0
    fit = fit_body(layout, mirrored)
    assert fit.lost is not None and fit.rotation is None


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_three_coplanar_markers_with_noise_still_give_a_rotation(seed: int) -> None:
    """Three markers are always coplanar: without the fix, noise can flip the answer into a
    reflection about their plane. It must stay the body's rotation."""
    rng = np.random.default_rng(seed)
    layout = BodyLayout()
    model = np.asarray(layout.markers_mm)
    rotation = random_rotation(rng)
    markers = model @ rotation.T + rng.normal(0, NOISE_MM, model.shape)
    markers[3:] = np.nan
    fit = fit_body(layout, markers)
    assert fit.lost is None
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)
    assert rotation_angle_between(fit.rotation, rotation) < 0.05


def test_marker_lines_parse_and_bad_ones_say_why() -> None:
    frame = parse_marker_line("0.01 1 2 3 -3.697314e+28 -3.697314e+28 -3.697314e+28 nan 0 0", 3)
    assert frame.time_s == 0.01
    np.testing.assert_array_equal(frame.markers_mm[0], [1, 2, 3])
    assert np.isnan(frame.markers_mm[1:]).all()
    with pytest.raises(MarkerLineError, match="expected 10"):
        parse_marker_line("0.01 1 2 3", 3)
    with pytest.raises(MarkerLineError, match="'x2' is not a number"):
        parse_marker_line("0.01 1 2 3 x2 0 0 0 0 0", 3)
    with pytest.raises(MarkerLineError, match="time"):
        parse_marker_line("nan 1 2 3 1 2 3 1 2 3", 3)


def test_the_layout_comes_from_the_configuration_with_errors_naming_the_key(
    tmp_path: Path,
) -> None:
    assert parse_config({}).optotrak == BodyLayout()
    cfg = parse_config({"optotrak": {"markers_mm": [[0, 0, 0], [50, 0, 0], [0, 50, 0]]}})
    assert cfg.optotrak.count == 3
    with pytest.raises(ConfigError, match=r"optotrak\.markers_mm\[1\]"):
        parse_config({"optotrak": {"markers_mm": [[0, 0, 0], [50, 0], [0, 50, 0]]}})
    with pytest.raises(ConfigError, match="collinear"):
        parse_config({"optotrak": {"markers_mm": [[0, 0, 0], [50, 0, 0], [100, 0, 0]]}})
    with pytest.raises(ConfigError, match=r"optotrak\.max_rms"):
        parse_config({"optotrak": {"max_rms": 2}})
    assert LAYOUTS["cube"].count == 14 and LAYOUTS["sphere"].count == 20
    # the shipped configuration holds the default layout
    assert load_config(CONFIG_DIR / "rx90tui.toml").optotrak == BodyLayout()


def marker_file(path: Path, layout: BodyLayout, frames: int, hide_every: int = 0) -> Path:
    """A marker file of the body translating along x, 1 mm a frame; every ``hide_every``-th
    frame shows only 2 markers; one malformed line in the middle."""
    model = np.asarray(layout.markers_mm)
    lines = ["# time x1 y1 z1 ... (s, mm)"]
    for i in range(frames):
        markers = model + [float(i), 0.0, -1500.0]
        if hide_every and i % hide_every == hide_every - 1:
            markers[2:] = -3.697314e28
        lines.append(" ".join([f"{i / 100:.2f}"] + [f"{v:.6g}" for v in markers.ravel()]))
        if i == frames // 2:
            lines.append("0.5 1 2 3")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_replay_streams_the_fitted_pose_skips_bad_lines_and_saves(tmp_path: Path) -> None:
    """Through the real program: every frame with a usable body is a P1 line with its pose;
    the frames with 2 markers are said lost and not streamed; a bad line is named, skipped."""
    import socket

    layout = BodyLayout()
    markers = marker_file(tmp_path / "m.txt", layout, 40, hide_every=10)
    port = free_port()
    save = tmp_path / "opto.p1"
    prog = Program(
        "optotrak", "--replay", str(markers), "--rate", "200", "--port", str(port),
        "--save", str(save),
    )  # fmt: skip
    try:
        prog.wait_line(r"serving P1 on 127\.0\.0\.1:\d+")
        prog.wait_line(r"starts when the first client connects")
        with socket.create_connection(("127.0.0.1", port), timeout=10) as client:
            client.settimeout(10)
            received = b""
            while received.count(b"\n") < 36:
                chunk = client.recv(65536)
                assert chunk, "the driver closed before streaming every frame"
                received += chunk
        prog.wait_line(r"body lost: 2 of 6 markers visible")
        prog.wait_line(r"body visible again \(was: body lost: 2 of 6 markers visible")
        prog.wait_line(r"m\.txt:23: 4 fields, expected 19")
        prog.wait_line(r"source ended: 40 frames, 36 streamed, 4 body lost, 1 bad lines")
        assert prog.wait(20) == 0
    finally:
        prog.stop()
    samples = [parse_pose_line(x) for x in save.read_text().splitlines()]
    assert len(samples) == 36
    assert [parse_pose_line(x) for x in received.decode().splitlines()] == samples
    for s in samples:
        i = round(s.site_time * 100)
        assert i % 10 != 9
        assert (s.x, s.y, s.z) == pytest.approx((i / 1000, 0.0, -1.5), abs=1e-6)
        assert max(abs(s.phi), abs(s.theta), abs(s.psi)) < 1e-6


def test_bad_arguments_and_an_unreadable_replay_are_one_clear_line(tmp_path: Path) -> None:
    out = rx90tui("optotrak", "--replay", str(tmp_path / "none.txt"), "--port", "0")
    assert out.returncode == 1 and "cannot read" in out.stderr and "Traceback" not in out.stderr
    out = rx90tui("optotrak", "--simulate", "--rate", "0")
    assert out.returncode == 2 and "--rate" in out.stderr
    bad = tmp_path / "bad.toml"
    bad.write_text("[optotrak]\nmarkers_mm = [[0, 0, 0]]\n")
    out = rx90tui("optotrak", "--simulate", "--config", str(bad))
    assert out.returncode == 2 and "optotrak.markers_mm" in out.stderr


def test_the_daemon_follows_the_simulated_optotrak_and_the_arm_moves(tmp_path: Path) -> None:
    """End to end, as run on the cell: ``rx90tui optotrak --simulate`` on the Optotrak's
    port, the daemon with ``SiteM = 0``; the telemetry's joints change."""
    ports = {name: free_port() for name in ("ihm", "dreams", "opto")}
    cfg = ports_config(
        tmp_path / "cell.toml", ports, "[params]\nSiteM = 0\nDREAMS_Telem = 1\nRobotRX90 = 1\n"
    )
    driver = Program("optotrak", "--simulate", "--port", str(ports["opto"]), "--seed", "7")
    daemon = None
    try:
        driver.wait_line(r"serving P1 on 127\.0\.0\.1:")
        daemon = Program("daemon", "--config", str(cfg))
        daemon.wait_line("daemon running")
        driver.wait_line(r"client 127\.0\.0\.1:\d+ connected")
        daemon.wait_line(r"teleoperation engaged", timeout=30)
        lines = rx90tui("dreams", "--config", str(cfg), "--count", "100").stdout.splitlines()
        assert len(lines) == 100
        joints = [[float(v) for v in x.split(" ", 4)[4].rstrip(";").split(",")] for x in lines]
        travel = np.max(np.abs(np.array(joints[-1]) - np.array(joints[0])))
        assert travel > 1e-3, f"the arm did not move: {lines[0]} … {lines[-1]}"
    finally:
        if daemon is not None:
            daemon.stop()
        driver.stop()


def test_a_body_that_jumps_faster_than_a_hand_is_rejected_and_counted(caplog) -> None:
    """Issue 18 point 3 (the Optotrak where it applies): a fit that jumps 300 mm in 10 ms (a
    marker swapped, another body) is not streamed; the next frames near the hand are."""
    import logging

    from rx90tui.drivers.optotrak import MarkerFrame, OptotrakDriver
    from rx90tui.drivers.stream import P1Stream

    layout = BodyLayout()
    model = np.asarray(layout.markers_mm)
    stream = P1Stream("optotrak", "127.0.0.1", 0)
    driver = OptotrakDriver(layout, source=None, stream=stream)  # type: ignore[arg-type]

    def frame(i: int, x_mm: float) -> MarkerFrame:
        return MarkerFrame(i / 100, model + [x_mm, 0.0, -1500.0])

    with caplog.at_level(logging.WARNING, logger="rx90tui.drivers.optotrak"):
        assert driver.handle(frame(0, 0.0)) and driver.handle(frame(1, 5.0))
        assert not driver.handle(frame(2, 305.0))  # 30 m/s
        assert driver.handle(frame(3, 12.0))
    assert driver.counters.implausible == 1 and driver.counters.streamed == 3
    assert "frame rejected: moved 300 mm in 10 ms (over 3 m/s)" in caplog.text


def read_until_closed(port: int, timeout_s: float = 30) -> list[str]:
    """Every P1 line a real TCP client gets from the driver, until the driver closes."""
    import socket

    received = b""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as client:
        client.settimeout(timeout_s)
        while chunk := client.recv(65536):
            received += chunk
    return received.decode("ascii").splitlines()


def test_the_shipped_sample_replays_as_p1_with_the_body_hidden_then_seen_again() -> None:
    """Issue 18 point 15: the package ships a marker file; ``--replay`` of it streams the
    simulated hand's poses to a TCP client, says the body is lost while it is covered and
    "body visible again" (not "device back") when it comes back."""
    from rx90tui.drivers.optotrak import SAMPLE_MARKERS
    from rx90tui.sim.optotrak_sim import BODY_CENTRE_M, SAMPLE_COVERED_S

    header = [x for x in SAMPLE_MARKERS.read_text().splitlines() if x.startswith("#")]
    assert any("simulator" in x for x in header), header
    port = free_port()
    prog = Program("optotrak", "--replay", str(SAMPLE_MARKERS), "--rate", "0", "--port", str(port))
    try:
        prog.wait_line(r"starts when the first client connects")
        lines = read_until_closed(port)
        prog.wait_line(r"body lost: 0 of 6 markers visible")
        prog.wait_line(r"body visible again \(was: body lost: 0 of 6 markers visible")
        ended = prog.wait_line(r"source ended: 400 frames, (\d+) streamed, (\d+) body lost")
        assert prog.wait(20) == 0
    finally:
        prog.stop()
    assert "device back" not in prog.text and "bad lines" in ended and ", 0 bad lines" in ended
    samples = [parse_pose_line(x) for x in lines]
    assert len(samples) == int(ended.split(" streamed")[0].rsplit(" ", 1)[1]) > 300
    times = [s.site_time for s in samples]
    assert times == sorted(times) and times[-1] > 3.9
    start, end = SAMPLE_COVERED_S
    assert not any(start <= t < end for t in times)  # nothing while covered
    assert any(start - 0.1 < t < start for t in times) and any(end <= t < end + 0.1 for t in times)
    centre = np.array(BODY_CENTRE_M)
    for s in samples:  # the hand's motion about 1.5 m in front of the camera, never a jump
        assert np.linalg.norm(np.array([s.x, s.y, s.z]) - centre) < 0.2, s


def test_saved_markers_replay_to_the_same_poses(tmp_path: Path) -> None:
    """Issue 18 point 15: ``--simulate --save-markers FILE`` writes the raw frames the driver
    received (its hidden markers too) in the marker format; ``--replay FILE`` streams the very
    poses the simulation streamed, line for line."""
    live_port, replay_port = free_port(), free_port()
    markers, live_p1, replay_p1 = tmp_path / "m.markers", tmp_path / "live.p1", tmp_path / "r.p1"
    live = Program(
        "optotrak", "--simulate", "--seed", "5", "--port", str(live_port),
        "--save-markers", str(markers), "--save", str(live_p1),
    )  # fmt: skip
    try:
        live.wait_line(r"serving P1 on")
        import socket

        with socket.create_connection(("127.0.0.1", live_port), timeout=10) as client:
            client.settimeout(10)
            got = b""
            while got.count(b"\n") < 150:  # 1.5 s of the simulated body
                chunk = client.recv(65536)
                assert chunk, "the driver closed"
                got += chunk
        live.signal()
        assert live.wait(20) == 0
    finally:
        live.stop()
    saved = re.search(r"(\d+) marker frames saved to .*m\.markers", live.text)
    assert saved, live.text
    text = markers.read_text()
    frames = [x for x in text.splitlines() if not x.startswith("#")]
    assert text.startswith("# rx90tui optotrak --save-markers") and len(frames) == int(saved[1])
    assert "-3.697314e+28" in text  # hidden markers kept as the camera reported them
    replay = Program(
        "optotrak", "--replay", str(markers), "--rate", "0", "--port", str(replay_port),
        "--save", str(replay_p1),
    )  # fmt: skip
    try:
        replay.wait_line(r"starts when the first client connects")
        lines = read_until_closed(replay_port)
        replay.wait_line(rf"source ended: {len(frames)} frames, .*0 bad lines")
        assert replay.wait(20) == 0
    finally:
        replay.stop()
    streamed = live_p1.read_text().splitlines()
    assert len(streamed) >= 150
    assert lines == streamed == replay_p1.read_text().splitlines()


def test_save_markers_refuses_a_bad_path_and_an_existing_file(tmp_path: Path) -> None:
    """A path that cannot be made, or a file already there (never overwritten): one line
    naming the file, exit 1, before anything listens."""
    for path in (tmp_path / "no" / "dir" / "m.markers", tmp_path):
        out = rx90tui("optotrak", "--simulate", "--port", "0", "--save-markers", str(path))
        assert out.returncode == 1, out
        assert f"cannot save markers to {path}" in out.stderr and "Traceback" not in out.stderr
    kept = tmp_path / "kept.markers"
    kept.write_text("# an earlier recording\n")
    out = rx90tui("optotrak", "--simulate", "--port", "0", "--save-markers", str(kept))
    assert out.returncode == 1 and "File exists" in out.stderr
    assert kept.read_text() == "# an earlier recording\n"
    # the port taken: it cannot start, and leaves no empty file to refuse the next try
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = str(taken.getsockname()[1])
        new = tmp_path / "new.markers"
        out = rx90tui("optotrak", "--simulate", "--port", port, "--save-markers", str(new))
    assert out.returncode == 1 and "cannot start" in out.stderr and not new.exists()


def test_a_marker_recording_that_cannot_be_written_stops_once_and_streaming_goes_on(
    caplog,
) -> None:
    """Disk full (``/dev/full``, ENOSPC) while saving markers: one error naming the file,
    the recording stops, and the driver keeps streaming every pose."""
    import logging

    from rx90tui.drivers.optotrak import MarkerFrame, MarkerRecorder, OptotrakDriver
    from rx90tui.drivers.stream import P1Stream

    layout = BodyLayout()
    model = np.asarray(layout.markers_mm)
    stream = P1Stream("optotrak", "127.0.0.1", 0)
    clock = iter(float(i) for i in range(1000))  # every frame 1 s later: each one flushes
    full = open("/dev/full", "w", encoding="ascii")  # noqa: SIM115 (the recorder closes it)
    saver = MarkerRecorder(full, "/dev/full", stream.log, now=lambda: next(clock))
    driver = OptotrakDriver(layout, None, stream, save_markers=saver)  # type: ignore[arg-type]
    with caplog.at_level(logging.INFO, logger="rx90tui.drivers.optotrak"):
        for i in range(5):
            assert driver.handle(MarkerFrame(i / 100, model + [float(i), 0.0, -1500.0]))
        saver.close()
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1, caplog.text
    assert "cannot write marker frames to /dev/full: No space left on device" in errors[0].message
    assert saver.failed and driver.counters.streamed == 5 and full.closed
