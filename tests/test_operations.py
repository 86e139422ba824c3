"""The one command facade (issue 21): the front ends' commands reach the daemon through
:class:`rx90tui.operations.Operations`, with their source, refusing bad input whole."""

from __future__ import annotations

import numpy as np
import pytest

from rx90tui.core.events import MoveReported, ParamChanged
from rx90tui.core.holds import OPERATOR_STOP
from rx90tui.operations import Operations
from rx90tui.protocols.ihm_param import ParamValueError
from rx90tui.protocols.p3_ihm import MOVE_JOINTS, MoveOrder
from tests.conftest import wait_for


async def test_each_command_reaches_the_daemon_with_its_source(daemon_factory) -> None:
    d = await daemon_factory(params={"SiteM": 3, "RobotRX90": 1})
    ops = Operations(d)
    seen: list = []
    d.bus.subscribe(seen.append, {ParamChanged, MoveReported})
    before = d.state["DREAMS_Telem"]
    ops.toggle("DREAMS_Telem", "console")
    assert d.state["DREAMS_Telem"] == 1 - before
    assert any(e.source == "console" for e in seen if isinstance(e.payload, ParamChanged))
    with pytest.raises(ParamValueError):
        ops.set_params({"CoefDem": 1.5, "SiteM": 9}, "console")  # one bad value: nothing
    assert d.state["CoefDem"] != 1.5
    with pytest.raises(ValueError, match="not a 0/1 parameter"):
        ops.toggle("CoefDem", "console")
    await wait_for(lambda: d.state["RX90_Stat"] == 1, 5.0, "the simulated arm on")
    q = d.motion.measured.q + np.radians([5.0, 0, 0, 0, 0, 0])
    ops.move(MoveOrder(MOVE_JOINTS, tuple(q), 0.5), "console")
    assert [e.payload.outcome for e in seen if isinstance(e.payload, MoveReported)] == ["executed"]
    with pytest.raises(TypeError):
        ops.move({"kind": 0}, "console")  # type: ignore[arg-type]
    ops.stop("console")
    assert d.state.holds.get(OPERATOR_STOP) is not None
    assert ops.clear_holds("console") == [OPERATOR_STOP]
    with pytest.raises(ValueError, match="no session"):
        await ops.start_recording(None, "console")
