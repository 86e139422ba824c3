"""Garbage collection that never stalls the control loop mid-motion.

A full cyclic-GC pass stops every thread while it walks the heap: it stalled the 4 ms
control loop by up to 250 ms (measured with ``bench/console_latency.py``). While the daemon
runs for an operator, the start-up heap is frozen out of every later collection, automatic
full (generation 2) collections are off, and a full collection runs every
``period_s`` only while nothing moves (the arm at rest, no teleoperation). Young-generation
collections (well under a millisecond) stay automatic.

Process-wide, so opt-in (``Daemon(..., quiet_gc=True)``: the ``daemon`` command and the
console); nested installs are counted, the last removal restores the thresholds.
"""

from __future__ import annotations

import gc

FULL_GC_PERIOD_S = 30.0

_installed = 0
_saved_threshold: tuple[int, int, int] | None = None


def install() -> None:
    global _installed, _saved_threshold
    if _installed == 0:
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
