"""The cell's scene and the arm's bodies in ``session export --mcap`` (issue 20): one
``foxglove.SceneUpdate`` on ``/scene`` whose shapes, composed with ``/tf`` as Foxglove does,
are where the collision model puts them."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from rx90tui.arm.collision import CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.config import parse_config
from tests.procs import rx90tui
from tests.test_record_mcap import in_world, moving_session, read_mcap

__all__ = ["moving_session"]  # the fixture, found by name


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
