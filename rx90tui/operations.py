"""The one set of commands the front ends give the cell (issue 21): the hosting console
(:mod:`rx90tui.console.bridge`), the attached consoles (:mod:`rx90tui.control.server`) and
the scripts call :class:`Operations`; the legacy IHM port (:mod:`rx90tui.net.ihm_server`)
ends in the same daemon methods. Each command names its ``source`` (for the log, the
recording and the console's "who changed it"). Everything here runs on the daemon's loop.

- :meth:`set_params`, :meth:`toggle`: through the state, which validates every value once;
- :meth:`stop`, :meth:`clear_holds`: the latched operator stop and its explicit clear;
- :meth:`set_platform`: as a legacy ``100 N Port AddIP`` line;
- :meth:`move`: as a legacy ``10000`` line (the one refusal rule, then the plan);
- :meth:`reload_scene`: the configuration file's ``[scene]`` read again (as SIGHUP does);
  :meth:`move_refusal`: that rule's answer beforehand (a ROS 2 trajectory checks it once);
- :meth:`site_sample`, :meth:`site_connected`, :meth:`reject_input`, :meth:`teleop_fail_safe`:
  what a master site's intake does other than the TCP site client (ROS 2's ``master_pose``
  and MoveIt Servo streams, :mod:`rx90tui.ros2.commands`): a sample, its connection, a bad
  message, an intake's failure;
- :meth:`start_recording`, :meth:`stop_recording`: the session's recorder (awaitables: the
  file is opened and closed on a worker thread; the loop never waits for the disk).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Protocol

from rx90tui.core.permission import why_not
from rx90tui.daemon import Daemon
from rx90tui.protocols.ihm_param import FLAG_NAMES
from rx90tui.protocols.p1_site import PoseSample
from rx90tui.protocols.p3_ihm import MoveOrder
from rx90tui.record.recorder import Recorder, default_session_name
from rx90tui.scene.status import SceneStatus


class Recording(Protocol):
    """What records a session (:class:`rx90tui.runtime.Session`)."""

    async def start_recording(self, path: str | Path) -> Recorder: ...

    async def stop_recording(self) -> str: ...


class Operations:
    """The commands of one daemon (and its session's recorder, when there is one)."""

    def __init__(self, daemon: Daemon, recording: Recording | None = None) -> None:
        self.daemon = daemon
        self.recording = recording

    def set_params(self, changes: Mapping[str, int | float], source: str) -> dict[str, int | float]:
        """Set parameters (ParamValueError for a bad one: nothing changes); what changed."""
        return self.daemon.state.set_params(dict(changes), source)

    def toggle(self, name: str, source: str) -> dict[str, int | float]:
        """Flip a 0/1 parameter, read on the daemon's loop (never a stale value)."""
        if name not in FLAG_NAMES:
            raise ValueError(f"{name} is not a 0/1 parameter")
        state = self.daemon.state
        return state.set_params({name: 1 - int(state[name])}, source)

    def stop(self, source: str) -> None:
        """The operator's stop: a latched hold; the arm decelerates and holds."""
        self.daemon.operator_stop(source)

    def clear_holds(self, source: str) -> list[str]:
        """Clear every latched hold that may be cleared; their names."""
        return self.daemon.clear_holds(source)

    def set_platform(self, number: int, host: str, port: int, source: str) -> bool:
        """A platform's address (ValueError if invalid: nothing changes); whether it changed."""
        return self.daemon.set_platform(number, host, port, source)

    def reload_scene(self, source: str) -> SceneStatus:
        """Read the configuration file's ``[scene]`` again and put it in force, unless it is
        invalid or a move order runs (then the scene in force stays); the outcome."""
        return self.daemon.reload_scene(source)

    def move(self, order: MoveOrder, source: str) -> None:
        """A move order (reported as accepted or refused on the bus)."""
        if not isinstance(order, MoveOrder):
            raise TypeError(f"a move order is a MoveOrder, got {type(order).__name__}")
        self.daemon.handle_move_order(order, source)

    def move_refusal(self) -> str | None:
        """Why a move order would be refused now (None: it would run), by the one rule
        (:func:`rx90tui.core.permission.why_not`)."""
        refused = why_not(self.daemon.state, by="order", stopping=self.daemon.stopping)
        return None if refused is None else refused[1]

    def site_sample(self, site: int, sample: PoseSample, raw: str, source: str) -> None:
        """A master site's pose sample from an intake other than its TCP client: recorded
        with ``source``, then teleoperation, exactly as a P1 line."""
        self.daemon.handle_sample(site, sample, raw, source)

    def site_connected(self, site: int, connected: bool, why: str, source: str) -> None:
        """That intake's site connected or went silent: the platform's state (shown, on
        /diagnostics) and teleoperation (engagement starts over, the watchdog)."""
        self.daemon.state.set_platform_connected(site, connected, why)
        self.daemon.teleop.on_connection(site, connected)

    def reject_input(self, protocol: str, source: str, reason: str, raw: str) -> None:
        """A bad message of an intake: counted, logged with its source, shown, recorded."""
        self.daemon.state.reject(protocol, source, reason, raw)

    def teleop_fail_safe(self, why: str, source: str) -> None:
        """An intake's own failure while it feeds teleoperation: the arm stops and holds,
        teleoperation disengages (re-engages on the next good sample)."""
        self.daemon.teleop.fail_safe(f"{why} ({source})")

    async def start_recording(self, path: str | None, source: str) -> str:
        """Record from now on (to ``path``, else a name from the recording's start time; a
        relative one in ``[record] directory``); the file's absolute path. ValueError while a
        recording is active, or without a session."""
        recording = self._recording()
        file = path or default_session_name(self.daemon.clock.wall())
        recorder = await recording.start_recording(file)
        return str(recorder.path)

    async def stop_recording(self, source: str) -> str:
        """Stop the active recording; its path once the file is closed."""
        return await self._recording().stop_recording()

    def _recording(self) -> Recording:
        if self.recording is None:
            raise ValueError("this daemon records nothing (no session)")
        return self.recording
