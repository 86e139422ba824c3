"""The DDS participant in a child process of its own: the daemon's process never calls DDS.

Why a process: Cyclone DDS's Python binding holds the GIL through every ``dds_write`` (the
delivery to local readers and the ``sendmsg`` to the others: ~25 µs of CPU, ~0.1 ms of wall
time on a loaded machine, during which the daemon's thread cannot run), and its generic
serializer is pure Python. Measured with ``bench/ros2.py`` (docs/ros2.md, "It never slows the
control loop"): in the daemon's process this made the control cycle's lateness p99 grow beyond
the 10 % the issue allows. The child also does the forward kinematics and the CDR of the
streams (:mod:`rx90tui.ros2.streams`): the daemon only sends raw joints.

The two sides speak over a Unix socket pair of type ``SOCK_SEQPACKET`` (:class:`Channel`):
every send is one whole message, the kernel keeps the boundaries, and the end of the other
side reads as an empty message. A message is either

- a joint sample: ``b"J"``, a flags byte, 6 bytes of padding, then
  :data:`~rx90tui.ros2.streams.SAMPLE_FIELDS` little-endian doubles (no pickle: the daemon
  fills a preallocated buffer and sends it with one non-blocking ``sendmsg``); or
- a pickled tuple: ``b"P"`` and a 4-byte message number, then the pickle; one longer than
  :data:`CHUNK` bytes goes as ``b"C"`` pieces of that number before its last ``b"P"`` piece.
  A message whose pieces did not all go (the buffer full) is dropped by the reader: the next
  number starts afresh.

The daemon sends (its loop, never blocking once the child runs: a full buffer drops the
message and counts it):

- ``("open", settings, writers, readers, arm)``: the participant, its writers ``(key, ROS
  topic, type, latched, depth)``, its readers ``(topic, ROS topic, type, best_effort)``, and
  ``arm``: the ``[arm]`` settings, the frame prefix, the stamp anchor and now's stamp, from
  which the child builds the streams and writes ``/tf_static`` and ``robot_description``;
- joint samples (flag :data:`~rx90tui.ros2.streams.WITH_TF`: ``/tf`` too);
- ``("diag", key, stamp_ns, statuses)``: a ``DiagnosticArray`` to build here (plain data,
  :mod:`rx90tui.ros2.diagnostics`): its serializer is the slow part, so it runs here;
- ``("markers", key, stamp_ns, markers)``: a ``MarkerArray`` to build here
  (:mod:`rx90tui.ros2.scene`'s plain markers);
- ``("stop",)``.

The child answers ``("ready", pid)`` or ``("error", text)`` to ``open``, then sends every
command it takes as ``("cmd", topic, message)`` (for a stream, the newest of each poll); the
daemon reads them when the socket is readable (``loop.add_reader``), with no thread.

Supervision: the child ends when the daemon does (end of file on the socket; and on Linux
the kernel's parent-death signal), and the node restarts it when it dies
(:class:`rx90tui.ros2.node.Ros2Node`: reported on the log and the console, then restarted a
few times before the bridge is marked down).
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import select
import signal
import socket
import struct
import subprocess
import sys
import time
from typing import Any

import numpy as np

from rx90tui.ros2.streams import SAMPLE_FIELDS

log = logging.getLogger("rx90tui.ros2")

#: the child takes commands this often (s)
COMMAND_POLL_S = 0.005
#: the child's start (Python, cyclonedds, the participant) may take this long (s)
START_TIMEOUT_S = 60.0
#: a blocking send (the start's messages, the last ones at the stop) waits this long (s)
SEND_TIMEOUT_S = 5.0
#: the largest piece of a pickled message (bytes; a datagram must fit the socket's buffer)
CHUNK = 60_000
#: the receive size: a piece and its head
DATAGRAM = CHUNK + 64
#: at most this many messages are read per readable event (the loop does other work too)
READ_BATCH = 64

_JOINTS, _PICKLE, _PIECE = b"J"[0], b"P"[0], b"C"[0]
_HEAD = struct.Struct("<BI")
_JOINT_HEADS = [bytes([_JOINTS, flags]) + bytes(6) for flags in range(4)]


class BridgeError(OSError):
    """The DDS child could not start, or died."""


class Channel:
    """One end of the socket pair: whole messages (module docstring).

    Sends that must not block (the daemon's loop) pass ``timeout_s=0``: a full buffer drops
    the message (False). Receives never block: :meth:`receive` takes what is there.
    """

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self._number = 0
        self._parts: list[bytes] = []
        self._parts_of = -1

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    def send_joints(self, flags: int, values: np.ndarray) -> bool:
        """One joint sample, never blocking: False when the buffer is full (dropped)."""
        try:
            self.sock.sendmsg((_JOINT_HEADS[flags], values), (), socket.MSG_DONTWAIT)
        except BlockingIOError:
            return False
        return True

    def send(self, message: tuple, timeout_s: float | None = 0.0) -> bool:
        """One pickled message. ``timeout_s``: 0 never blocks (False: dropped, the buffer
        full), None blocks, else TimeoutError after that long."""
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        self._number = number = (self._number + 1) & 0xFFFFFFFF
        last = max(0, (len(data) - 1) // CHUNK)
        deadline = None if not timeout_s else time.monotonic() + timeout_s
        for i in range(last + 1):
            head = _HEAD.pack(_PICKLE if i == last else _PIECE, number)
            if not self._send((head, data[i * CHUNK : (i + 1) * CHUNK]), timeout_s, deadline):
                return False
        return True

    def _send(self, parts: tuple, timeout_s: float | None, deadline: float | None) -> bool:
        if timeout_s is None:
            self.sock.sendmsg(parts)
            return True
        while True:
            try:
                self.sock.sendmsg(parts, (), socket.MSG_DONTWAIT)
                return True
            except BlockingIOError:
                if deadline is None:
                    return False
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"the other side took nothing for {timeout_s:g} s") from None
                select.select([], [self.sock], [], left)

    def receive(self, limit: int = READ_BATCH) -> list[tuple]:
        """The messages there now (at most ``limit`` datagrams read): a joint sample as
        ``("joints", flags, values)``. EOFError when the other side is gone."""
        out: list[tuple] = []
        for _ in range(limit):
            try:
                data = self.sock.recv(DATAGRAM, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            except ConnectionResetError:
                raise EOFError("the other side reset the socket") from None
            if not data:
                raise EOFError("the other side closed the socket")
            message = self._decode(data)
            if message is not None:
                out.append(message)
        return out

    def receive_one(self, timeout_s: float) -> tuple:
        """The next message, waiting up to ``timeout_s`` (TimeoutError)."""
        deadline = time.monotonic() + timeout_s
        while True:
            messages = self.receive(1)
            if messages:
                return messages[0]
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            select.select([self.sock], [], [], left)

    def _decode(self, data: bytes) -> tuple | None:
        kind = data[0]
        if kind == _JOINTS:
            return ("joints", data[1], np.frombuffer(data, "<f8", SAMPLE_FIELDS, 8))
        _, number = _HEAD.unpack_from(data)
        if number != self._parts_of:  # a new message: what was left of another is dropped
            self._parts, self._parts_of = [], number
        self._parts.append(data[_HEAD.size :])
        if kind != _PICKLE:
            return None
        body = b"".join(self._parts)
        self._parts, self._parts_of = [], -1
        return pickle.loads(body)


class Bridge:
    """The daemon's side: the child process and its socket."""

    def __init__(self) -> None:
        self.process: subprocess.Popen | None = None
        self.channel: Channel | None = None

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def start(
        self, settings: Any, writers: list[tuple], readers: list[tuple], arm: dict[str, Any]
    ) -> None:
        """Start the child, open its participant (blocking: off the daemon's loop);
        BridgeError naming why it could not."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "rx90tui.ros2.bridge", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),),
                stdin=subprocess.DEVNULL,
            )
        except OSError as exc:
            ours.close()
            raise BridgeError(f"the DDS process could not start: {exc}") from None
        finally:
            theirs.close()
        self.channel = Channel(ours)
        try:
            self.channel.send(("open", settings, writers, readers, arm), SEND_TIMEOUT_S)
            answer = self.channel.receive_one(START_TIMEOUT_S)
        except TimeoutError:
            self.close()
            raise BridgeError(
                f"the DDS process did not answer within {START_TIMEOUT_S:g} s"
            ) from None
        except (EOFError, OSError) as exc:
            self.close()
            raise BridgeError(f"the DDS process ended at its start ({self.exit_text()})") from exc
        if answer[0] != "ready":
            self.close()
            raise BridgeError(str(answer[1]))

    def exit_text(self) -> str:
        """How the child ended: ``exit code 1``, ``killed by SIGKILL``, ``running``."""
        process = self.process
        if process is None:
            return "not started"
        try:
            code = process.wait(1.0)
        except subprocess.TimeoutExpired:
            return "still running"
        if code < 0:
            return f"killed by {signal.Signals(-code).name}"
        return f"exit code {code}"

    def close(self) -> None:
        """Ask the child to end (it closes its participant), then make sure it has."""
        channel, self.channel = self.channel, None
        if channel is not None:
            with contextlib.suppress(EOFError, OSError):
                channel.send(("stop",), 1.0)
            channel.close()
        process, self.process = self.process, None
        if process is not None:
            try:
                process.wait(5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(5.0)


# -- the child -----------------------------------------------------------------------------
def _die_with_parent() -> None:
    """Linux: SIGTERM when the daemon's process ends, even by SIGKILL (prctl PDEATHSIG)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _diagnostics(m: Any, stamp_ns: int, statuses: list[dict[str, Any]]) -> Any:
    return m.DiagnosticArray(
        m.Header(m.ros_time(stamp_ns), ""),
        [
            m.DiagnosticStatus(
                st["level"],
                st["name"],
                st["message"],
                "rx90",
                [m.KeyValue(k, v) for k, v in st["values"]],
            )
            for st in statuses
        ],
    )


def child_main(fd: int) -> int:
    """The child's loop (``python -m rx90tui.ros2.bridge FD``)."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the daemon's; it stops us
    channel = Channel(socket.socket(fileno=fd))
    try:
        opening = channel.receive_one(START_TIMEOUT_S)
    except (EOFError, OSError):
        return 0
    from cyclonedds.internal import InvalidSample

    from rx90tui.ros2 import messages as m
    from rx90tui.ros2.dds import Participant, write_cdr
    from rx90tui.ros2.scene import marker_messages
    from rx90tui.ros2.streams import ArmStreams

    _, settings, writer_specs, reader_specs, arm = opening
    try:
        streams = ArmStreams(arm["arm"], arm["frame_prefix"], arm["anchor"])
        participant = Participant(settings)
        writers = {
            key: participant.writer(topic, getattr(m, kind), latched=latched, depth=depth)
            for key, topic, kind, latched, depth in writer_specs
        }
        readers = {
            name: participant.reader(topic, getattr(m, kind), best_effort=best_effort)
            for name, topic, kind, best_effort in reader_specs
        }
    except Exception as exc:  # DDS reports its failures as DDSException
        channel.send(("error", f"DDS could not start: {exc}"), None)
        return 1
    channel.send(("ready", os.getpid()), None)
    streams_of = {name for name, _t, _k, best_effort in reader_specs if best_effort}
    try:
        for key, sample in streams.latched(arm["stamp_ns"]):
            write_cdr(writers[key], sample)
        while True:
            select.select([channel], [], [], COMMAND_POLL_S if readers else None)
            stop = False
            for message in channel.receive(1024):
                kind = message[0]
                if kind == "joints":
                    for key, sample in streams.samples(message[1], message[2]):
                        write_cdr(writers[key], sample)
                elif kind == "diag":
                    writers[message[1]].write(_diagnostics(m, message[2], message[3]))
                elif kind == "markers":
                    writers[message[1]].write(marker_messages(m, message[2], message[3]))
                elif kind == "stop":
                    stop = True
                    break
            if stop:
                break
            for name, reader in readers.items():
                taken = [s for s in reader.take(64) if not isinstance(s, InvalidSample)]
                if name in streams_of:
                    taken = taken[-1:]  # a stream wants the newest only
                for sample in taken:
                    channel.send(("cmd", name, sample), None)
    except (EOFError, OSError):  # the daemon is gone
        pass
    finally:
        participant.close()
    return 0


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING, format="ros2 bridge: %(message)s")
    sys.exit(child_main(int(sys.argv[1])))
