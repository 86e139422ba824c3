"""Registering a tracker to the robot: simulated pairs under a known transform plus noise are
recovered within the noise, by both methods; degenerate sets are refused with the reason."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.rotations import matrix_to_rpy, rotation_angle_between, rpy_to_matrix
from rx90tui.arm.settings import ArmSettings
from rx90tui.calibration.config_file import CalibrationWriteError, write_calibration
from rx90tui.calibration.registration import DegenerateSet, register_hand_eye, register_points
from rx90tui.config import load_config
from rx90tui.core.events import Event, JointsSampled, SampleReceived
from rx90tui.record.format import encode_event, encode_header
from rx90tui.teleop.mapping import calibration_pose
from tests.procs import rx90tui

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"

NOISE_M = 0.0005  # tracker position noise (0.5 mm)
NOISE_RAD = math.radians(0.1)  # tracker orientation noise
MODEL = ArmModel(ArmSettings())
SPREAD_DEG = [
    [0, -60, 135, 0, 60, 0],
    [30, -50, 120, 20, 50, -30],
    [-35, -70, 140, -25, 70, 40],
    [15, -30, 100, 40, 30, 10],
    [-20, -80, 150, -40, 80, -50],
    [40, -65, 110, 10, 45, 60],
    [-10, -45, 125, 60, 65, -20],
    [25, -75, 145, -60, 55, 30],
]


def pairs(
    rng: np.random.Generator, tracker_in_world: Pose, sensor_in_flange: Pose, joints_deg
) -> tuple[list[Pose], list[Pose]]:
    """(flange_in_world, sensor_in_tracker) at each pose, the tracker's reading noisy."""
    flanges, sensors = [], []
    x_inv_r = tracker_in_world.rotation.T
    for q in joints_deg:
        a = MODEL.flange_pose(np.radians(q))
        sensor_world_r = a.rotation @ sensor_in_flange.rotation
        sensor_world_p = a.position_m + a.rotation @ sensor_in_flange.position_m
        b_r = x_inv_r @ sensor_world_r
        b_p = x_inv_r @ (sensor_world_p - tracker_in_world.position_m)
        turn = rng.normal(0, NOISE_RAD, 3)
        b_r = b_r @ rpy_to_matrix(*turn)
        flanges.append(a)
        sensors.append(Pose(b_p + rng.normal(0, NOISE_M, 3), b_r))
    return flanges, sensors


def random_pose(rng: np.random.Generator, reach_m: float) -> Pose:
    return Pose(
        rng.uniform(-reach_m, reach_m, 3), rpy_to_matrix(*rng.uniform(-math.pi, math.pi, 3))
    )


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_both_methods_recover_a_known_transform_within_noise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    truth = random_pose(rng, 2.0)
    offset = random_pose(rng, 0.1)
    flanges, sensors = pairs(rng, truth, offset, SPREAD_DEG)
    for reg in (register_points(flanges, sensors, offset), register_hand_eye(flanges, sensors)):
        x = reg.tracker_in_world
        assert rotation_angle_between(x.rotation, truth.rotation) < 0.01
        # what matters to the operator: a point of the working volume, seen by the tracker,
        # lands where it is in World (the origin itself may be metres away, its error
        # amplified by the lever arm)
        # (points within the box of the arm's positions: the volume the pairs sampled)
        where = np.array([a.position_m for a in flanges])
        for point in rng.uniform(where.min(axis=0), where.max(axis=0), (20, 3)):
            seen = truth.rotation.T @ (point - truth.position_m)
            assert np.linalg.norm(x.position_m + x.rotation @ seen - point) < 10 * NOISE_M
        assert reg.rms_position_m < 4 * NOISE_M
        assert len(reg.residuals) == len(SPREAD_DEG)
    he = register_hand_eye(flanges, sensors)
    assert np.linalg.norm(he.sensor_in_flange.position_m - offset.position_m) < 0.005
    assert he.rms_rotation_rad is not None and he.rms_rotation_rad < 4 * NOISE_RAD


def test_without_noise_the_transform_is_exact() -> None:
    rng = np.random.default_rng(1)
    truth = random_pose(rng, 1.0)
    offset = random_pose(rng, 0.1)
    flanges, _ = pairs(rng, truth, offset, SPREAD_DEG)
    exact = []  # the readings without noise
    for a in flanges:
        r = truth.rotation.T @ a.rotation @ offset.rotation
        p = truth.rotation.T @ (a.position_m + a.rotation @ offset.position_m - truth.position_m)
        exact.append(Pose(p, r))
    reg = register_hand_eye(flanges, exact)
    np.testing.assert_allclose(reg.tracker_in_world.position_m, truth.position_m, atol=1e-8)
    np.testing.assert_allclose(reg.tracker_in_world.rotation, truth.rotation, atol=1e-8)
    np.testing.assert_allclose(reg.sensor_in_flange.position_m, offset.position_m, atol=1e-8)


def test_a_degenerate_set_is_refused_with_the_reason() -> None:
    rng = np.random.default_rng(3)
    truth, offset = random_pose(rng, 1.0), Pose(np.zeros(3), np.eye(3))
    with pytest.raises(DegenerateSet, match="at least 4"):
        register_points(*pairs(rng, truth, offset, SPREAD_DEG[:3]), offset)
    # only joint 1 turns: the flange stays on a horizontal circle -> coplanar positions
    flat = [[a, -60, 135, 0, 60, 0] for a in (-40, -20, 0, 20, 40)]
    with pytest.raises(DegenerateSet, match="coplanar"):
        register_points(*pairs(rng, truth, offset, flat), offset)
    # only joint 2 turns, a little: nearly collinear
    line = [[0, b, 135, 0, 60, 0] for b in (-62, -61, -60, -59, -58)]
    with pytest.raises(DegenerateSet, match="collinear|spread"):
        register_points(*pairs(rng, truth, offset, line), offset)
    # poses bunched together
    close = [[q + 0.2 * i for q in SPREAD_DEG[0]] for i in range(6)]
    with pytest.raises(DegenerateSet, match="spread only"):
        register_hand_eye(*pairs(rng, truth, offset, close))
    # positions spread in 3D but the tool only ever turns about z: fine for the point
    # registration, not for the hand-eye problem (the rotation about z is undetermined)
    flanges = [
        Pose(rng.uniform(-0.5, 0.5, 3), rpy_to_matrix(0.0, 0.0, yaw))
        for yaw in np.linspace(-1.0, 1.0, 6)
    ]
    sensors = [Pose(a.position_m, a.rotation) for a in flanges]
    register_points(flanges, sensors, offset)
    with pytest.raises(DegenerateSet, match="single axis"):
        register_hand_eye(flanges, sensors)


# -- the command, from a recorded session to the configuration file ------------------------------
def write_session(
    path: Path, truth: Pose, offset: Pose, joints_deg, seed: int = 5, start_t: float = 0.0
) -> Path:
    """A session as the recorder writes it: at each position the arm stands still 1.5 s
    (joints at 50 Hz, the site's noisy samples at 100 Hz), and moves 0.5 s between. The
    recording starts at ``start_t`` on the daemon's clock (its header's ``t``)."""
    rng = np.random.default_rng(seed)
    out = [encode_header(part=0, t=start_t, wall=1.7e9, config={}, project_version="test")]
    t = start_t

    def event(payload, source: str) -> None:
        out.append(encode_event(Event(t, 1.7e9 + t, source, payload)))

    previous = np.radians(joints_deg[0])
    for q_deg in joints_deg:
        q = np.radians(q_deg)
        for k in range(25):  # moving: joints between the previous position and this one
            t += 0.02
            mid = previous + (q - previous) * (k + 1) / 25
            event(JointsSampled(t, tuple(mid), tuple(mid)), "arm")
        for k in range(150):  # still: samples every 10 ms, joints every 20 ms
            t += 0.01
            if k % 2 == 0:
                event(JointsSampled(t, tuple(q), tuple(q)), "arm")
            _, (b,) = pairs(rng, truth, offset, [q_deg])
            values = (t, *b.position_m.tolist(), *matrix_to_rpy(b.rotation))
            event(SampleReceived(0, " ".join(map(str, values)), values), "site 0")
        previous = q
    path.write_bytes(b"".join(out))
    return path


def test_calibrate_solves_from_a_session_and_writes_the_configuration(tmp_path: Path) -> None:
    truth = Pose(np.array([1.2, -0.4, 0.3]), rpy_to_matrix(0.1, -0.2, 2.5))
    offset = Pose(np.array([0.02, -0.01, 0.08]), rpy_to_matrix(0.3, 0.0, -0.4))
    session = write_session(tmp_path / "cal.jsonl", truth, offset, SPREAD_DEG)
    shipped = (CONFIG_DIR / "rx90tui.toml").read_text()
    cfg = tmp_path / "cell.toml"
    cfg.write_text(shipped)
    out = rx90tui("calibrate", "opto", "--session", str(session), "--config", str(cfg), "--write")
    assert out.returncode == 0, out.stderr
    assert "method: hand-eye" in out.stdout and out.stdout.count(" mm  ") == len(SPREAD_DEG)
    assert (tmp_path / "cell.toml.bak").read_text() == shipped
    cal = load_config(cfg).teleop.calibration
    got = calibration_pose(cal["opto"])
    assert rotation_angle_between(got.rotation, truth.rotation) < 0.005
    assert np.linalg.norm(got.position_m - truth.position_m) < 0.01
    assert cal["fob"] == load_config(CONFIG_DIR / "rx90tui.toml").teleop.calibration["fob"]
    # the rest of the file is as it was: only the opto table's two keys changed (+ a comment)
    before, after = shipped.splitlines(), cfg.read_text().splitlines()
    changed = [line for line in after if line not in before]
    assert len(changed) == 3 and changed[0].startswith("# rx90tui calibrate")
    assert len(after) == len(before) + 1
    # again, with the offset known: point registration; a second run replaces, not appends
    x, y, z = offset.position_m.tolist()
    out = rx90tui("calibrate", "opto", "--session", str(session), "--config", str(cfg),
                  "--offset", str(x), str(y), str(z), "--write")  # fmt: skip
    assert out.returncode == 0 and "method: points" in out.stdout, out.stderr
    assert len(cfg.read_text().splitlines()) == len(before) + 1
    got = calibration_pose(load_config(cfg).teleop.calibration["opto"])
    assert np.linalg.norm(got.position_m - truth.position_m) < 0.01


def test_calibrate_gives_times_since_the_recording_started_as_session_info_does(
    tmp_path: Path,
) -> None:
    """Issue 18 point 17: calibrate printed the daemon's monotonic clock ("still at
    t=1542.90 s") where ``session info`` gives seconds since the recording started."""
    truth = Pose(np.array([1.2, -0.4, 0.3]), rpy_to_matrix(0.1, -0.2, 2.5))
    offset = Pose(np.array([0.02, -0.01, 0.08]), rpy_to_matrix(0.3, 0.0, -0.4))
    session = write_session(tmp_path / "cal.jsonl", truth, offset, SPREAD_DEG, start_t=1540.0)
    # then the arm stands still 1.2 s more with no site sample: a still instant skipped
    end = 1540.0 + 2.0 * len(SPREAD_DEG)
    q = tuple(np.radians(SPREAD_DEG[0]).tolist())
    with session.open("ab") as f:
        for k in range(61):
            t = end + 0.02 * k
            f.write(encode_event(Event(t, 1.7e9 + t, "arm", JointsSampled(t, q, q))))
    info = rx90tui("session", "info", str(session))
    n = len(SPREAD_DEG)
    assert info.returncode == 0 and f"duration: {2 * n + 1.2:.3f} s" in info.stdout, info
    out = rx90tui("calibrate", "opto", "--session", str(session))
    assert out.returncode == 0, out.stderr
    times = [float(t) for t in re.findall(r"t=\s*([0-9.]+) s", out.stdout)]
    # the skipped still instant first, then each position's: the first from the first joints
    # (the arm starts there), the others after 0.5 s of moving, 2 s apart
    expected = [2.0 * n, 0.02] + [0.5 + 2.0 * k for k in range(1, n)]
    assert times == pytest.approx(expected, abs=0.011), out.stdout
    assert f"skipped: still at t={2.0 * n:.2f} s for 1.2 s: 0 site samples" in out.stdout


def test_calibrate_refuses_a_degenerate_session_and_leaves_the_file_alone(tmp_path: Path) -> None:
    truth = Pose(np.array([1.0, 0.0, 0.0]), np.eye(3))
    offset = Pose(np.zeros(3), np.eye(3))
    flat = [[a, -60, 135, 0, 60, 0] for a in (-40, -20, 0, 20, 40)]
    session = write_session(tmp_path / "flat.jsonl", truth, offset, flat)
    cfg = tmp_path / "cell.toml"
    cfg.write_text("[params]\nSiteM = 0\n")
    out = rx90tui("calibrate", "opto", "--session", str(session), "--config", str(cfg), "--write")
    assert out.returncode == 1 and "coplanar" in out.stderr, out
    assert cfg.read_text() == "[params]\nSiteM = 0\n" and not (tmp_path / "cell.toml.bak").exists()
    few = write_session(tmp_path / "few.jsonl", truth, offset, SPREAD_DEG[:3])
    out = rx90tui("calibrate", "opto", "--session", str(few), "--config", str(cfg))
    assert out.returncode == 1 and "3 still instants" in out.stderr, out


def test_a_calibration_table_is_appended_when_missing_and_refused_when_inline(
    tmp_path: Path,
) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("# my cell\n[params]\nSiteM = 0")
    write_calibration(cfg, "fob", (0.1, 0.2, 0.3), (0.0, 0.5, -1.0), "rx90tui calibrate test")
    assert cfg.read_text().startswith("# my cell\n[params]\nSiteM = 0\n")
    cal = load_config(cfg).teleop.calibration["fob"]
    assert cal.xyz_m == (0.1, 0.2, 0.3) and cal.rpy_rad == (0.0, 0.5, -1.0)
    inline = "[teleop]\ncalibration = { opto = { xyz_m = [0, 0, 0] } }\n"
    cfg.write_text(inline)
    with pytest.raises(CalibrationWriteError, match="edit it by hand|by hand"):
        write_calibration(cfg, "opto", (0.1, 0.2, 0.3), (0.0, 0.0, 0.0), "x")
    assert cfg.read_text() == inline
