"""The arm's collision geometry and the cell's scene: distances, the scene's configuration, and
move orders checked along their whole path (issue 20)."""

from __future__ import annotations

import asyncio
import contextlib
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rx90tui.arm.collision import CollisionModel, ready_pose_rad
from rx90tui.arm.model import ArmModel
from rx90tui.arm.motion import Mode, MotionController
from rx90tui.arm.robot import JointState
from rx90tui.arm.settings import ArmSettings
from rx90tui.arm.trajectory import JointLimits, MoveRejected
from rx90tui.clock import SimulatedClock
from rx90tui.config import load_config, parse_config
from rx90tui.errors import ConfigError
from rx90tui.robots.sim import SimulatedArm
from rx90tui.scene.settings import SceneSettings

ROOT = Path(__file__).resolve().parents[1]
SETTINGS = ArmSettings()
MODEL = ArmModel(SETTINGS)
LIMITS = JointLimits.from_settings(SETTINGS)
STOP_M = 0.02


def _deg(*values: float) -> np.ndarray:
    return np.radians(values)


def _scene(**table) -> SceneSettings:
    return SceneSettings.from_mapping(table)


#: A fixture in front of the arm, its top 0.15 m above the shoulder, under the start pose's
#: flange (0.72, 0, 0.45).
FIXTURE = {"name": "fixture", "size_m": [0.4, 0.6, 0.1], "center_m": [0.75, 0.0, 0.10]}


# --- the arm's own shapes --------------------------------------------------------------------


@pytest.mark.parametrize(
    "q",
    [np.zeros(6), ready_pose_rad(SETTINGS), SETTINGS.start_pose_rad],
    ids=["zero", "READY", "start pose"],
)
def test_the_arm_is_collision_free_at_zero_ready_and_its_start_pose(q) -> None:
    collision = CollisionModel(MODEL, parse_config({}).scene)
    nearest = collision.proximity(q)
    assert nearest.distance_m > 0.1  # beyond the slowdown distance: the arm is free to go
    assert collision.contacts(q) == []


def test_every_link_and_the_default_table_are_checked_except_the_listed_pairs() -> None:
    collision = CollisionModel(MODEL, parse_config({}).scene)
    pairs = {frozenset((a.name, b.name)) for a, b in collision.pairs}
    assert frozenset(("forearm", "base")) in pairs  # folding the forearm into the base
    assert frozenset(("flange", "table")) in pairs
    assert frozenset(("wrist", "shoulder")) in pairs
    assert frozenset(("forearm", "elbow")) not in pairs  # neighbours touch by construction
    assert frozenset(("base", "table")) not in pairs  # the arm stands on it; nothing moves


def test_a_tool_is_a_capsule_checked_against_the_forearm_and_the_scene() -> None:
    arm = ArmSettings(tool_xyz_m=(0.0, 0.0, 0.15))
    collision = CollisionModel(ArmModel(arm), _scene(box=[FIXTURE]))
    pairs = {frozenset((a.name, b.name)) for a, b in collision.pairs}
    assert frozenset(("tool", "forearm")) in pairs
    assert frozenset(("tool", "fixture")) in pairs
    assert frozenset(("tool", "wrist")) not in pairs  # mounted there


def test_the_nearest_pair_is_named_with_its_points() -> None:
    block = {"name": "block", "size_m": [0.1, 0.1, 0.1], "center_m": [0.72, 0.0, 0.25]}
    collision = CollisionModel(MODEL, _scene(box=[block]))
    nearest = collision.proximity(SETTINGS.start_pose_rad)
    assert "block" in (nearest.body_a, nearest.body_b)
    gap = np.linalg.norm(np.subtract(nearest.point_a_m, nearest.point_b_m))
    assert gap == pytest.approx(nearest.distance_m, abs=1e-6)
    assert "block" in nearest.describe() and "mm" in nearest.describe()


# --- property: a positive distance is never an overlap ----------------------------------------

joints = st.tuples(*[st.floats(0.0, 1.0) for _ in range(6)]).map(
    lambda u: LIMITS.q_min + np.array(u) * (LIMITS.q_max - LIMITS.q_min)
)
box = st.fixed_dictionaries(
    {
        "size_m": st.lists(st.floats(0.02, 0.5), min_size=3, max_size=3),
        "center_m": st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.4, 1.0)),
        "rpy_deg": st.lists(st.floats(-180, 180), min_size=3, max_size=3),
    }
)
cylinder = st.fixed_dictionaries(
    {
        "radius_m": st.floats(0.01, 0.3),
        "length_m": st.floats(0.02, 0.8),
        "center_m": st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-0.4, 1.0)),
        "rpy_deg": st.lists(st.floats(-180, 180), min_size=3, max_size=3),
    }
)


def _named(entries: list[dict], prefix: str) -> list[dict]:
    return [
        {**e, "name": f"{prefix}{i}", "center_m": list(e["center_m"])}
        for i, e in enumerate(entries)
    ]


@settings(max_examples=150, deadline=None)
@given(q=joints, boxes=st.lists(box, max_size=3), cylinders=st.lists(cylinder, max_size=2))
def test_property_a_positive_distance_is_never_an_overlap(q, boxes, cylinders) -> None:
    scene = _scene(box=_named(boxes, "b"), cylinder=_named(cylinders, "c"))
    collision = CollisionModel(MODEL, scene)
    in_contact = {frozenset((a.index, b.index)) for a, b in collision.contacts(q)}
    for a, b, distance in collision.distances(q):
        pair = frozenset((a.index, b.index))
        if distance > 1e-6:
            assert pair not in in_contact, f"{a.name}–{b.name} at {distance} m yet in contact"
        # The converse does not hold, and errs on the safe side: hypothesis found a shape wholly
        # inside a coaxial cylinder that Coal's collide() misses while its distance reports the
        # overlap (-0.3 m). Decisions here use the distance.
    nearest = collision.proximity(q)
    if nearest.distance_m > 1e-6:
        assert not in_contact


# --- the scene in the configuration -----------------------------------------------------------


def test_the_default_scene_is_the_table_at_the_configured_floor() -> None:
    scene = parse_config({"teleop": {"floor_z_m": -0.30}}).scene
    (table,) = scene.shapes
    assert table.name == "table" and table.kind == "box"
    assert table.center_m[2] + table.size_m[2] / 2 == pytest.approx(-0.30)
    assert (scene.proximity_slowdown_m, scene.proximity_stop_m) == (0.10, 0.02)


def test_an_empty_scene_list_means_no_obstacle() -> None:
    assert parse_config({"scene": {"box": []}}).scene.shapes == ()


def test_the_example_scene_file_is_valid_and_has_each_kind() -> None:
    scene = load_config(ROOT / "config" / "scene-example.toml").scene
    kinds = {s.kind for s in scene.shapes}
    assert kinds == {"box", "cylinder", "plane"}
    assert any(s.attached == "tool" for s in scene.shapes)


@pytest.mark.parametrize(
    ("scene", "key", "needle"),
    [
        ({"sphere": []}, "scene.sphere", "unknown key"),
        (
            {"box": [{"name": "t", "size_m": [1, 1, 1], "colour": "red"}]},
            "scene.box[0].colour",
            "unknown",
        ),
        (
            {"box": [{"name": "t", "size_m": [1, 0, 1], "center_m": [2, 2, 2]}]},
            "scene.box[0].size_m[1]",
            "positive",
        ),
        (
            {"cylinder": [{"name": "c", "radius_m": -0.1, "length_m": 1}]},
            "scene.cylinder[0].radius_m",
            "positive",
        ),
        ({"cylinder": [{"name": "c", "radius_m": 0.1}]}, "scene.cylinder[0].length_m", "required"),
        ({"box": [{"size_m": [1, 1, 1]}]}, "scene.box[0].name", "non-empty"),
        (
            {"box": [{"name": "t", "size_m": [1, 1, 1], "center_m": [1, 2]}]},
            "scene.box[0].center_m",
            "3 numbers",
        ),
        (
            {"box": [{"name": "t", "size_m": [0.1, 0.1, 0.1], "attached": "wrist"}]},
            "scene.box[0].attached",
            "tool",
        ),
        ({"plane": [{"name": "p", "attached": "tool"}]}, "scene.plane[0].attached", "cannot"),
        (
            {
                "box": [{"name": "a", "size_m": [0.1] * 3, "center_m": [2, 0, 0]}],
                "cylinder": [
                    {"name": "a", "radius_m": 0.1, "length_m": 0.1, "center_m": [0, 2, 0]}
                ],
            },
            "scene.cylinder[0].name",
            "already",
        ),
        ({"proximity_slowdown_m": 0.01}, "scene.proximity_slowdown_m", "exceed"),
        ({"proximity_stop_m": 0}, "scene.proximity_stop_m", "within"),
        # a post through the upper arm at READY (straight up)
        (
            {
                "cylinder": [
                    {
                        "name": "post",
                        "radius_m": 0.05,
                        "length_m": 2.0,
                        "center_m": [0, 0, 0.4],
                        "rpy_deg": [90, 0, 0],
                    }
                ]
            },
            "scene.cylinder[0]",
            "overlaps the arm's upper arm at READY",
        ),
        # a plane above the shoulder: READY reaches through it
        (
            {"plane": [{"name": "ceiling", "center_m": [0, 0, 0.8], "rpy_deg": [180, 0, 0]}]},
            "scene.plane[0]",
            "READY",
        ),
        # a box carried by the tool, through the forearm at READY
        (
            {
                "box": [
                    {
                        "name": "gripper",
                        "size_m": [0.05, 0.05, 0.6],
                        "center_m": [0, 0, -0.3],
                        "attached": "tool",
                    }
                ]
            },
            "scene.box[0]",
            "READY",
        ),
    ],
)
def test_a_bad_scene_is_refused_naming_the_key(scene, key, needle, tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as caught:
        parse_config({"scene": scene}, "cell.toml")
    assert caught.value.key == key
    assert needle in caught.value.problem
    assert str(caught.value).startswith("cell.toml: ")


# --- move orders along their whole path -------------------------------------------------------


class Closest:
    """Every commanded setpoint's nearest pair (the controller measures it each cycle)."""

    def __init__(self, controller: MotionController) -> None:
        self.controller = controller
        self.smallest_m = math.inf
        self.cycles = 0

    def __call__(self, commanded: JointState, measured: JointState) -> None:
        proximity = self.controller.proximity
        assert proximity is not None
        self.smallest_m = min(self.smallest_m, proximity.distance_m)
        self.cycles += 1


@contextlib.asynccontextmanager
async def running(scene: SceneSettings, start_deg: tuple[float, ...] | None = None):
    arm_settings = SETTINGS if start_deg is None else ArmSettings(start_pose_deg=start_deg)
    clock = SimulatedClock()
    arm = SimulatedArm(arm_settings, clock)
    await arm.connect()
    collision = CollisionModel(MODEL, scene)
    controller = MotionController(arm_settings, MODEL, arm, clock, collision=collision)
    closest = Closest(controller)
    controller.subscribe(closest)
    task = asyncio.create_task(controller.run())
    try:
        yield clock, controller, closest
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


#: The start pose with the arm lowered in front: the flange goes through the fixture.
THROUGH = _deg(0, -20, 120, 0, 80, 0)
#: The same, turned a quarter turn to the side of the fixture.
BESIDE = _deg(90, -20, 120, 0, 80, 0)


async def test_a_move_order_through_the_fixture_is_refused_naming_the_bodies_and_where() -> None:
    scene = _scene(box=[FIXTURE])
    async with running(scene) as (clock, controller, closest):
        with pytest.raises(MoveRejected) as caught:
            controller.start_move(q_target=THROUGH, duration_s=1.0, cartesian=False)
        reason = caught.value.reason
        assert "fixture" in reason and "↔" in reason
        assert "% of the way" in reason and "closer than 20 mm" in reason
        assert controller.mode == Mode.HOLD  # nothing started
        await clock.advance(0.1)
        np.testing.assert_allclose(controller.commanded.q, SETTINGS.start_pose_rad)


async def test_a_straight_line_through_the_fixture_is_refused_too() -> None:
    scene = _scene(box=[FIXTURE])
    async with running(scene) as (clock, controller, closest):
        with pytest.raises(MoveRejected) as caught:
            controller.start_move(pose_target=MODEL.fk(THROUGH), duration_s=1.0, cartesian=True)
        assert "fixture" in caught.value.reason


async def test_a_move_order_beside_the_fixture_is_accepted_and_keeps_its_distance() -> None:
    scene = _scene(box=[FIXTURE])
    async with running(scene) as (clock, controller, closest):
        outcome = controller.start_move(q_target=BESIDE, duration_s=1.0, cartesian=False)
        assert await clock.run_until(
            lambda: controller.mode == Mode.HOLD, outcome.duration_s + 0.1, 0.01
        )
        np.testing.assert_allclose(controller.commanded.q, BESIDE, atol=1e-9)
        assert closest.cycles > 100
        assert closest.smallest_m >= STOP_M


async def test_folding_the_forearm_into_the_base_is_refused() -> None:
    async with running(SceneSettings()) as (clock, controller, closest):
        folded = _deg(0, 20, 210, 0, 0, 0)  # upper arm tilted back, forearm folded down
        with pytest.raises(MoveRejected) as caught:
            controller.start_move(q_target=folded, duration_s=2.0, cartesian=False)
        assert "base" in caught.value.reason


@settings(max_examples=20, deadline=None)
@given(
    boxes=st.lists(box, min_size=1, max_size=3),
    targets=st.lists(
        st.tuples(joints, st.floats(0.05, 2.0), st.floats(0.0, 1.0)), min_size=1, max_size=3
    ),
)
def test_property_no_executed_move_order_comes_closer_than_the_stop_distance(
    boxes, targets
) -> None:
    scene = _scene(box=_named(boxes, "b"))
    start = CollisionModel(MODEL, scene).proximity(SETTINGS.start_pose_rad)
    assume(start.distance_m > STOP_M + 0.001)

    async def scenario() -> None:
        async with running(scene) as (clock, controller, closest):
            for q, tps, wait_fraction in targets:
                try:
                    outcome = controller.start_move(q_target=q, duration_s=tps, cartesian=False)
                except MoveRejected:
                    continue
                await clock.advance(outcome.duration_s * wait_fraction)  # preempted midway
            # the last move runs to its end (a stop is no move order: it brakes where it is)
            assert await clock.run_until(lambda: controller.mode == Mode.HOLD, 10.0, 0.05)
            assert closest.smallest_m >= STOP_M, closest.smallest_m

    asyncio.run(scenario())


@settings(max_examples=200, deadline=None)
@given(q0=joints, q1=joints, boxes=st.lists(box, max_size=2))
def test_property_no_pair_closes_by_more_than_twice_the_sweep_bound(q0, q1, boxes) -> None:
    """The bound under every path check: between two configurations no point of a body moves
    more than Σ R_j·|Δq_j|, so no pair's distance changes by more than twice that."""
    collision = CollisionModel(MODEL, _scene(box=_named(boxes, "b")))
    bound = 2.0 * collision.sweep_bound_m(q1 - q0)
    before = {(a.index, b.index): d for a, b, d in collision.distances(q0)}
    for a, b, d in collision.distances(q1):
        # Coal's GJK is accurate to about 1e-6 m (the same configuration twice differs that
        # much); a penetration depth comes from EPA, warm-started from the query before, and
        # the same overlapping configuration twice differed by 2.3e-5 m.
        was = before[(a.index, b.index)]
        tolerance = 1e-5 if min(d, was) >= 0.0 else 1e-4
        assert abs(d - was) <= bound + tolerance, (a.name, b.name)


@settings(max_examples=200, deadline=None)
@given(
    q0=joints,
    q1=joints,
    step=st.floats(0.0, 0.3),
    floor=st.floats(0.0, 0.05),
    boxes=st.lists(box, max_size=2),
)
def test_property_the_per_pair_sweep_bound_holds_and_clears_only_what_it_proves(
    q0, q1, step, floor, boxes
) -> None:
    """Teleoperation clears a streamed path pair by pair (CollisionModel.pairs_clear: each
    pair's distance less its bodies' own sweep bounds, in one Coal collision test with a
    margin per pair). The bound holds on a configuration within the extent, and the test
    says "clear" only where Coal's distances prove it."""
    collision = CollisionModel(MODEL, _scene(box=_named(boxes, "b")))
    extent = np.full(6, step)
    q_within = np.clip(q0 + np.clip(q1 - q0, -extent, extent), LIMITS.q_min, LIMITS.q_max)
    bounds = collision._pair_reach_m @ extent
    start = collision.pair_distances(q0)
    later = collision.pair_distances(q_within)
    assert np.all(later >= start - bounds - 1e-5)
    slack = float(np.min(start - bounds - floor))
    clear = collision.pairs_clear(q0, extent, floor)
    if clear:
        assert slack >= -1e-5
    if slack >= 1e-4:
        assert clear
    if slack < -1e-4:
        assert not clear
