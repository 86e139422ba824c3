"""The cell's scene and the arm's bodies in the session tools (issue 20): ``session export
--mcap`` writes one ``foxglove.SceneUpdate`` on ``/scene`` whose shapes, composed with ``/tf``
as Foxglove does, are where the collision model puts them; ``session plot`` adds a panel of
the nearest distance over time."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from rx90tui.arm.collision import CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.config import parse_config
from rx90tui.record.plot import load_joint_series, plot_session
from tests.procs import rx90tui
from tests.test_record_mcap import in_world, moving_session, read_mcap
from tests.test_record_session import session_path

__all__ = ["moving_session", "session_path"]  # the fixtures, found by name


def _pose(p: dict) -> pin.SE3:
    o, t = p["orientation"], p["position"]
    return pin.SE3(
        pin.Quaternion(o["w"], o["x"], o["y"], o["z"]).matrix(), np.array([t["x"], t["y"], t["z"]])
    )


def test_the_export_shows_the_bodies_and_the_table_where_the_model_has_them(
    moving_session, tmp_path
) -> None:
    out = tmp_path / "moving.mcap"
    result = rx90tui("session", "export", str(moving_session), "--mcap", str(out))
    assert result.returncode == 0, result.stderr
    summary, messages, _ = read_mcap(out)
    scenes = [(schema, m) for topic, schema, _, m in messages if topic == "/scene"]
    assert len(scenes) == 1 and scenes[0][0] == "foxglove.SceneUpdate"
    entities = scenes[0][1]["entities"]
    by_body = {e["metadata"][0]["value"]: e for e in entities}
    table = by_body["table"]
    assert table["frame_id"] == "world" and len(table["cubes"]) == 1
    size = table["cubes"][0]["size"]
    assert (size["x"], size["y"], size["z"]) == (1.6, 1.6, 0.05)
    assert {"base", "shoulder", "upper arm", "elbow", "forearm", "wrist", "flange"} <= set(by_body)
    assert all(e["frame_locked"] for e in entities)

    # composed with the first /tf, each arm shape lands where the collision model places it
    config = parse_config({})
    collision = CollisionModel(ArmModel(config.arm), config.scene)
    tf = next(m for topic, _, _, m in messages if topic == "/tf")
    q = next(m for topic, _, _, m in messages if topic == "/rx90/joints")["measured"]
    tree = {t["child_frame_id"]: (t["parent_frame_id"], t) for t in tf["transforms"]}
    placed = {body.index: placement for body, placement in collision.placements(np.array(q))}
    for entity in entities:
        index = int(entity["id"].rsplit("/", 1)[1])
        shape = (entity["cubes"] + entity["cylinders"] + entity["spheres"])[0]
        world = in_world(tree, entity["frame_id"]) * _pose(shape["pose"])
        assert np.allclose(world.translation, placed[index].translation, atol=1e-9), entity["id"]
        assert np.allclose(world.rotation, placed[index].rotation, atol=1e-9), entity["id"]


def test_the_plot_has_a_panel_of_the_nearest_distance_at_the_commanded_joints(
    session_path, tmp_path
) -> None:
    series = load_joint_series(session_path)
    config = parse_config({})
    collision = CollisionModel(ArmModel(config.arm), config.scene)
    for i in (0, len(series.t_s) // 2, len(series.t_s) - 1):
        q = np.radians(series.commanded_deg[i])
        expected = collision.proximity(q).distance_m * 1e3
        assert abs(series.distance_mm[i] - expected) < 1e-6
    assert (series.slowdown_mm, series.stop_mm) == (100.0, 20.0)
    out = tmp_path / "joints.svg"
    plot_session(session_path, out)
    texts = {
        "".join(t.itertext()).strip()
        for t in ET.parse(out).getroot().iter("{http://www.w3.org/2000/svg}text")
    }
    assert {"min distance (mm)", "nearest", "slowdown", "stop"} <= texts
