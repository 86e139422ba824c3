"""`kin fk` / `kin ik`: what an operator or a script gets from the command line."""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys

import pytest

from rx90tui.commands import kin as kin_cli

REPO = pathlib.Path(__file__).resolve().parents[1]


def run_kin(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """Parse as the lead's `rx90tui kin ...` does (add_parser on a subparsers object)."""
    parser = argparse.ArgumentParser(prog="rx90tui")
    kin_cli.add_parser(parser.add_subparsers(dest="command", required=True))
    code = kin_cli.run(parser.parse_args(["kin", *argv]))
    out, err = capsys.readouterr()
    return code, out, err


def test_fk_json_at_ready_is_straight_up(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_kin(["fk", "0", "-90", "90", "0", "0", "0", "--deg", "--json"], capsys)
    assert code == 0
    report = json.loads(out)
    assert report["position_m"] == pytest.approx([0.0, 0.0, 0.985], abs=1e-12)
    assert report["condition_number"] is None  # singular: no number, valid JSON
    assert report["within_ranges"] is True


def test_fk_text_shows_position_rpy_and_vplus_angles(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_kin(
        ["fk", "0", "-74.145", "143.465", "53.879", "54.867", "-0.005", "--deg"], capsys
    )
    assert code == 0
    assert (
        "0.604182    0.056152    0.570733" in out
    )  # the controller printed 604.187 56.152 570.727
    assert "42.99" in out and "104.34" in out and "51.26" in out  # V+ y p r


def test_fk_in_radians_warns_outside_the_ranges(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_kin(["fk", "3", "0", "0", "0", "0", "0"], capsys)
    assert code == 0
    assert "warning: outside the joint ranges: J1 = 171.89°" in out


def test_ik_json_returns_the_start_pose_for_its_own_pose(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, out, _ = run_kin(
        ["ik", "0.719771", "0", "0.446076", "180", "45", "180", "--deg", "--json"], capsys
    )
    assert code == 0
    report = json.loads(out)
    assert report["joints"] == pytest.approx([0.0, -60.0, 135.0, 0.0, 60.0, 0.0], abs=1e-3)
    assert report["config"] == {"shoulder": "righty", "elbow": "up", "wrist": "noflip"}


def test_ik_all_lists_every_solution_with_its_configuration(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, out, _ = run_kin(
        ["ik", "0.5", "0.1", "0.4", str(math.pi), "0", "0", "--all", "--json"], capsys
    )
    assert code == 0
    report = json.loads(out)
    assert len(report["solutions"]) >= 2
    assert report["joints"] in [s["joints"] for s in report["solutions"]]


def test_ik_with_a_requested_configuration(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run_kin(
        ["ik", "0.719771", "0", "0.446076", "180", "45", "180", "--deg", "--elbow", "down"], capsys
    )
    assert code == 0
    assert "righty/down/noflip" in out


def test_ik_unreachable_prints_the_reason_and_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run_kin(["ik", "2", "0", "0", "0", "0", "0"], capsys)
    assert code == 1
    assert out == ""
    assert "Unreachable" in err and "out of reach" in err
    code, out, _ = run_kin(["ik", "2", "0", "0", "0", "0", "0", "--json"], capsys)
    assert code == 1
    assert json.loads(out)["error"] == "Unreachable"


def test_ik_singular_target_reports_near_singular(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run_kin(["ik", "0", "0", "0.985", "0", "0", "0"], capsys)
    assert code == 1
    assert "NearSingular" in err


def test_non_finite_or_missing_values_are_usage_errors(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as caught:
        run_kin(["fk", "0", "0", "nan", "0", "0", "0"], capsys)
    assert caught.value.code == 2
    assert "not a finite number" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        run_kin(["ik", "0.5", "0.1"], capsys)


def test_module_runs_as_a_script() -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "rx90tui.commands.kin",
            "fk",
            "0",
            "-90",
            "90",
            "0",
            "0",
            "0",
            "--deg",
            "--json",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["position_m"][2] == pytest.approx(0.985)
