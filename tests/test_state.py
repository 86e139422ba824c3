"""The shared state: validation, all-or-nothing changes, sources, holds, the 10-line rule."""

from __future__ import annotations

import pytest

from rx90tui.clock import SimulatedClock
from rx90tui.core.events import EventBus, HoldChanged, LineRejected, ParamChanged
from rx90tui.core.platforms import DREAMS, FOB, IHM, OPTO, SOURIS, TABLE_SIZE
from rx90tui.core.state import DaemonState, changed_since_previous
from rx90tui.protocols.ihm_param import FIELDS, PARAM_NAMES, STATE_NAMES, ParamValueError


@pytest.fixture
def state() -> DaemonState:
    return DaemonState(EventBus(SimulatedClock()))


def test_nineteen_fields_in_wire_order() -> None:
    assert [f.name for f in FIELDS] == [
        "IHM_Telem",
        "DREAMS_Telem",
        "SiteM",
        "RobotRX90",
        "IGRIP",
        "ABS_POS",
        "ABS_ORI",
        "Susp",
        "ArtCart",
        "CoefDem",
        "Retard",
        "RX90_Stat",
        "DREAMS_Stat",
        "IHM_Telem_Stat",
        "IGRIP_Stat",
        "Opto_Stat",
        "FoB_Stat",
        "Souris_Stat",
        "SockListen_Stat",
    ]
    assert len(PARAM_NAMES) == 11 and len(STATE_NAMES) == 8


def test_platform_numbers_and_the_table_holds_every_one() -> None:
    assert (OPTO, FOB, SOURIS, IHM, DREAMS) == (0, 1, 2, 3, 4)
    assert TABLE_SIZE == 5  # the five assigned platforms: no entry that no panel shows


def test_set_params_publishes_each_change_with_its_source(state: DaemonState) -> None:
    seen = []
    state.bus.subscribe(seen.append, {ParamChanged})
    changed = state.set_params({"Susp": 1, "CoefDem": 0.5, "SiteM": 3}, "console")
    assert changed == {"Susp": 1, "CoefDem": 0.5}  # SiteM was already 3: no event
    assert [(e.payload, e.source) for e in seen] == [
        (ParamChanged("Susp", 0, 1), "console"),
        (ParamChanged("CoefDem", 1.0, 0.5), "console"),
    ]


def test_a_bad_value_changes_nothing(state: DaemonState) -> None:
    before = state.values()
    with pytest.raises(ParamValueError, match="SiteM"):
        state.set_params({"Susp": 1, "SiteM": 7}, "console")
    with pytest.raises(ParamValueError, match="CoefDem"):
        state.set_params({"Susp": 1, "CoefDem": float("nan")}, "console")
    with pytest.raises(ParamValueError):
        state.set_params({"RX90_Stat": 1}, "console")  # states belong to the daemon
    assert state.values() == before


def test_states_only_take_minus_one_zero_one(state: DaemonState) -> None:
    state.set_state("Opto_Stat", -1)
    assert state["Opto_Stat"] == -1
    with pytest.raises(ParamValueError):
        state.set_state("Opto_Stat", 2)


def test_first_ten_line_applies_all_then_only_what_changed() -> None:
    first = (0, 1, 3, 1, 0, 0, 0, 0, 0, 1.0, 0.0)
    assert changed_since_previous(None, first) == dict(zip(PARAM_NAMES, first, strict=True))
    second = (0, 1, 3, 1, 0, 0, 0, 1, 0, 1.0, 0.0)
    assert changed_since_previous(first, second) == {"Susp": 1}
    assert changed_since_previous(second, second) == {}


def test_holds_latched_and_transient(state: DaemonState) -> None:
    events = []
    state.bus.subscribe(events.append, {HoldChanged})
    state.add_hold("watchdog", "transient", "no sample for 100 ms")
    state.add_hold("operator_stop", "latched", "stop from console", "console")
    state.add_hold("operator_stop", "latched", "again", "console")  # already on: no new event
    assert state.latched
    assert [h.name for h in state.holds.transient] == ["watchdog"]
    assert state.clear_latched("console") == ["operator_stop"]
    assert not state.latched and state.holds.get("watchdog") is not None
    assert [(e.payload.name, e.payload.active) for e in events] == [
        ("watchdog", True),
        ("operator_stop", True),
        ("operator_stop", False),
    ]


def test_platform_validation(state: DaemonState) -> None:
    assert state.set_platform(0, "tabasco", 5001, "config")
    assert not state.set_platform(0, "tabasco", 5001, "config")
    for bad in (
        (10, "h", 1),
        (5, "h", 1),
        (0, "h", 0),
        (0, "h", 70000),
        (0, "", 1),
        (0, "x" * 30, 1),
    ):
        with pytest.raises(ValueError):
            state.set_platform(*bad, "ihm")
    assert state.platforms[0].address == "tabasco:5001"


def test_rejected_lines_are_counted_and_published(state: DaemonState) -> None:
    events = []
    state.bus.subscribe(events.append, {LineRejected})
    state.reject("ihm", "ihm 127.0.0.1:1", "bad", b"\xff\xfe10")
    assert state.rejected["ihm"] == 1
    assert events[0].payload == LineRejected("ihm", "bad", "\\xff\\xfe10")
    assert events[0].source == "ihm 127.0.0.1:1"


def test_a_failing_subscriber_does_not_stop_the_others(state: DaemonState) -> None:
    seen = []

    def broken(_event) -> None:
        raise RuntimeError("front end bug")

    state.bus.subscribe(broken)
    state.bus.subscribe(seen.append)
    state.set_params({"Susp": 1}, "console")
    assert len(seen) == 1 and state["Susp"] == 1


def test_a_listener_cannot_be_moved_onto_the_other_listener(state: DaemonState) -> None:
    state.set_platform(IHM, "127.0.0.1", 7031, "config")
    state.set_platform(DREAMS, "127.0.0.1", 7032, "config")
    for host in ("127.0.0.1", "0.0.0.0", "localhost"):
        with pytest.raises(ValueError, match="DREAMS listener"):
            state.set_platform(IHM, host, 7032, "ihm")
    assert state.platforms[IHM].address == "127.0.0.1:7031"
    assert state.set_platform(IHM, "127.0.0.2", 7032, "ihm")  # another interface is fine


async def test_recurring_teleoperation_holds_are_counted_by_the_daemon_and_end_at_a_clear() -> None:
    """Issue 18 point 6: the console guessed the ``HELD ×N`` count from its 10 Hz view and
    kept it 3 s after the operator's clear while the arm was already following. The daemon
    counts them; a latched hold set or cleared ends the count at once."""
    from rx90tui.clock import SimulatedClock
    from rx90tui.core.events import EventBus
    from rx90tui.core.state import REPEAT_WINDOW_S, DaemonState

    clock = SimulatedClock()
    state = DaemonState(EventBus(clock))
    jump = "sample not followed: tool jump of 200 mm"
    for _ in range(3):  # hold, follow, hold, follow…: 0.1 s apart
        state.set_teleop("holding", jump)
        await clock.advance(0.1)
        state.set_teleop("engaged", "following")
        await clock.advance(0.1)
    assert (state.teleop.repeats, state.teleop.repeat_reason) == (3, jump)
    # the operator's STOP then its clear: the count ends at the clear's event, not later
    state.add_hold("operator_stop", "latched", "STOP", "console")
    state.set_teleop("holding", "latched hold (operator_stop: STOP); clear it to resume")
    assert state.teleop.repeats == 0
    state.clear_latched("console")
    state.set_teleop("engaged", "following")
    assert state.teleop.repeats == 0
    # a single hold is no repeat; recurring ones end REPEAT_WINDOW_S after the last
    state.set_teleop("holding", jump)
    state.set_teleop("engaged", "following")
    assert state.teleop.repeats == 0
    await clock.advance(1.0)
    state.set_teleop("holding", jump)
    state.set_teleop("engaged", "following")
    assert state.teleop.repeats == 2
    await clock.advance(REPEAT_WINDOW_S + 0.01)
    state.set_teleop("engaged", "following")
    assert state.teleop.repeats == 0
