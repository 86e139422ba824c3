"""The other side of the cell's DDS in the tests: a separate participant in the test process,
on loopback only (the ``lo`` interface, no multicast, unicast discovery to 127.0.0.1 with
``ParticipantIndex auto``), on a domain of its own so that tests never see each other.

It reads with the ROS 2 DDS type names and XCDR1, and decodes every message's bytes with an
independent implementation of the ROS 2 message definitions (``rosbags``' typestore), so the
wire layout is checked, not assumed.
"""

from __future__ import annotations

import os
import random
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from cyclonedds._clayer import ddspy_take
from cyclonedds.core import InstanceState, Policy, Qos, SampleState, ViewState
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration
from rosbags.typesys import Stores, get_typestore

LOOPBACK_XML = (
    '<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any"><General><Interfaces>'
    '<NetworkInterface name="lo"/></Interfaces><AllowMulticast>false</AllowMulticast></General>'
    "<Discovery><ParticipantIndex>auto</ParticipantIndex><Peers>"
    '<Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>'
)
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
#: classic CDR, little endian: the encapsulation header of an XCDR1 message
XCDR1_LE = b"\x00\x01"


_USED: set[int] = set()


def fresh_domain() -> int:
    """A DDS domain id for one test, never the same twice in this process (ports
    7400 + 250·id stay below 65 535)."""
    rng = random.Random(os.getpid() * 1000 + time.monotonic_ns())
    # under pytest-xdist each worker takes its own ids (gw0 even, gw1 odd…): two workers'
    # tests never share a domain
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    index = int(worker[2:]) if worker[2:].isdigit() else 0
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    free = sorted(d for d in set(range(100, 231)) - _USED if d % count == index % count)
    domain = rng.choice(free)
    _USED.add(domain)
    return domain


def ros_qos(*, latched: bool = False, best_effort: bool = False) -> Qos:
    return Qos(
        Policy.Reliability.BestEffort
        if best_effort
        else Policy.Reliability.Reliable(duration(milliseconds=100)),
        Policy.Durability.TransientLocal if latched else Policy.Durability.Volatile,
        Policy.History.KeepLast(1 if latched else 100),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )


class Peer:
    """One participant: :meth:`listen` to topics (every message kept, decoded by rosbags),
    :meth:`writer` to publish."""

    def __init__(self, domain_id: int, xml: str = LOOPBACK_XML) -> None:
        self.domain = Domain(domain_id, xml)
        self.participant = DomainParticipant(domain_id)
        self.received: dict[str, list[tuple[float, bytes, Any]]] = defaultdict(list)
        self._readers: dict[str, tuple[DataReader, str]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()

    def listen(self, topic: str, data_type: type, *, latched: bool = False) -> None:
        ros_type = data_type.__idl_typename__.replace("::dds_::", "::").replace("::", "/")
        ros_type = ros_type.rstrip("_")
        reader = DataReader(
            self.participant,
            Topic(self.participant, "rt" + topic, data_type),
            ros_qos(latched=latched),
        )
        with self._lock:
            self._readers[topic] = (reader, ros_type)

    def writer(self, topic: str, data_type: type, *, latched: bool = False) -> DataWriter:
        return DataWriter(
            self.participant,
            Topic(self.participant, "rt" + topic, data_type),
            ros_qos(latched=latched),
        )

    def _poll(self) -> None:
        mask = SampleState.Any | ViewState.Any | InstanceState.Any
        while not self._stop.wait(0.005):
            with self._lock:
                readers = list(self._readers.items())
            for topic, (reader, ros_type) in readers:
                taken = ddspy_take(reader._ref, mask, 256)
                now = time.time()
                for data, info in taken if not isinstance(taken, int) else ():
                    if info.valid_data:
                        raw = bytes(data)
                        message = TYPESTORE.deserialize_cdr(raw, ros_type)
                        with self._lock:
                            self.received[topic].append((now, raw, message))

    def messages(self, topic: str) -> list[Any]:
        with self._lock:
            return [m for _t, _raw, m in self.received[topic]]

    def raw(self, topic: str) -> list[bytes]:
        with self._lock:
            return [raw for _t, raw, _m in self.received[topic]]

    def wait(self, predicate: Callable[[], Any], timeout: float = 30.0, what: str = "") -> Any:
        """Until ``predicate()`` is truthy (its value), or AssertionError after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while True:
            value = predicate()
            if value:
                return value
            if time.monotonic() > deadline:
                counts = {t: len(v) for t, v in self.received.items()}
                raise AssertionError(f"not within {timeout:g} s: {what} (received: {counts})")
            self._stop.wait(0.02)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.participant.__del__()
        self.domain.__del__()  # its id may be opened again in this process


class Stream:
    """Publish ``make(t)`` every ``period_s`` on a thread until :meth:`stop` (a tracker)."""

    def __init__(self, writer: DataWriter, make: Callable[[float], Any], period_s: float = 0.01):
        self.writer, self.make, self.period_s = writer, make, period_s
        self.sent = 0
        self.last_sent = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        t0 = time.monotonic()
        next_t = t0
        while not self._stop.is_set():
            self.writer.write(self.make(time.monotonic() - t0))
            self.sent += 1
            self.last_sent = time.time()
            next_t += self.period_s
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def stop(self) -> float:
        """Stop; the wall time of the last message sent."""
        self._stop.set()
        self._thread.join(5)
        return self.last_sent
