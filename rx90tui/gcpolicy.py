"""The interpreter's policies for a process that runs the control loop: garbage collection
that never stalls it mid-motion, and a short GIL switch interval.

A full cyclic-GC pass stops every thread while it walks the heap: it stalled the 4 ms
control loop by up to 250 ms (measured with ``bench/console_latency.py``). While the daemon
runs for an operator, the start-up heap is frozen out of every later collection, automatic
full (generation 2) collections are off, and a full collection runs every
``period_s`` only while nothing moves (the arm at rest, no teleoperation). Young-generation
collections (well under a millisecond) stay automatic.

Other threads of the process (the recorder's writer, the log's, the device threads, the
Foxglove and ROS 2 publishers) hold the GIL while they compute; with CPython's default
switch interval of 5 ms, the loop thread, woken from its sleep, could wait that long for it
at every hop from a site's sample to the DREAMS line (the live Foxglove view doubled that
delay, issue 21). :data:`SWITCH_INTERVAL_S` bounds each wait well inside a control period.

Process-wide, so opt-in (``Daemon(..., quiet_gc=True)``: the ``daemon`` command and the
console); nested installs are counted, the last removal restores the thresholds.

Frozen objects are never collected, not even by the interpreter's last collection at exit: a
policy still installed then (a daemon whose stop did not finish, a test that failed before
its stop) kept the frozen cycles alive past the end, and nanobind, Ruckig's binding, reported
their motion generators and trajectories as "leaked N instances … N functions" (issue 18).
So the policy is also removed at exit, before that last collection.
"""

from __future__ import annotations

import atexit
import gc
import sys

FULL_GC_PERIOD_S = 30.0
#: The GIL switch interval while a control loop runs (s); CPython's default is 5 ms.
SWITCH_INTERVAL_S = 0.0005

_installed = 0
_saved_threshold: tuple[int, int, int] | None = None
_saved_switch: float | None = None
_exit_hook = False


def install() -> None:
    global _installed, _saved_threshold, _saved_switch, _exit_hook
    if not _exit_hook:
        # atexit runs before the interpreter clears the modules and collects for the last time
        atexit.register(release_at_exit)
        _exit_hook = True
    if _installed == 0:
        _saved_switch = sys.getswitchinterval()
        sys.setswitchinterval(min(_saved_switch, SWITCH_INTERVAL_S))
        _saved_threshold = gc.get_threshold()
        gen0, gen1, _ = _saved_threshold
        gc.freeze()
        gc.set_threshold(gen0, gen1, 10**9)
    _installed += 1


def uninstall() -> None:
    global _installed
    if _installed == 0:
        return
    _installed -= 1
    if _installed == 0 and _saved_threshold is not None:
        gc.set_threshold(*_saved_threshold)
        gc.unfreeze()
    if _installed == 0 and _saved_switch is not None:
        sys.setswitchinterval(_saved_switch)


def release_at_exit() -> None:
    """Whatever still holds the policy: the frozen heap goes back to the collector, so that the
    interpreter's last collection frees it (see the module doc)."""
    global _installed
    if _installed:
        _installed = 1
        uninstall()
