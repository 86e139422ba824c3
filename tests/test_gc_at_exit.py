"""Issue 18 point 18: the test run ended with nanobind's "leaked N instances … N functions"
(Ruckig's binding). The quiet gc policy freezes the heap (:mod:`rx90tui.gcpolicy`), and frozen
objects are never collected, not even at exit: a policy left installed kept the Ruckig
generators and trajectories in frozen cycles alive past the interpreter's end."""

from __future__ import annotations

import contextlib
import gc
import subprocess
import sys

from rx90tui import gcpolicy
from rx90tui.daemon import Daemon
from tests.conftest import make_config

# a daemon's kind of cycle (an object and its own callbacks) holding Ruckig's objects, with the
# policy installed and never removed (a stop that did not finish)
LEFT_INSTALLED = """
import ruckig
from rx90tui import gcpolicy
class Motion:
    pass
motion = Motion()
motion.me = motion
motion.otg, motion.trajectory = ruckig.Ruckig(6), ruckig.Trajectory(6)
gcpolicy.install()
del motion
"""


def test_a_policy_left_installed_leaks_nothing_at_exit() -> None:
    done = subprocess.run(
        [sys.executable, "-c", LEFT_INSTALLED], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert "leaked" not in done.stderr and "nanobind" not in done.stderr, done.stderr


async def test_a_daemon_stop_that_fails_midway_still_releases_the_policy() -> None:
    """A stop step that raises (here the robot's release, the last one) left the heap frozen
    for good: every later cycle was immortal, and at exit nanobind said so."""
    before = gcpolicy._installed
    daemon = Daemon(make_config(), quiet_gc=True)
    await daemon.start()
    assert gcpolicy._installed == before + 1 and gc.get_freeze_count() > 0

    async def failing_release() -> None:
        raise RuntimeError("the robot's release failed")

    daemon._disconnect_robot = failing_release  # type: ignore[method-assign]
    with contextlib.suppress(RuntimeError):
        await daemon.stop("test")
    assert gcpolicy._installed == before
    if before == 0:
        assert gc.get_freeze_count() == 0
