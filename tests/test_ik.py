"""Inverse kinematics: closed-form round trips, the nearest-solution rule, errors, DLS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rx90tui.arm import ik
from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.settings import ArmSettings

DEFAULT = ArmModel(ArmSettings())
# A non-default joint convention and a tool: the IK must follow both.
CUSTOM = ArmModel(
    ArmSettings(
        joint_sign=(-1, 1, -1, 1, -1, 1),
        joint_offset_deg=(5.0, 90.0, -80.0, 0.0, 0.0, 10.0),
        joint_min_deg=(-160.0, -227.5, -62.5, -270.0, -120.0, -270.0),
        joint_max_deg=(160.0, 47.5, 222.5, 270.0, 105.0, 270.0),
        start_pose_deg=(0.0, -60.0, 125.0, 0.0, -60.0, 0.0),
        tool_xyz_m=(0.01, -0.02, 0.15),
        tool_rpy_rad=(0.2, -0.1, 0.5),
    )
)


# Ranges of other shapes, for the solve's written-out joint fits and their fallbacks: J1 over
# more than a turn (±200°: two values in range for some angles), J4 and J6 under a turn but
# off-centre (no ±360° variant, the range not holding the whole circle).
OTHER_RANGES = ArmModel(
    ArmSettings(
        joint_min_deg=(-200.0, -137.5, -52.5, -100.0, -105.0, -200.0),
        joint_max_deg=(200.0, 137.5, 232.5, 250.0, 120.0, 100.0),
        start_pose_deg=(0.0, -45.0, 100.0, 0.0, 60.0, 0.0),
    )
)
MODELS = [DEFAULT, CUSTOM, OTHER_RANGES]
MODEL_IDS = ["vplus", "custom-convention-and-tool", "other-ranges"]


def joints_in_range(model: ArmModel) -> st.SearchStrategy[np.ndarray]:
    return st.tuples(
        *(st.floats(lo, hi) for lo, hi in zip(model.q_min_rad, model.q_max_rad, strict=True))
    ).map(np.array)


def assert_reaches(model: ArmModel, q: np.ndarray, target: Pose) -> None:
    position_error, rotation_error = ik.pose_errors(model, q, target)
    assert position_error <= 1e-9
    assert rotation_error <= 1e-9
    assert model.within_limits(q)


@pytest.mark.parametrize("model", [DEFAULT, CUSTOM], ids=["vplus", "custom-convention-and-tool"])
@settings(max_examples=1000, deadline=None)
@given(data=st.data())
def test_every_solution_reaches_the_target_and_the_original_is_among_them(
    model: ArmModel, data: st.DataObject
) -> None:
    q = data.draw(joints_in_range(model))
    target = model.fk(q)
    solutions = ik.solve_all(model, target, reference_rad=q)
    assert solutions
    for solution in solutions:
        assert_reaches(model, solution.q_rad, target)
    # At (or a hair from) a singularity the joints themselves are ill-determined, though the
    # pose is reached; elsewhere the drawn joints must be one of the solutions.
    q_model = model.to_model(q)
    wrist_centre = (
        model.flange_pose(q).position_m
        - model.wrist_to_flange_m * model.flange_pose(q).rotation[:, 2]
    )
    if (
        min(abs(math.sin(q_model[4])), abs(math.sin(q_model[2])), math.hypot(*wrist_centre[:2]))
        > 1e-5
    ):
        assert min(np.max(np.abs(s.q_rad - q)) for s in solutions) < 1e-7


def test_up_to_eight_configurations_and_360_variants() -> None:
    # A pose where all eight configurations fit the ranges (found by the solver itself).
    q = np.radians([10.0, -75.0, 100.0, 100.0, 40.0, -30.0])
    solutions = ik.solve_all(DEFAULT, DEFAULT.fk(q))
    labels = {s.label for s in solutions}
    assert {"righty/up/noflip", "righty/up/flip"} <= labels
    # J4 = 100° also exists as −260° (range ±270°), everything else equal.
    j4 = sorted(
        round(math.degrees(s.q_rad[3]), 6) for s in solutions if s.label == "righty/up/noflip"
    )
    assert j4 == [-260.0, 100.0]
    assert len({tuple(np.round(s.q_rad, 9)) for s in solutions}) == len(solutions)


def test_configuration_names_follow_the_geometry() -> None:
    start = DEFAULT.settings.start_pose_rad  # arm in front, elbow above the line, J5 = +60°
    solutions = {s.label: s for s in ik.solve_all(DEFAULT, DEFAULT.fk(start))}
    np.testing.assert_allclose(solutions["righty/up/noflip"].q_rad, start, atol=1e-12)
    flipped = [s for s in solutions.values() if s.wrist == "flip" and s.elbow == "up"]
    assert flipped and all(s.q_rad[4] < 0 for s in flipped)


def test_nearest_solution_is_the_current_one_when_the_target_is_where_the_arm_is() -> None:
    q = np.radians([30.0, -50.0, 120.0, 100.0, 50.0, 200.0])
    np.testing.assert_allclose(ik.solve_nearest(DEFAULT, DEFAULT.fk(q), q), q, atol=1e-12)


def test_nearest_solution_keeps_the_turn_of_j4_and_j6() -> None:
    q = np.radians([30.0, -50.0, 120.0, -250.0, 50.0, 250.0])
    moved = q + np.radians([1.0, 1.0, -1.0, 1.0, 1.0, 1.0])
    solved = ik.solve_nearest(DEFAULT, DEFAULT.fk(moved), q)
    np.testing.assert_allclose(solved, moved, atol=1e-9)


@pytest.mark.parametrize("model", MODELS, ids=MODEL_IDS)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_nearest_is_the_least_weighted_distance_among_all_solutions(
    model: ArmModel, data: st.DataObject
) -> None:
    # solve_nearest skips branches and ±360° variants it can tell will lose; this checks it
    # against the plain rule over every solution solve_all lists.
    target = model.fk(data.draw(joints_in_range(model)))
    current = data.draw(joints_in_range(model))
    weights = np.array(
        data.draw(st.lists(st.sampled_from([0.0, 0.5, 1.0, 10.0]), min_size=6, max_size=6))
    )
    config = data.draw(
        st.sampled_from([None, {"elbow": "down"}, {"shoulder": "lefty", "wrist": "flip"}])
    )
    candidates = [
        s.q_rad
        for s in ik.solve_all(model, target, verify=False, reference_rad=current)
        if not config or all(getattr(s, key) == value for key, value in config.items())
    ]
    if not candidates:
        with pytest.raises(ik.OutOfRange):
            ik.solve_nearest(model, target, current, weights=weights, config=config)
        return
    least = min(float(np.sum(weights * (q - current) ** 2)) for q in candidates)
    chosen = ik.solve_nearest(
        model, target, current, weights=weights, config=config, check_singular=False
    )
    assert float(np.sum(weights * (chosen - current) ** 2)) == pytest.approx(least, abs=1e-9)
    assert min(float(np.max(np.abs(chosen - q))) for q in candidates) < 1e-9


def test_weights_and_requested_configuration_change_the_choice() -> None:
    q_up = np.radians([0.0, -60.0, 135.0, 0.0, 60.0, 0.0])
    target = DEFAULT.fk(q_up)
    down = ik.solve_nearest(DEFAULT, target, q_up, config={"elbow": "down"})
    np.testing.assert_allclose(np.degrees(down), [0.0, -15.0, 45.0, 0.0, 105.0, 0.0], atol=1e-9)
    # From a start between both, a heavy weight on J5 picks the branch with J5 nearest.
    between = np.radians([0.0, -55.0, 125.0, 0.0, 95.0, 0.0])
    plain = ik.solve_nearest(DEFAULT, target, between)
    weighted = ik.solve_nearest(DEFAULT, target, between, weights=[1, 1, 1, 1, 100, 1])
    assert math.degrees(plain[4]) == pytest.approx(60.0)
    assert math.degrees(weighted[4]) == pytest.approx(105.0)


def test_unreachable_target_says_how_far() -> None:
    with pytest.raises(ik.Unreachable, match="out of reach.*0.9000 m"):
        ik.solve_nearest(
            DEFAULT,
            Pose.from_xyz_rpy(1.2, 0.0, 0.3, 0.0, 0.0, 0.0),
            DEFAULT.settings.start_pose_rad,
        )
    assert ik.solve_all(DEFAULT, Pose.from_xyz_rpy(1.2, 0.0, 0.3, 0.0, 0.0, 0.0)) == []


def test_reachable_but_outside_the_ranges_names_the_joints() -> None:
    narrow = ArmModel(
        ArmSettings(
            joint_min_deg=(-10, -227.5, -52.5, -270, -105, -270),
            joint_max_deg=(10, 47.5, 232.5, 270, 120, 270),
        )
    )
    q_side = np.radians([90.0, -60.0, 135.0, 0.0, 60.0, 0.0])  # J1 = 90°: outside ±10°
    with pytest.raises(ik.OutOfRange, match=r"J1 = 90\.00° outside \[-10°, 10°\]"):
        ik.solve_nearest(narrow, DEFAULT.fk(q_side), narrow.settings.start_pose_rad)


def test_requested_configuration_out_of_range_says_what_is_available() -> None:
    start = DEFAULT.settings.start_pose_rad
    with pytest.raises(ik.OutOfRange, match="shoulder=lefty.*in range: righty"):
        ik.solve_nearest(DEFAULT, DEFAULT.fk(start), start, config={"shoulder": "lefty"})
    with pytest.raises(ValueError, match="elbow"):
        ik.solve_nearest(DEFAULT, DEFAULT.fk(start), start, config={"elbow": "sideways"})


def test_ready_is_reported_near_singular() -> None:
    ready = Pose.from_xyz_rpy(0.0, 0.0, 0.985, 0.0, 0.0, 0.0)
    with pytest.raises(ik.NearSingular, match="wrist singular"):
        ik.solve_nearest(DEFAULT, ready, DEFAULT.settings.start_pose_rad)


def test_wrist_singularity_keeps_j4_and_the_sum_j4_j6() -> None:
    q = np.radians([20.0, -60.0, 135.0, 40.0, 0.0, 10.0])  # J5 = 0: only J4 + J6 matters
    target = DEFAULT.fk(q)
    with pytest.raises(ik.NearSingular, match="J5 = "):
        ik.solve_nearest(DEFAULT, target, q)
    current = q.copy()
    current[3] = math.radians(25.0)
    solved = ik.solve_nearest(DEFAULT, target, current, check_singular=False)
    assert math.degrees(solved[3]) == pytest.approx(25.0)
    assert math.degrees(solved[3] + solved[5]) == pytest.approx(50.0)
    assert_reaches(DEFAULT, solved, target)


def test_elbow_stretched_is_near_singular_by_condition_number() -> None:
    q = np.radians([0.0, -60.0, 90.5, 0.0, 45.0, 0.0])  # forearm 0.5° from straight
    with pytest.raises(ik.NearSingular, match="condition number.*elbow is nearly stretched"):
        ik.solve_nearest(DEFAULT, DEFAULT.fk(q), q)


def test_wrist_centre_on_the_j1_axis_is_near_singular() -> None:
    # tool z along −y, so the wrist centre is at (0, 0, 0.5): on the J1 axis
    target = Pose.from_xyz_rpy(0.0, -0.085, 0.5, math.pi / 2, 0.0, 0.0)
    with pytest.raises(ik.NearSingular, match="J1 axis"):
        ik.solve_nearest(DEFAULT, target, DEFAULT.settings.start_pose_rad)
    solved = ik.solve_nearest(
        DEFAULT, target, DEFAULT.settings.start_pose_rad, check_singular=False
    )
    assert_reaches(DEFAULT, solved, target)


def test_bad_current_joints_are_a_value_error() -> None:
    with pytest.raises(ValueError, match="current joints"):
        ik.solve_nearest(
            DEFAULT, DEFAULT.fk(DEFAULT.settings.start_pose_rad), [0.0, math.nan, 0, 0, 0, 0]
        )


def test_lead_acceptance_target_tool_down_in_front() -> None:
    # `10000 1 0.5 0.1 0.4 3.1416 0 0 2` (issue 3, "Done when")
    target = Pose.from_xyz_rpy(0.5, 0.1, 0.4, 3.1416, 0.0, 0.0)
    q = ik.solve_nearest(DEFAULT, target, DEFAULT.settings.start_pose_rad)
    assert_reaches(DEFAULT, q, target)


@settings(max_examples=150, deadline=None)
@given(joints_in_range(DEFAULT), st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6))
def test_dls_converges_from_nearby_joints(q: np.ndarray, noise: list[float]) -> None:
    # DLS stops within 1e-9 of the pose, so its joints may overshoot a bound by as much.
    q = np.clip(q, DEFAULT.q_min_rad + 1e-6, DEFAULT.q_max_rad - 1e-6)
    if DEFAULT.condition_number(q) > 100.0:
        return  # DLS near a singularity is slow by nature; not this test's subject
    target = DEFAULT.fk(q)
    solved = ik.solve_dls(DEFAULT, target, q + np.array(noise))
    assert_reaches(DEFAULT, solved, target)


def test_dls_from_the_start_pose_and_its_failure() -> None:
    start = DEFAULT.settings.start_pose_rad
    target = DEFAULT.fk(np.radians([20.0, -50.0, 120.0, 30.0, 45.0, -10.0]))
    assert_reaches(DEFAULT, ik.solve_dls(DEFAULT, target, start), target)
    with pytest.raises(ik.Unreachable, match="did not converge"):
        ik.solve_dls(DEFAULT, Pose.from_xyz_rpy(1.5, 0.0, 0.0, 0.0, 0.0, 0.0), start, max_iter=30)


@pytest.mark.parametrize("model", [DEFAULT, CUSTOM], ids=["vplus", "custom-convention-and-tool"])
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_the_fk_check_measures_the_errors_pinocchio_measures(
    model: ArmModel, data: st.DataObject
) -> None:
    # solve_nearest verifies its answer with the chain written out in floats, not
    # Pinocchio's FK (a quarter of the cost): it must see the same errors, on the answer
    # (zero) and on joints off it (so that a wrong branch would fail the check).
    geo = ik._geometry(model)
    assert geo.hand_fk
    target = model.fk(data.draw(joints_in_range(model)))
    q = data.draw(joints_in_range(model))
    m = ik._times_wrist_frame(target.rotation.ravel().tolist(), geo.to_wrist_flat)
    q_model = model.to_model(q).tolist()
    hand = ik._fk_errors(geo, q_model, m, target.position_m.tolist())
    reference = ik._model_pose_errors(model, q_model, target)
    assert hand == pytest.approx(reference, abs=1e-9)
    same = model.fk(q)
    m_same = ik._times_wrist_frame(same.rotation.ravel().tolist(), geo.to_wrist_flat)
    assert max(ik._fk_errors(geo, q_model, m_same, same.position_m.tolist())) < 1e-12


@pytest.mark.parametrize("model", MODELS, ids=MODEL_IDS)
@settings(max_examples=500, deadline=None)
@given(
    joint=st.integers(0, 5),
    q_model=st.floats(-4 * math.pi, 4 * math.pi),
    current=st.floats(-5.0, 5.0),
    weight=st.sampled_from([0.0, 0.5, 1.0, 10.0]),
)
def test_each_joints_quick_fit_is_the_plain_one(
    model: ArmModel, joint: int, q_model: float, current: float, weight: float
) -> None:
    # The solve fits each joint with a function specialised on its range; on and near the
    # bounds too (the angles drawn include them, shifted by rounding-sized steps).
    geo = ik._geometry(model)
    assert geo.fitters[joint](q_model, current, weight) == ik._fit_nearest(
        geo.joints[joint], q_model, current, weight
    )
    sign, offset, lo, hi, _ = geo.joints[joint]
    for bound in (lo, hi):
        for nudge in (-2e-10, -5e-11, 0.0, 5e-11, 2e-10):
            at_bound = sign * (bound + nudge) + offset
            assert geo.fitters[joint](at_bound, current, weight) == ik._fit_nearest(
                geo.joints[joint], at_bound, current, weight
            )


@pytest.mark.parametrize("model", MODELS, ids=MODEL_IDS)
@settings(max_examples=200, deadline=None)
@given(
    data=st.data(),
    joint=st.sampled_from([1, 2]),
    nudge=st.sampled_from([-2e-9, -1e-9, -2e-10, -5e-11, 0.0, 5e-11, 2e-10, 1e-9, 2e-9]),
)
def test_nearest_follows_the_plain_rule_on_and_beyond_the_bounds_of_j2_and_j3(
    model: ArmModel, data: st.DataObject, joint: int, nudge: float
) -> None:
    # solve_nearest fits J2 and J3 (ranges off-centre: the value may lie a turn from the
    # wrapped angle) in its own lines, apart from the fit solve_all uses: just outside a
    # bound the angle is taken onto it (rounding) or has no value (beyond rounding's reach).
    q = data.draw(joints_in_range(model))
    q[joint] = data.draw(st.sampled_from([model.q_min_rad[joint], model.q_max_rad[joint]])) + nudge
    target = model.fk(q)
    current = data.draw(joints_in_range(model))
    candidates = [s.q_rad for s in ik.solve_all(model, target, verify=False, reference_rad=current)]
    if not candidates:
        with pytest.raises(ik.OutOfRange):
            ik.solve_nearest(model, target, current, check_singular=False)
        return
    chosen = ik.solve_nearest(model, target, current, check_singular=False)
    least = min(float(np.sum((c - current) ** 2)) for c in candidates)
    assert float(np.sum((chosen - current) ** 2)) == pytest.approx(least, abs=1e-9)
    assert min(float(np.max(np.abs(chosen - c))) for c in candidates) < 1e-9
