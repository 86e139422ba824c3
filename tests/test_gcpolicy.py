"""The interpreter's policies for the control process (rx90tui.gcpolicy): while a daemon runs
for an operator, automatic full collections are off and the GIL switch interval is short
(other threads — the recorder's writer, the Foxglove and ROS 2 publishers — must not hold
the loop thread off the GIL for CPython's default 5 ms); both are restored when it stops."""

from __future__ import annotations

import gc
import sys

from rx90tui import gcpolicy
from rx90tui.daemon import Daemon
from tests.conftest import make_config


def test_install_shortens_the_switch_interval_and_the_last_uninstall_restores_it() -> None:
    before_switch, before_threshold = sys.getswitchinterval(), gc.get_threshold()
    sys.setswitchinterval(0.005)
    try:
        gcpolicy.install()
        gcpolicy.install()  # nested: a console hosting a daemon
        assert sys.getswitchinterval() <= gcpolicy.SWITCH_INTERVAL_S
        assert gc.get_threshold()[2] >= 10**9  # no automatic full collection
        gcpolicy.uninstall()
        assert sys.getswitchinterval() <= gcpolicy.SWITCH_INTERVAL_S  # one still installed
        gcpolicy.uninstall()
        assert sys.getswitchinterval() == 0.005
        assert gc.get_threshold() == before_threshold
    finally:
        sys.setswitchinterval(before_switch)


async def test_a_daemon_for_an_operator_runs_with_the_short_switch_interval() -> None:
    before = sys.getswitchinterval()
    sys.setswitchinterval(0.005)
    daemon = Daemon(make_config(), quiet_gc=True)  # as `rx90tui daemon` and the console run it
    try:
        await daemon.start()
        assert sys.getswitchinterval() <= gcpolicy.SWITCH_INTERVAL_S
    finally:
        await daemon.stop()
        assert sys.getswitchinterval() == 0.005
        sys.setswitchinterval(before)
