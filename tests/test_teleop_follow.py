"""The pure follow step (target tool pose → joint setpoint and verdict), on the real model."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rx90tui.arm.model import ArmModel, Pose
from rx90tui.arm.robot import JointState
from rx90tui.arm.rotations import rot_z
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import JointLimits, OnlineGenerator
from rx90tui.teleop import safety
from rx90tui.teleop.follow import FollowRules, Step, follow_step, singular_reason
from rx90tui.teleop.settings import TeleopSettings

# A well-conditioned pose with room in every direction (as in test_teleop_pipeline.py).
ARM = ArmSettings(start_pose_deg=(0.0, 0.0, 0.0, 0.0, 90.0, 0.0))
MODEL = ArmModel(ARM)
RULES = FollowRules.from_settings(TeleopSettings(), MODEL, JointLimits.from_settings(ARM))
Q0 = ARM.start_pose_rad
TOOL = MODEL.fk(Q0)
AT_REST = JointState.at_rest(0.0, Q0)


def _moved(d_m, rotation: np.ndarray | None = None) -> Pose:
    return Pose(
        TOOL.position_m + np.asarray(d_m, dtype=float),
        TOOL.rotation @ (np.eye(3) if rotation is None else rotation),
    )


def test_a_small_step_streams_the_ik_solution_and_keeps_its_condition_number() -> None:
    target = _moved([0.01, 0.0, -0.01])
    verdict = follow_step(RULES, target, Q0, AT_REST)
    assert verdict.step is Step.STREAM and not verdict.faces
    assert verdict.singularity is not None and verdict.singularity.status == "ok"
    np.testing.assert_allclose(MODEL.fk(verdict.q_send).position_m, target.position_m, atol=1e-9)
    assert verdict.cond_next == pytest.approx(MODEL.condition_number(verdict.q_send))
    # pure: the same inputs give the same verdict, and are left as they were
    again = follow_step(RULES, target, Q0, AT_REST)
    np.testing.assert_array_equal(again.q_send, verdict.q_send)
    np.testing.assert_array_equal(Q0, ARM.start_pose_rad)


def test_the_previous_target_again_is_skipped() -> None:
    assert follow_step(RULES, TOOL, Q0, AT_REST).step is Step.SKIP


def test_a_target_out_of_reach_is_unreachable_with_the_ik_reason() -> None:
    verdict = follow_step(RULES, _moved([0.0, 0.0, 0.5]), Q0, AT_REST)
    assert verdict.step is Step.UNREACHABLE and verdict.reason and not verdict.out_of_range


def test_a_target_past_the_workspace_is_clamped_onto_its_face() -> None:
    top = RULES.workspace.upper_m[2] - RULES.guard_m
    lifted = Pose(np.array([TOOL.position_m[0], 0.0, 1.5]), TOOL.rotation)
    verdict = follow_step(RULES, lifted, Q0, AT_REST)
    assert verdict.faces == ("z max",)
    assert verdict.target.position_m[2] == pytest.approx(top)


def test_a_configuration_change_is_a_joint_jump() -> None:
    # the tool turned 90° about its own axis: J6 alone would turn 90° (limit 30°)
    verdict = follow_step(RULES, _moved([0.0, 0.0, 0.0], rot_z(math.radians(90.0))), Q0, AT_REST)
    assert verdict.step is Step.JOINT_JUMP and "J6" in verdict.reason


def test_a_step_into_the_wrist_singularity_halts() -> None:
    q_near = Q0.copy()
    q_near[4] = math.radians(2.0)
    q_singular = q_near.copy()
    q_singular[4] = math.radians(0.5)
    assert singular_reason(MODEL, q_singular, wrist_only=True) is not None
    verdict = follow_step(RULES, MODEL.fk(q_singular), q_near, JointState.at_rest(0.0, q_near))
    assert verdict.step is Step.HALTED and "singularity" in verdict.reason
    assert verdict.q_send is None


def test_engagement_refuses_a_first_target_farther_than_a_jump_from_the_tool() -> None:
    far = _moved([0.10, 0.0, 0.0])
    verdict = follow_step(RULES, far, Q0, AT_REST, engaged_from=TOOL)
    assert verdict.step is Step.TOO_FAR and "mm in one sample" in verdict.reason
    near = _moved([0.01, 0.0, 0.0])
    assert follow_step(RULES, near, Q0, AT_REST, engaged_from=TOOL).step is Step.STREAM


def test_a_step_whose_way_there_leaves_the_workspace_is_not_streamed() -> None:
    # The property test's counterexample, 200 ms in: the flange (x 0.5315 m) rushes at the
    # x-min face (0.48 m) of a small box, J3 still accelerating that way; the new target,
    # 23 mm higher and back at the box's centre in x, is inside — the way there is not.
    settings = TeleopSettings(
        workspace_min_m=(0.48, -0.06, 0.38), workspace_max_m=(0.59, 0.06, 0.51), floor_z_m=0.40
    )
    limits = JointLimits.from_settings(ARM)
    rules = FollowRules.from_settings(settings, MODEL, limits)
    q = Q0 + np.array([0.0, 0.0062, -0.0139, 0.0, 0.0169, 0.0])
    moving = JointState(0.0, q, np.array([0, 0.0746, -0.2759, 0, 0.2285, 0]),
                        np.array([0, -0.25, -2.97, 0, 0, 0]))  # fmt: skip
    generator = OnlineGenerator(limits, ARM.control_period_s)
    generator.reset(moving.q, moving.v, moving.a)
    target = _moved([0.0, 0.0, 0.0234])
    assert follow_step(rules, target, Q0, moving).step is Step.STREAM  # no path check asked
    verdict = follow_step(rules, target, Q0, moving, plan=generator.preview)
    assert verdict.step is Step.OUTSIDE and verdict.q_send is None
    assert "x min" in verdict.faces and "x min" in verdict.reason
    # From rest, the same step is streamed: the way from rest stays inside.
    generator.reset(Q0, np.zeros(6), np.zeros(6))
    assert follow_step(rules, target, Q0, AT_REST, plan=generator.preview).step is Step.STREAM


# --- the singularity rule from an anchor: a bound instead of a decomposition, the same verdict
# Poses where the rule has work to do (as well as Q0): the elbow nearly straight (the arm
# stretched up), the wrist 3° from its singularity, and a folded arm.
POSES_DEG = [
    (0.0, 0.0, 0.0, 0.0, 90.0, 0.0),
    (0.0, -90.0, 97.0, 0.0, 45.0, 0.0),
    (20.0, -40.0, 110.0, 30.0, 3.0, -20.0),
    (-60.0, -120.0, 160.0, -90.0, -60.0, 45.0),
]
small_step = st.tuples(*[st.floats(-0.03, 0.03)] * 6)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(POSES_DEG), small_step, small_step, st.sampled_from([0.0, 1.0, 10.0]))
def test_an_anchor_never_changes_what_the_follow_step_decides(
    pose_deg: tuple[float, ...],
    step: tuple[float, ...],
    offset: tuple[float, ...],
    anchor_distance: float,
) -> None:
    q_previous = np.radians(pose_deg)
    target = MODEL.fk(q_previous + np.array(step))
    commanded = JointState.at_rest(0.0, q_previous)
    anchor = MODEL.conditioning(q_previous + anchor_distance * np.array(offset))
    plain = follow_step(RULES, target, q_previous, commanded)
    anchored = follow_step(RULES, target, q_previous, commanded, anchor=anchor)
    assert anchored.step is plain.step
    if plain.q_send is None:
        assert anchored.q_send is None
    else:
        assert anchored.q_send is not None
        np.testing.assert_array_equal(anchored.q_send, plain.q_send)
    if plain.singularity is not None:
        assert anchored.singularity is not None
        assert anchored.singularity.status == plain.singularity.status
        assert anchored.singularity.scale == plain.singularity.scale
        if anchored.singularity.bounded:  # the bound is above the exact value, within the rule
            assert plain.singularity.cond_target <= anchored.singularity.cond_target
            assert anchored.singularity.cond_target <= ARM.singular_slow_cond
            assert anchored.conditioning is anchor  # kept for the next step
        else:
            assert anchored.singularity.cond_target == plain.singularity.cond_target


def test_a_stream_of_small_steps_decomposes_the_jacobian_only_now_and_then() -> None:
    q = Q0.copy()
    anchor = None
    decompositions = 0
    for k in range(50):  # 1 mm a sample along y, from the well-conditioned pose
        target = _moved([0.0, 0.001 * (k + 1), 0.0])
        verdict = follow_step(RULES, target, q, JointState.at_rest(0.0, q), anchor=anchor)
        assert verdict.step is Step.STREAM and verdict.q_send is not None
        assert verdict.singularity is not None and verdict.singularity.status == "ok"
        decompositions += verdict.conditioning is not anchor
        anchor, q = verdict.conditioning, verdict.q_send
    assert 1 <= decompositions <= 5


def _elbow(d_deg: float) -> np.ndarray:
    """A pose whose elbow is ``d_deg`` from straight (0: singular), wrist at 45°."""
    return np.radians([0.0, -60.0, 90.0 + d_deg, 0.0, 45.0, 0.0])


@settings(max_examples=150, deadline=None)
@given(
    st.floats(5.0, 35.0),
    st.floats(5.0, 35.0),
    st.floats(5.0, 35.0),
    st.floats(-0.3, 0.3),
)
@example(8.0, 30.0, 12.0, -0.1)  # the review's counterexample (below)
@example(16.0, 30.0, 20.0, -0.1)  # the same, slowed rather than halted
def test_two_steps_decide_the_same_with_the_anchor_as_without(
    d_commanded: float, d_first: float, d_second: float, nudge: float
) -> None:
    # The singularity rule compares the target with "now": the pose the arm heads for, the
    # previous step's target. A step the bound cleared hands on no value for it; the next step
    # must still use that target's, not the arm's setpoint's (the review's counterexample
    # below: the arm at rest near the elbow singularity, the first target well clear of it,
    # the second nearer again).
    commanded = JointState.at_rest(0.0, _elbow(d_commanded))
    q_previous = _elbow(d_first + nudge)
    first, second = MODEL.fk(_elbow(d_first)), MODEL.fk(_elbow(d_second))
    plain = follow_step(RULES, first, q_previous, commanded)
    anchored = follow_step(
        RULES, first, q_previous, commanded, anchor=MODEL.conditioning(q_previous)
    )
    assert anchored.step is plain.step
    if plain.step is not Step.STREAM:
        return
    assert plain.q_send is not None and anchored.q_send is not None
    np.testing.assert_array_equal(anchored.q_send, plain.q_send)
    plain_2 = follow_step(RULES, second, plain.q_send, commanded, plain.cond_next)
    anchored_2 = follow_step(
        RULES,
        second,
        anchored.q_send,
        commanded,
        anchored.cond_next,
        anchor=anchored.conditioning,
    )
    assert anchored_2.step is plain_2.step, (plain_2.reason, anchored_2.reason)
    if plain_2.q_send is None:
        assert anchored_2.q_send is None
    else:
        assert anchored_2.q_send is not None
        np.testing.assert_array_equal(anchored_2.q_send, plain_2.q_send)


def test_after_a_bounded_step_the_rule_compares_with_the_target_not_the_arm() -> None:
    # The arm at rest 8° from the straight elbow (condition ~51); a first target 30° from it
    # (~13), cleared by the bound; then one 12° from it (~34, past the halt at 30). Measured
    # from the first target the second approaches the singularity: halted. (Measured from
    # the arm, it would be leaving it, and taken whole.)
    commanded = JointState.at_rest(0.0, _elbow(8.0))
    q_previous = _elbow(29.9)
    first = follow_step(
        RULES, MODEL.fk(_elbow(30.0)), q_previous, commanded, anchor=MODEL.conditioning(q_previous)
    )
    assert first.step is Step.STREAM and first.singularity is not None
    assert first.singularity.bounded and first.cond_next is None
    assert first.q_send is not None
    second = follow_step(
        RULES,
        MODEL.fk(_elbow(12.0)),
        first.q_send,
        commanded,
        first.cond_next,
        anchor=first.conditioning,
    )
    assert second.step is Step.HALTED and "singularity" in second.reason


def test_rules_whose_leaving_thresholds_are_below_the_approaching_ones_are_refused() -> None:
    # the step's shortcut (a target within the slowdown threshold is taken whole) needs them
    with pytest.raises(ValueError, match="leaving multiplier"):
        replace(RULES, leaving_multiplier=0.5)


def test_with_a_tool_the_clamp_keeps_room_for_the_flanges_stopping_distance() -> None:
    # The tool point at the wrist centre (a tool 85 mm back along the flange's axis) and the
    # wrist (J5) turning fast: the tool point stays, the flange swings up 0.14 m if it brakes
    # now. The box's top 2 cm above the flange: the target is clamped down by the flange's
    # stopping displacement (its own Jacobian); by the tool's it would not be clamped at all.
    arm = ArmSettings(start_pose_deg=(0.0, 0.0, 0.0, 0.0, 90.0, 0.0), tool_xyz_m=(0.0, 0.0, -0.085))
    tooled = ArmModel(arm)
    limits = JointLimits.from_settings(arm)
    q = arm.start_pose_rad
    flange = tooled.flange_position(q)
    settings = TeleopSettings(workspace_max_m=(0.95, 0.95, float(flange[2]) + 0.02))
    rules = FollowRules.from_settings(settings, tooled, limits)
    v = np.zeros(6)
    v[4] = -0.8 * limits.vmax[4]
    commanded = JointState(0.0, q, v, np.zeros(6))
    target = tooled.fk(q)
    verdict = follow_step(rules, target, q + 0.001, commanded)
    offset, rotation = tooled.tool_in_flange.translation, tooled.tool_in_flange.rotation
    braking = safety.braking_displacement(v, np.zeros(6), limits.amax, limits.jmax)
    flange_jacobian, _ = tooled.flange_jacobian_and_position(q)
    stop = flange_jacobian @ braking
    assert stop[2] > 0.1  # the flange would rise
    expected, faces, _ = safety.clamp_tool_target(
        target, offset, rotation, rules.workspace, rules.guard_m, stop
    )
    assert faces == ["z max"] and verdict.faces == ("z max",)
    np.testing.assert_array_equal(verdict.target.position_m, expected.position_m)
    assert verdict.target.position_m[2] < target.position_m[2] - 0.1
    by_tool = tooled.jacobian(q)[:3] @ braking
    assert abs(by_tool[2]) < 1e-9  # what the tool's Jacobian said: no motion at all
    _, tool_faces, _ = safety.clamp_tool_target(
        target, offset, rotation, rules.workspace, rules.guard_m, by_tool
    )
    assert tool_faces == []
