"""The arm's settings and kinematic model: real controller readings, Jacobian, limits."""

from __future__ import annotations

import math
import pathlib
import tomllib

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import CHARACTERISTIC_LENGTH_M, ArmModel, Pose, joint_variants
from rx90tui.arm.rotations import rotation_angle_between, rpy_to_matrix, zyz_to_matrix
from rx90tui.arm.settings import ArmSettings, packaged_urdf_path
from rx90tui.errors import ConfigError


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel(ArmSettings())


# Real `WHERE` readings of an RX90 under V+ (sdobz/staubli_robot, writeup/07-implementation.md
# and REFERENCES.md): joints (deg) → X Y Z (mm), y p r (deg).
READINGS = [
    (
        (0.000, -90.001, 89.993, 0.000, -0.000, -0.005),
        (-0.077, 0.000, 985.000),
        (179.999, 0.008, 179.995),
    ),
    (
        (0.000, -74.145, 143.465, 53.879, 54.867, -0.005),
        (604.187, 56.152, 570.727),
        (42.991, 104.348, 51.261),
    ),
]


@pytest.mark.parametrize(("joints_deg", "xyz_mm", "ypr_deg"), READINGS)
def test_fk_reproduces_real_controller_readings(
    model: ArmModel, joints_deg: tuple, xyz_mm: tuple, ypr_deg: tuple
) -> None:
    pose = model.fk(np.radians(joints_deg))
    assert np.max(np.abs(pose.position_m * 1000.0 - np.array(xyz_mm))) < 0.05
    # V+ prints y p r to 0.001°; allow a few of those digits.
    expected = zyz_to_matrix(*np.radians(ypr_deg))
    assert math.degrees(rotation_angle_between(pose.rotation, expected)) < 0.01


def test_model_zero_is_the_arm_straight_up(model: ArmModel) -> None:
    ready_vplus = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(model.to_model(ready_vplus), np.zeros(6), atol=1e-15)
    pose = model.fk(ready_vplus)
    np.testing.assert_allclose(pose.position_m, [0.0, 0.0, 0.985], atol=1e-12)
    np.testing.assert_allclose(pose.rotation, np.eye(3), atol=1e-12)


def test_joint_convention_round_trip_with_signs_and_offsets() -> None:
    custom = ArmModel(
        ArmSettings(joint_sign=(1, -1, 1, -1, 1, 1), joint_offset_deg=(10, 90, -90, 0, 5, 0))
    )
    q = np.array([0.1, -0.2, 0.3, 0.4, 0.5, 0.6])
    np.testing.assert_allclose(custom.from_model(custom.to_model(q)), q, atol=1e-15)
    np.testing.assert_allclose(
        custom.to_model(q),
        [
            0.1 + math.radians(10),
            0.2 + math.pi / 2,
            0.3 - math.pi / 2,
            -0.4,
            0.5 + math.radians(5),
            0.6,
        ],
    )


def test_start_pose_is_well_conditioned_and_ready_is_singular(model: ArmModel) -> None:
    start = model.settings.start_pose_rad
    assert model.condition_number(start) < model.settings.singular_slow_cond
    assert model.manipulability(start) > 0.1
    ready = np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])
    assert model.condition_number(ready) == math.inf
    assert model.manipulability(ready) < 1e-12


def test_jacobian_matches_finite_differences_of_fk_in_user_convention() -> None:
    settings = ArmSettings(
        joint_sign=(1, -1, 1, 1, -1, 1), tool_xyz_m=(0.02, -0.01, 0.1), tool_rpy_rad=(0.1, 0.2, 0.3)
    )
    custom = ArmModel(settings)
    q = np.radians([20.0, -50.0, 120.0, 30.0, 45.0, -10.0])
    jac = custom.jacobian(q)
    h = 1e-7
    base = custom.fk(q)
    for j in range(6):
        dq = np.zeros(6)
        dq[j] = h
        moved = custom.fk(q + dq)
        linear = (moved.position_m - base.position_m) / h
        angular = pin.log3(moved.rotation @ base.rotation.T) / h  # world-frame rotation rate
        np.testing.assert_allclose(jac[:3, j], linear, atol=1e-5)
        np.testing.assert_allclose(jac[3:, j], angular, atol=1e-5)


def test_tool_offset_is_applied_in_the_flange_frame() -> None:
    settings = ArmSettings(tool_xyz_m=(0.0, 0.0, 0.1), tool_rpy_rad=(0.0, 0.0, math.pi / 2))
    with_tool = ArmModel(settings)
    q = settings.start_pose_rad
    flange = with_tool.flange_pose(q)
    tool = with_tool.fk(q)
    np.testing.assert_allclose(
        tool.position_m, flange.position_m + 0.1 * flange.rotation[:, 2], atol=1e-12
    )
    np.testing.assert_allclose(
        tool.rotation, flange.rotation @ rpy_to_matrix(0, 0, math.pi / 2), atol=1e-12
    )


def test_within_limits_and_violations(model: ArmModel) -> None:
    q = model.settings.start_pose_rad
    assert model.within_limits(q)
    assert not model.within_limits(q, margin_rad=math.radians(61.0))  # J5 = 60° of 120°
    beyond = q.copy()
    beyond[4] = math.radians(121.0)
    assert not model.within_limits(beyond)
    assert model.limit_violations(beyond) == ["J5 = 121.00° outside [-105°, 120°]"]
    assert not model.within_limits([0.0] * 5)
    assert not model.within_limits([math.nan] * 6)


def test_wrap_into_limits_picks_the_turn_nearest_the_reference(model: ArmModel) -> None:
    q = np.radians([0.0, -60.0, 135.0, 100.0, 60.0, 0.0])
    wrapped = model.wrap_into_limits(q, reference_rad=np.radians([0, 0, 0, -200, 0, 0]))
    assert wrapped is not None
    assert math.degrees(wrapped[3]) == pytest.approx(-260.0)
    assert model.wrap_into_limits(np.radians([170.0, 0, 0, 0, 0, 0])) is None  # J1 ±160°


def test_joint_variants_enumerates_every_turn_in_range() -> None:
    lo, hi = math.radians(-270.0), math.radians(270.0)
    assert np.degrees(joint_variants(math.radians(100.0), lo, hi)) == pytest.approx([-260.0, 100.0])
    assert np.degrees(joint_variants(math.radians(10.0), lo, hi)) == pytest.approx([10.0])
    assert joint_variants(math.radians(170.0), -math.radians(160.0), math.radians(160.0)) == []


def test_pose_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="position"):
        Pose(np.array([0.0, math.nan, 0.0]), np.eye(3))
    with pytest.raises(ValueError, match="rotation"):
        Pose(np.zeros(3), np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="finite"):
        Pose.from_xyz_rpy(0, 0, 0, math.inf, 0, 0)
    pose = Pose.from_xyz_rpy(0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
    assert pose.to_xyz_rpy() == pytest.approx((0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
    with pytest.raises(ValueError):
        pose.position_m[0] = 1.0  # frozen: read-only arrays


def test_packaged_urdf_limits_agree_with_the_default_settings(model: ArmModel) -> None:
    pm = pin.buildModelFromUrdf(str(packaged_urdf_path()))
    defaults = ArmSettings()
    np.testing.assert_allclose(
        pm.lowerPositionLimit, model.to_model(defaults.q_min_rad), atol=1e-12
    )
    np.testing.assert_allclose(
        pm.upperPositionLimit, model.to_model(defaults.q_max_rad), atol=1e-12
    )
    # The URDF carries the full (uncertain) speeds; the defaults are half of them.
    np.testing.assert_allclose(pm.velocityLimit, 2.0 * defaults.vmax_rad_s, rtol=1e-12)


# --- settings ---------------------------------------------------------------------------


def test_settings_defaults_and_radian_views() -> None:
    s = ArmSettings()
    assert s.urdf_path.is_file()
    assert s.start_pose_deg == (0.0, -60.0, 135.0, 0.0, 60.0, 0.0)
    np.testing.assert_allclose(s.start_pose_rad, np.radians(s.start_pose_deg))
    assert s.control_period_s == 0.004
    assert all(
        v < limit for v, limit in zip(s.vmax_deg_s, (356, 356, 296, 409, 480, 1125), strict=True)
    )


def test_settings_from_mapping_reads_units_in_key_names(tmp_path: pathlib.Path) -> None:
    text = """
[arm]
joint_min_deg = [-150, -200, -50, -200, -100, -200]
vmax_deg_s = [100, 100, 100, 100, 100, 100]
tool_xyz_m = [0, 0, 0.12]
control_period_s = 0.002
max_move_duration_s = 30
"""
    table = tomllib.loads(text)["arm"]
    s = ArmSettings.from_mapping(table, source="cell.toml")
    assert s.joint_min_deg[0] == -150.0
    assert s.vmax_rad_s == pytest.approx(np.radians([100.0] * 6))
    assert s.tool_xyz_m == (0.0, 0.0, 0.12)
    assert s.control_period_s == 0.002
    assert s.max_move_duration_s == 30.0
    assert ArmSettings.from_mapping(s.to_mapping()) == s


def test_settings_relative_urdf_path_is_relative_to_the_config_file(tmp_path: pathlib.Path) -> None:
    (tmp_path / "arm.urdf").write_text(packaged_urdf_path().read_text())
    s = ArmSettings.from_mapping({"urdf_path": "arm.urdf"}, source=str(tmp_path / "cell.toml"))
    assert s.urdf_path == tmp_path / "arm.urdf"
    assert ArmModel(s).fk(s.start_pose_rad).position_m[2] == pytest.approx(0.446076, abs=1e-6)


@pytest.mark.parametrize(
    ("table", "key", "fragment"),
    [
        ({"speed": 3}, "arm.speed", "unknown key"),
        ({"joint_min_deg": [0, 0, 0]}, "arm.joint_min_deg", "list of 6"),
        ({"joint_min_deg": "low"}, "arm.joint_min_deg", "list of 6"),
        ({"vmax_deg_s": [1, 1, 1, 1, 1, float("nan")]}, "arm.vmax_deg_s[5]", "finite"),
        ({"vmax_deg_s": [1, 1, 1, 1, 1, 0]}, "arm.vmax_deg_s", "positive"),
        ({"amax_deg_s2": [1, 1, -1, 1, 1, 1]}, "arm.amax_deg_s2", "positive"),
        ({"jmax_deg_s3": [1, 1, 1, True, 1, 1]}, "arm.jmax_deg_s3[3]", "number"),
        ({"joint_min_deg": [170, -200, -50, -200, -100, -200]}, "arm.joint_min_deg", "J1"),
        ({"joint_sign": [1, 1, 2, 1, 1, 1]}, "arm.joint_sign", "1 or -1"),
        ({"start_pose_deg": [0, -60, 135, 0, 130, 0]}, "arm.start_pose_deg", "J5"),
        ({"control_period_s": 0}, "arm.control_period_s", "(0, 1]"),
        ({"singular_halt_cond": 10}, "arm.singular_halt_cond", "exceed"),
        ({"wrist_singular_deg": -1}, "arm.wrist_singular_deg", "[0, 90)"),
        ({"urdf_path": "missing.urdf"}, "arm.urdf_path", "no such file"),
        ({"tool_rpy_rad": [0, 0]}, "arm.tool_rpy_rad", "list of 3"),
        ({"max_move_duration_s": 0}, "arm.max_move_duration_s", "(0, 7600]"),
        ({"max_move_duration_s": 8000}, "arm.max_move_duration_s", "planner's limit"),
        ({"max_move_duration_s": "2 min"}, "arm.max_move_duration_s", "number"),
    ],
)
def test_settings_reject_bad_values_naming_key_and_file(
    table: dict, key: str, fragment: str
) -> None:
    with pytest.raises(ConfigError) as caught:
        ArmSettings.from_mapping(table, source="/etc/rx90/cell.toml")
    assert caught.value.key == key
    assert fragment in caught.value.problem
    assert caught.value.source == "/etc/rx90/cell.toml"


def test_a_urdf_without_the_rx90_chain_is_a_config_error(tmp_path: pathlib.Path) -> None:
    path = tmp_path / "other.urdf"
    path.write_text('<robot name="x"><link name="a"/></robot>')
    with pytest.raises(ConfigError) as caught:
        ArmModel(ArmSettings(urdf_path=path))
    assert caught.value.key == "arm.urdf_path"


def test_the_per_sample_shortcuts_give_the_plain_queries_values_to_the_bit(
    model: ArmModel,
) -> None:
    """Teleoperation decides every sample on the condition number (numpy's SVD kernel, the
    signs and the homogenising in one division, or from the stopping distance's Jacobian)
    and on the Jacobian with the flange from one forward kinematics: each equals what the plain queries give, to the bit, singular poses
    included, so no verdict changes."""
    rng = np.random.default_rng(7)
    configs = [rng.uniform(model.q_min_rad, model.q_max_rad) for _ in range(200)]
    for q in configs[:50]:  # the wrist straight (J5 = 0 in the model): singular
        q_model = model.to_model(q)
        q_model[4] = 0.0
        configs.append(model.from_model(q_model))
    configs += [np.zeros(6), np.radians([0.0, -90.0, 90.0, 0.0, 0.0, 0.0])]  # READY
    other = model.settings.start_pose_rad
    infinite = 0
    for q in configs:
        jacobian = model.jacobian(q)
        homogenised = jacobian.copy()
        homogenised[:3] /= CHARACTERISTIC_LENGTH_M
        sv = np.linalg.svd(homogenised, compute_uv=False)
        expected = math.inf if sv[-1] <= sv[0] * 1e-12 else float(sv[0] / sv[-1])
        assert model.condition_number(q) == expected
        infinite += expected == math.inf
        model.fk(other)  # the work area holds another pose's kinematics
        flange_jacobian, flange = model.flange_jacobian_and_position(q)
        assert np.array_equal(flange, model.flange_position(q))
        # without a tool the flange is the tool point: the same translational rows
        np.testing.assert_allclose(flange_jacobian, jacobian[:3], rtol=0, atol=1e-15)
    assert infinite >= 1  # READY, at least, is exactly singular


# --- the condition number's bound near an anchor (the follow step's shortcut) ----------------
joint_vector = st.tuples(*[st.floats(-3.0, 3.0)] * 6)
joint_step = st.tuples(*[st.floats(-0.3, 0.3)] * 6)


@settings(max_examples=300, deadline=None)
@given(joint_vector, joint_step, st.sampled_from([1.0, 0.1, 0.01]))
def test_the_condition_bound_from_an_anchor_is_never_below_the_exact_condition_number(
    model: ArmModel, q: tuple[float, ...], step: tuple[float, ...], scale: float
) -> None:
    anchor_q = np.array(q)
    other = anchor_q + scale * np.array(step)
    anchor = model.conditioning(anchor_q)
    assert anchor.condition == model.condition_number(anchor_q)  # the same decomposition
    exact = model.conditioning(other)
    # Weyl: each extreme singular value within the bound's delta of the anchor's
    lipschitz = model.condition_lipschitz
    assert lipschitz is not None
    delta = sum(f * abs(d) for f, d in zip(lipschitz, other - anchor_q, strict=True))
    assert abs(exact.sigma_max - anchor.sigma_max) <= delta + 1e-12
    assert abs(exact.sigma_min - anchor.sigma_min) <= delta + 1e-12
    assert model.condition_number(other) <= model.condition_bound(anchor, other) * (1 + 1e-12)


def test_the_condition_bound_is_tight_near_its_anchor_and_says_nothing_far_from_it(
    model: ArmModel,
) -> None:
    q = np.radians([0.0, 0.0, 0.0, 0.0, 90.0, 0.0])
    anchor = model.conditioning(q)
    assert model.condition_bound(anchor, q) == pytest.approx(anchor.condition)
    # a degree or two of every joint from a well-conditioned pose: within the slowdown
    # threshold, so the follow step needs no decomposition there
    near = q + np.radians([0.5, -0.5, 0.5, 1.0, -1.0, 2.0])
    bound = model.condition_bound(anchor, near)
    assert model.condition_number(near) < bound < model.settings.singular_slow_cond
    # a turn of 60° of the shoulder is beyond what the anchor can vouch for
    assert model.condition_bound(anchor, q + np.radians([60.0, 60.0, 0, 0, 0, 0])) == math.inf
    assert model.condition_bound(anchor, np.full(6, math.nan)) == math.inf


def test_the_tool_reach_bounds_every_column_of_the_tool_jacobian() -> None:
    # with a tool 0.2 m off the flange's axis, each column's translational part (z_j × (p − o_j))
    tooled = ArmModel(ArmSettings(tool_xyz_m=(0.1, 0.05, 0.15)))
    reach = tooled.tool_reach_m
    assert reach is not None and reach[-1] == pytest.approx(math.hypot(0.1, 0.05, 0.15))
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.uniform(tooled.q_min_rad, tooled.q_max_rad)
        columns = np.linalg.norm(tooled.jacobian(q)[:3], axis=0)
        assert np.all(columns <= np.array(reach) + 1e-12)


def test_the_condition_bound_covers_the_decompositions_rounding(model: ArmModel) -> None:
    # Poses whose condition number is the slowdown threshold (the elbow bisected to it), and
    # joints a few ulps away: Weyl's delta is then ~1e-16, below the SVD's own rounding, which
    # the bound's slack must cover (the review found the bound below the exact value there).
    rng = np.random.default_rng(5)
    slow = model.settings.singular_slow_cond
    checked = 0
    for _ in range(300):
        q = np.radians(
            [rng.uniform(-100, 100), rng.uniform(-100, 0), 0.0, rng.uniform(-90, 90)]
            + [rng.uniform(20, 90), rng.uniform(-90, 90)]
        )

        def condition(j3: float, q: np.ndarray = q) -> float:
            return model.condition_number(np.concatenate([q[:2], [j3], q[3:]]))

        lo, hi = math.radians(91.0), math.radians(140.0)
        if not condition(lo) > slow > condition(hi):
            continue
        for _ in range(80):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if condition(mid) > slow else (lo, mid)
        q[2] = hi
        anchor = model.conditioning(q)
        for j in range(6):
            for ulps in (1, -1, 2, -2, 4, -4):
                nudged = q.copy()
                nudged[j] += ulps * np.spacing(nudged[j]) if nudged[j] != 0.0 else ulps * 1e-300
                assert model.condition_number(nudged) <= model.condition_bound(anchor, nudged)
                checked += 1
    assert checked > 1000


def test_an_anchor_of_another_model_vouches_for_nothing(model: ArmModel) -> None:
    q = np.radians([0.0, 0.0, 0.0, 0.0, 90.0, 0.0])
    tooled = ArmModel(ArmSettings(tool_xyz_m=(0.0, 0.0, 0.3)))  # another Jacobian
    assert model.condition_bound(model.conditioning(q), q) < math.inf
    assert tooled.condition_bound(model.conditioning(q), q) == math.inf


def test_the_flange_jacobian_moves_the_flange_not_the_tool() -> None:
    # A 0.3 m tool along the flange's axis, the wrist turning: the tool point moves less than
    # the flange (a turn of J5 about it), and the flange's Jacobian is the one that says so.
    tooled = ArmModel(ArmSettings(tool_xyz_m=(0.0, 0.0, 0.3)))
    q = np.radians([10.0, -40.0, 120.0, 20.0, 50.0, 30.0])
    jacobian, flange = tooled.flange_jacobian_and_position(q)
    for j in range(6):
        step = np.zeros(6)
        step[j] = 1e-7
        moved = (tooled.flange_position(q + step) - tooled.flange_position(q - step)) / 2e-7
        np.testing.assert_allclose(jacobian[:, j], moved, rtol=0, atol=1e-6)
    assert np.max(np.abs(jacobian - tooled.jacobian(q)[:3])) > 0.05  # not the tool's
