"""``rx90tui session export FILE --mcap OUT.mcap``: a session as an MCAP file for Foxglove.

Written with the Foxglove SDK (``foxglove-sdk``, MIT; the optional extra
``rx90tui[foxglove]``), the same library that serves the live view (:mod:`rx90tui.record.live`):
one set of channels, two sinks. The topics and their schemas are :mod:`rx90tui.record.topics`'.
The URDF goes in three times, so that any tool finds it: as the ``/robot_description`` topic,
as the attachment ``rx90.urdf`` (``application/xml``) and as the metadata record
``robot_description`` (with the frame names).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rx90tui.arm.collision import CollisionModel
from rx90tui.arm.model import ArmModel
from rx90tui.arm.settings import ArmSettings
from rx90tui.core.events import JointsSampled
from rx90tui.errors import ConfigError
from rx90tui.record.extras import FOXGLOVE_EXTRA, MissingExtraError, import_extra
from rx90tui.record.format import Problem, SessionReader
from rx90tui.record.topics import (
    SCENE_TOPIC,
    SCENE_UPDATE_SCHEMA,
    ArmFrames,
    DelayLine,
    delayed_record,
    event_record,
    known_topics,
    scene_update_message,
    stamp_ns,
    tf_record,
    urdf_record,
)
from rx90tui.scene.settings import SceneSettings

log = logging.getLogger("rx90tui.record")


def import_foxglove() -> Any:
    """The ``foxglove`` module of the Foxglove SDK, or :class:`MissingExtraError`."""
    return import_extra("foxglove", "the Foxglove SDK (foxglove-sdk)", FOXGLOVE_EXTRA)


def recorded_arm(header: dict[str, Any], fallback: ArmSettings) -> tuple[ArmSettings, str]:
    """The arm settings the session was recorded with (its header), else ``fallback``;
    with a note saying which was used."""
    table = (header.get("config") or {}).get("arm")
    if isinstance(table, dict):
        try:
            settings = ArmSettings.from_mapping(table)
            if Path(settings.urdf_path).is_file():
                return settings, "the recorded [arm] settings"
            note = f"the recorded URDF {settings.urdf_path} is not here"
        except ConfigError as exc:
            note = f"the recorded [arm] settings do not parse ({exc})"
    else:
        note = "the session's header holds no [arm] settings"
    return fallback, f"{note}: the configured [arm] settings instead"


@dataclass
class ExportReport:
    """What an export (MCAP, rosbag2) wrote: messages per topic, the frames' note, damaged
    lines skipped."""

    counts: dict[str, int] = field(default_factory=dict)
    arm_note: str = ""
    problems: list[Problem] = field(default_factory=list)

    @property
    def messages(self) -> int:
        return sum(self.counts.values())


def recorded_scene(header: dict[str, Any], fallback: SceneSettings) -> SceneSettings:
    """The scene the session was recorded with (its header), else ``fallback``."""
    table = (header.get("config") or {}).get("scene")
    if isinstance(table, dict):
        try:
            return SceneSettings.from_mapping(table)
        except ConfigError as exc:
            log.warning("the recorded [scene] does not parse (%s): the configured one instead", exc)
    return fallback


def export_mcap(
    path: str | Path, out: str | Path, arm: ArmSettings, scene: SceneSettings | None = None
) -> ExportReport:
    """Write session ``path`` to ``out`` (MCAP, overwritten); ``arm`` and ``scene``: the
    settings used when the session's header has none usable (no scene: none). Raises
    :class:`MissingExtraError`, :class:`~rx90tui.record.format.SessionFormatError`,
    ``OSError``."""
    foxglove = import_foxglove()
    reader = SessionReader(path)
    header = reader.header
    anchor_t, anchor_wall = reader.start_t, float(header.get("wall", 0.0))
    settings, note = recorded_arm(header, arm)
    frames = ArmFrames(ArmModel(settings))
    report = ExportReport(arm_note=note)
    context = foxglove.Context()  # its own: never mixed with a live server's channels
    channels: dict[str, Any] = {}

    def channel(topic: str, schema: dict[str, Any]) -> Any:
        if topic not in channels:
            channels[topic] = foxglove.Channel(topic, schema=schema, context=context)
            report.counts.setdefault(topic, 0)
        return channels[topic]

    def write(topic: str, schema: dict[str, Any], message: dict[str, Any], ns: int) -> None:
        channel(topic, schema).log(message, log_time=ns)
        report.counts[topic] += 1

    known = known_topics()
    delayed = DelayLine(float((header.get("initial", {}).get("fields") or {}).get("Retard", 0.0)))
    writer = foxglove.open_mcap(Path(out), allow_overwrite=True, context=context)
    try:
        start_ns = stamp_ns(anchor_t, anchor_t, anchor_wall)
        writer.write_metadata(
            "robot_description",
            {"urdf_path": str(frames.urdf_path), "frames": " ".join(c for _, c in frames.edges)},
        )
        writer.write_metadata("rx90tui", {"session": str(path), "arm": note})
        writer.attach(
            log_time=start_ns,
            create_time=start_ns,
            name=frames.urdf_path.name,
            media_type="application/xml",
            data=frames.urdf_text.encode("utf-8"),
        )
        write(*urdf_record(frames), start_ns)
        bodies = CollisionModel(frames.model, recorded_scene(header, scene or SceneSettings()))
        write(SCENE_TOPIC, SCENE_UPDATE_SCHEMA, scene_update_message(bodies, start_ns), start_ns)
        for event in reader:
            ns = stamp_ns(event.t, anchor_t, anchor_wall)
            for at, sample in delayed.due(event.t):  # in time order with the others
                write(*delayed_record(sample, known), stamp_ns(at, anchor_t, anchor_wall))
            delayed.push(event)
            payload = event.payload
            write(*event_record(event, known), ns)
            if isinstance(payload, JointsSampled):
                tf = tf_record(frames, payload, ns)
                if tf is not None:
                    write(*tf, ns)
        for at, sample in delayed.rest():
            # still waiting when the recording stopped: never applied, so not on the topic
            log.debug(
                "sample at %.3f s never applied (due %.3f s)", sample.t - anchor_t, at - anchor_t
            )
    finally:
        writer.close()
    report.problems = reader.problems
    return report


__all__ = ["ExportReport", "MissingExtraError", "export_mcap", "import_foxglove", "recorded_arm"]
