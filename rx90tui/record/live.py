"""The live cell in Foxglove: ``--foxglove [PORT]`` on ``rx90tui`` and ``rx90tui daemon``.

The Foxglove SDK's WebSocket server (``foxglove-sdk``, the extra ``rx90tui[foxglove]``) on
127.0.0.1 by default, with the topics of an MCAP export (:mod:`rx90tui.record.topics`):
``/rx90/<kind>`` for every event kind, ``/rx90/sample_delayed``, ``/tf`` (the link frames by
forward kinematics of the measured joints) and ``/robot_description``.

It can never slow the control loop. The bus subscriber (called on the daemon's thread, inside
the control loop's publish) does one O(1) thing: ``joints`` events replace the newest one
(a dict slot), every other event is appended to a bounded deque (dropped, and counted, when
full: the publisher is stuck). A thread of its own wakes every ``1 / rate_hz`` s, takes what
came, and publishes: every low-rate event; the newest ``joints`` (with its frames, computed
there with the thread's own arm model) and the newest live and delayed master-site sample —
the high-rate topics are decimated to ``rate_hz``. Serialising, FK and the socket writes (the
SDK's own threads) all happen off the daemon's thread.

``[foxglove]``: ``enabled`` (false; ``--foxglove`` turns it on), ``host`` ("127.0.0.1"),
``port`` (8765, Foxglove's default; 0 any free port), ``rate_hz`` (20), ``buffer_events``
(50 000).
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from rx90tui.arm.model import ArmModel
from rx90tui.core.events import Event, EventBus, JointsSampled, SampleReceived
from rx90tui.record.extras import FOXGLOVE_EXTRA, MissingExtraError, import_extra
from rx90tui.record.settings import LiveSettings
from rx90tui.record.topics import (
    FRAME_TRANSFORMS_SCHEMA,
    TF_TOPIC,
    ArmFrames,
    DelayLine,
    delayed_record,
    event_record,
    known_topics,
    stamp_ns,
    tf_record,
    urdf_record,
)

log = logging.getLogger("rx90tui.foxglove")


class LiveStartError(OSError):
    """The live view could not start (the SDK missing, the port taken): the session does not
    start either, with this message (an OSError, as any listener's failure)."""


class LivePublisher:
    """The live Foxglove view of one daemon (see the module docstring).

    ``bus``: the daemon's event bus; ``clock``: its clock (anchors the message stamps);
    ``arm``: the arm model's settings (the publisher builds its own model, for its thread);
    ``initial_retard_s``: ``Retard`` (s) when it starts (its changes come on the bus).
    """

    def __init__(
        self,
        bus: EventBus,
        clock: Any,
        arm: Any,
        settings: LiveSettings,
        initial_retard_s: float = 0.0,
    ) -> None:
        self.bus = bus
        self.initial_retard_s = float(initial_retard_s)
        self.clock = clock
        self.arm = arm
        self.settings = settings
        self.period_s = 1.0 / settings.rate_hz
        self._events: deque[Event] = deque(maxlen=settings.buffer_events)
        self._latest_joints: Event | None = None
        #: low-rate events lost because the buffer was full (the publisher stuck)
        self.dropped = 0
        #: messages published, by topic
        self.published: dict[str, int] = {}
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._unsubscribe: Callable[[], None] | None = None
        self._anchor = (0.0, 0.0)

    @property
    def port(self) -> int | None:
        """The port the server listens on (None before start)."""
        return int(self._server.port) if self._server is not None else None

    # -- the daemon's side: O(1), never blocks ------------------------------------------------
    def _on_event(self, event: Event) -> None:
        if type(event.payload) is JointsSampled:
            self._latest_joints = event  # one slot: the publisher takes the newest
            return
        events = self._events
        if len(events) == events.maxlen:
            self.dropped += 1
        events.append(event)

    # -- start / stop -------------------------------------------------------------------------
    def start(self) -> None:
        """Start the server and the publishing thread, then subscribe to the bus.

        Raises :class:`LiveStartError` when the SDK is missing or the server cannot listen.
        """
        try:
            foxglove = import_extra("foxglove", "the Foxglove SDK (foxglove-sdk)", FOXGLOVE_EXTRA)
        except MissingExtraError as exc:
            raise LiveStartError(f"foxglove live view: {exc}") from None
        frames = ArmFrames(ArmModel(self.arm))
        self._context = foxglove.Context()  # its own: an export in this process stays apart
        s = self.settings
        try:
            self._server = foxglove.start_server(
                name="rx90tui", host=s.host, port=s.port, context=self._context
            )
        except Exception as exc:  # the SDK reports a bind failure as RuntimeError
            raise LiveStartError(
                f"foxglove live view cannot listen on {s.host}:{s.port}: {exc}"
            ) from None
        try:
            self._advertise(frames)
        except BaseException:
            self._server.stop()  # never a half-started view
            self._server = None
            raise
        log.info(
            "foxglove live view on ws://%s:%s (joints, frames, samples at %g Hz)",
            s.host,
            self.port,
            s.rate_hz,
        )

    def _advertise(self, frames: ArmFrames) -> None:
        """The channels, the thread, then the bus subscription."""
        self._channels: dict[str, Any] = {}
        for topic, schema in known_topics().items():
            self._channel(topic, schema)
        self._channel(TF_TOPIC, FRAME_TRANSFORMS_SCHEMA)
        # the server sends a subscriber only messages logged after it subscribed: the URDF
        # (3 KB) is republished every second so that a client connecting later gets it
        self._urdf = urdf_record(frames)
        topic, schema, _ = self._urdf
        self._channel(topic, schema)
        self._anchor = (self.clock.now(), self.clock.wall())
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, args=(frames,), name="rx90tui-foxglove", daemon=True
        )
        self._thread.start()
        self._unsubscribe = self.bus.subscribe(self._on_event)

    def stop(self) -> None:
        """Unsubscribe, end the thread (after one last publish), stop the server."""
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
            if self._thread.is_alive():
                log.error("the foxglove publisher did not end within 5 s")
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None
            log.info(
                "foxglove live view stopped (%d messages%s)",
                sum(self.published.values()),
                f", {self.dropped} events dropped" if self.dropped else "",
            )

    # -- the publisher's thread ---------------------------------------------------------------
    def _channel(self, topic: str, schema: dict[str, Any]) -> Any:
        channel = self._channels.get(topic)
        if channel is None:
            foxglove = import_extra("foxglove", "the Foxglove SDK", FOXGLOVE_EXTRA)
            channel = foxglove.Channel(topic, schema=schema, context=self._context)
            self._channels[topic] = channel
        return channel

    def _log(self, topic: str, schema: dict[str, Any], message: dict[str, Any], ns: int) -> None:
        self._channel(topic, schema).log(message, log_time=ns)
        self.published[topic] = self.published.get(topic, 0) + 1

    def _ns(self, t: float) -> int:
        return stamp_ns(t, *self._anchor)

    def _run(self, frames: ArmFrames) -> None:
        delayed = DelayLine(self.initial_retard_s)
        known = known_topics()
        next_urdf = 0.0
        while True:
            stopping = self._stop.wait(self.period_s)
            try:
                now = self.clock.now()
                if now >= next_urdf:
                    self._log(*self._urdf, self._ns(now))
                    next_urdf = now + 1.0
                self._publish(frames, delayed, known, now)
            except Exception:  # a publishing bug must not end the view, nor touch the daemon
                log.exception("foxglove live view: publishing failed")
            if stopping:
                return

    def _publish(
        self, frames: ArmFrames, delayed: DelayLine, known: dict[str, Any], now: float
    ) -> None:
        newest_sample: Event | None = None
        events = self._events
        while events:
            event = events.popleft()
            delayed.push(event)
            if type(event.payload) is SampleReceived:
                newest_sample = event  # decimated: the newest of the period
                continue
            self._log(*event_record(event, known), self._ns(event.t))
        if newest_sample is not None:
            self._log(*event_record(newest_sample, known), self._ns(newest_sample.t))
        due = delayed.due(now)
        if due:
            at, sample = due[-1]
            self._log(*delayed_record(sample, known), self._ns(at))
        joints, self._latest_joints = self._latest_joints, None
        if joints is not None:
            ns = self._ns(joints.t)
            self._log(*event_record(joints, known), ns)
            assert isinstance(joints.payload, JointsSampled)
            tf = tf_record(frames, joints.payload, ns)
            if tf is not None:
                self._log(*tf, ns)


__all__ = ["LivePublisher", "LiveSettings", "LiveStartError"]
