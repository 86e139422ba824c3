"""The DDS participant in a child process of its own: the daemon's process never calls DDS.

Why a process: Cyclone DDS's Python binding holds the GIL through every ``dds_write`` (the
delivery to local readers and the ``sendmsg`` to the others: ~25 µs of CPU, ~0.1 ms of wall
time on a loaded machine, during which the daemon's thread cannot run), and its generic
serializer is pure Python. Measured with ``bench/ros2.py`` (docs/ros2.md, "It never slows the control loop"): in the
daemon's process this made the control cycle's lateness p99 grow beyond the 10 % the issue
allows. In the child it costs the daemon one ``send`` of the pre-encoded bytes (an
``os.write``, which releases the GIL) per message.

The two sides speak over a socket pair (:class:`multiprocessing.connection.Connection`, pickled
tuples). The daemon's node thread sends:

- ``("open", settings, writers, readers)``: the participant, its writers ``(key, ROS topic,
  type, latched, depth)`` and readers ``(topic, ROS topic, type, best_effort)``;
- ``("w", key, sample)``: a sample already in CDR (written as it is);
- ``("diag", key, stamp_ns, statuses)``: a ``DiagnosticArray`` to build here (plain data,
  :mod:`rx90tui.ros2.diagnostics`): its serializer is the slow part, so it runs here;
- ``("markers", key, stamp_ns, markers)``: a ``MarkerArray`` to build here
  (:mod:`rx90tui.ros2.scene`'s plain markers);
- ``("many", [message, …])``: several of the above in one write (a control tick's streams);
- ``("stop",)``.

The child answers ``("ready", pid)`` or ``("error", text)`` to ``open``, then sends every
command it takes as ``("cmd", topic, message)`` (for a stream, the newest of each poll).

Supervision: the child ends when the daemon does (end of file on the socket; and on Linux
the kernel's parent-death signal), and the node restarts it when it dies
(:class:`rx90tui.ros2.node.Ros2Node`: reported on the log and the console, then restarted a
few times before the bridge is marked down).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import subprocess
import sys
from multiprocessing.connection import Connection
from typing import Any

log = logging.getLogger("rx90tui.ros2")

#: the child takes commands this often (s)
COMMAND_POLL_S = 0.005
#: the child's start (Python, cyclonedds, the participant) may take this long (s)
START_TIMEOUT_S = 60.0


class BridgeError(OSError):
    """The DDS child could not start, or died."""


class Bridge:
    """The daemon's side: the child process and its socket."""

    def __init__(self) -> None:
        self.process: subprocess.Popen | None = None
        self.conn: Connection | None = None

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def start(self, settings: Any, writers: list[tuple], readers: list[tuple]) -> None:
        """Start the child, open its participant; BridgeError naming why it could not."""
        ours, theirs = socket.socketpair()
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
        self.conn = Connection(ours.detach())
        try:
            self.conn.send(("open", settings, writers, readers))
            if not self.conn.poll(START_TIMEOUT_S):
                raise BridgeError(f"the DDS process did not answer within {START_TIMEOUT_S:g} s")
            answer = self.conn.recv()
        except (EOFError, OSError) as exc:
            self.close()
            raise BridgeError(f"the DDS process ended at its start ({self.exit_text()})") from exc
        except BridgeError:
            self.close()
            raise
        if answer[0] != "ready":
            self.close()
            raise BridgeError(str(answer[1]))

    def send(self, message: tuple) -> None:
        """One message to the child (EOFError/OSError when it is gone)."""
        if self.conn is None:
            raise BrokenPipeError("the DDS process is not running")
        self.conn.send(message)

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
        conn, self.conn = self.conn, None
        if conn is not None:
            with contextlib.suppress(EOFError, OSError):
                conn.send(("stop",))
            conn.close()
        process, self.process = self.process, None
        if process is not None:
            try:
                process.wait(5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(5.0)
        self.process = None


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
    conn = Connection(fd)
    try:
        opening = conn.recv()
    except (EOFError, OSError):
        return 0
    from cyclonedds.internal import InvalidSample

    from rx90tui.ros2 import messages as m
    from rx90tui.ros2.dds import Participant, write_cdr
    from rx90tui.ros2.scene import marker_messages

    _, settings, writer_specs, reader_specs = opening
    try:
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
        conn.send(("error", f"DDS could not start: {exc}"))
        return 1
    conn.send(("ready", os.getpid()))
    streams = {name for name, _t, _k, best_effort in reader_specs if best_effort}
    try:
        while True:
            if conn.poll(COMMAND_POLL_S if readers else None):
                message = conn.recv()
                if message[0] == "stop":
                    break
                for one in message[1] if message[0] == "many" else (message,):
                    kind = one[0]
                    if kind == "w":
                        write_cdr(writers[one[1]], one[2])
                    elif kind == "diag":
                        writers[one[1]].write(_diagnostics(m, one[2], one[3]))
                    elif kind == "markers":
                        writers[one[1]].write(marker_messages(m, one[2], one[3]))
            for name, reader in readers.items():
                taken = [s for s in reader.take(64) if not isinstance(s, InvalidSample)]
                if name in streams:
                    taken = taken[-1:]  # a stream wants the newest only
                for sample in taken:
                    conn.send(("cmd", name, sample))
    except (EOFError, OSError):  # the daemon is gone
        pass
    finally:
        participant.close()
    return 0


if __name__ == "__main__":
    logging.basicConfig(level=logging.WARNING, format="ros2 bridge: %(message)s")
    sys.exit(child_main(int(sys.argv[1])))
