"""The legacy IHM port's three configurable rules, over real sockets and the real ``rx90tui
ihm`` client (issue 9): who may move a listener, what a first ``10`` line may release, and how
a latched hold shows in ``1000``."""

from __future__ import annotations

import asyncio
import logging
import sys

import pytest

from rx90tui.core.platforms import DREAMS, IHM
from rx90tui.net.ihm_server import IhmServer
from rx90tui.protocols.p3_ihm import SetPlatform
from tests.conftest import LineClient, free_port, make_config, wait_for

FIRST_LINE = "10 0 1 0 1 0 0 0 0 0 2.0 0.0"  # SiteM 0 (Optotrak), Susp 0, CoefDem 2


async def rx90tui_ihm(port: int, *lines: str) -> str:
    """Run the real ``rx90tui ihm`` client (without blocking the daemon's loop); its stdout."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-m",
        "rx90tui",
        "ihm",
        "--port",
        str(port),
        *lines,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    out, err = await asyncio.wait_for(proc.communicate(), 60)
    assert proc.returncode == 0, err.decode()
    return out.decode()


# --- remote_listen ------------------------------------------------------------------------


@pytest.mark.parametrize("number", [IHM, DREAMS])
async def test_a_legacy_line_cannot_move_a_listener_off_loopback(
    daemon_factory, caplog, number: int
) -> None:
    """``100 3 7031 0.0.0.0`` from any IHM client re-bound the listener on every interface."""
    caplog.set_level(logging.WARNING, "rx90tui.events")
    d = await daemon_factory()
    listener = d.ihm_listener if number == IHM else d.dreams_listener
    before = (d.state.platforms[number].address, listener.address)
    c = await LineClient.connect(d.ihm_listener.port)
    await c.send(f"100 {number} {free_port()} 0.0.0.0")
    await wait_for(lambda: d.state.rejected["ihm"] == 1, what="the line refused")
    assert await c.ask_states()  # processed in order: nothing moved since
    assert (d.state.platforms[number].address, listener.address) == before
    logged = [r.getMessage() for r in caplog.records if "loopback" in r.getMessage()]
    assert len(logged) == 1 and logged[0].startswith("ihm 127.0.0.1:")  # with its source
    assert "remote_listen" in logged[0]
    await c.close()


async def test_a_legacy_line_may_move_a_listener_to_another_loopback_address(
    daemon_factory,
) -> None:
    d = await daemon_factory()
    c = await LineClient.connect(d.ihm_listener.port)
    port = free_port()
    await c.send(f"100 4 {port} 127.0.0.1")
    await wait_for(lambda: d.dreams_listener.port == port, what="DREAMS listener moved")
    assert d.state.rejected["ihm"] == 0
    await c.close()


def test_remote_listen_allows_any_address_and_never_limits_master_sites() -> None:
    def server(remote_listen: bool) -> IhmServer:
        return IhmServer(
            None,  # type: ignore[arg-type]  # the rule reads only the line
            states_reply="states",
            buffer_limit=4096,
            on_move=lambda *a: None,
            on_platform=lambda *a: None,
            remote_listen=remote_listen,
        )

    assert server(True).listen_refusal(SetPlatform(IHM, 7031, "0.0.0.0")) is None
    assert server(False).listen_refusal(SetPlatform(IHM, 7031, "localhost")) is None
    assert server(False).listen_refusal(SetPlatform(IHM, 7031, "akila")) is not None
    assert server(False).listen_refusal(SetPlatform(0, 5001, "tabasco")) is None


# --- first_line_keeps_clutch ----------------------------------------------------------------


async def test_by_default_a_first_10_line_applies_all_eleven(daemon_factory) -> None:
    d = await daemon_factory(params={"Susp": 1, "RobotRX90": 0})
    await rx90tui_ihm(d.ihm_listener.port, FIRST_LINE)
    await wait_for(lambda: d.state["CoefDem"] == 2.0, what="the line applied")
    assert (d.state["Susp"], d.state["SiteM"]) == (0, 0)


async def test_a_first_10_line_can_be_kept_from_releasing_the_clutch(
    daemon_factory, caplog
) -> None:
    """With ``first_line_keeps_clutch``, ``rx90tui ihm "10 …"`` (or a Java IHM connecting)
    no longer releases the console's clutch nor switches the master site."""
    caplog.set_level(logging.WARNING, "rx90tui.ihm")
    cfg = make_config(params={"Susp": 1, "RobotRX90": 0}, daemon={"first_line_keeps_clutch": True})
    d = await daemon_factory(cfg)
    await rx90tui_ihm(d.ihm_listener.port, FIRST_LINE)
    await wait_for(lambda: d.state["CoefDem"] == 2.0, what="the rest of the line applied")
    assert (d.state["Susp"], d.state["SiteM"]) == (1, 3)
    logged = [r.getMessage() for r in caplog.records if "first 10 line" in r.getMessage()]
    assert len(logged) == 1 and "Susp=0" in logged[0] and "SiteM=0" in logged[0]
    # a later line of the same connection that changes Susp is the client's own decision
    c = await LineClient.connect(d.ihm_listener.port)
    await c.send("10 0 1 3 0 0 0 0 1 0 2.0 0.0")
    await c.send("10 0 1 3 0 0 0 0 0 0 2.0 0.0")
    await wait_for(lambda: d.state["Susp"] == 0, what="released by a second line")
    # and a first line may always open the clutch
    d.state.set_params({"Susp": 0}, "console")
    await rx90tui_ihm(d.ihm_listener.port, "10 0 1 3 0 0 0 0 1 0 2.0 0.0")
    await wait_for(lambda: d.state["Susp"] == 1, what="suspended by a first line")
    await c.close()


# --- hold_shows_as --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("shows_as", "during"), [(None, "-1"), ("fault", "-1"), ("off", "0"), ("link", "1")]
)
async def test_a_latched_hold_shows_in_rx90_stat(daemon_factory, shows_as, during) -> None:
    """``1000`` used to look healthy while a latched hold refused every move."""
    daemon = {"hold_shows_as": shows_as} if shows_as else {}
    d = await daemon_factory(make_config(params={"RobotRX90": 1}, daemon=daemon))
    await wait_for(lambda: d.state["RX90_Stat"] == 1, what="robot up")
    # a legacy client's 1000 (in-process: a program start-up per ask cost 1 s of CPU; the
    # `rx90tui ihm` program is tested above and in test_script_clients)
    c = await LineClient.connect(d.ihm_listener.port)
    assert (await c.ask_states())[0] == "1"
    d.operator_stop("console")
    assert (await c.ask_states())[0] == during
    assert d.state["RX90_Stat"] == 1  # the state itself stays the robot link's
    d.clear_holds("console")
    assert (await c.ask_states())[0] == "1"
    await c.close()


async def test_a_latched_hold_shows_in_the_nineteen_field_reply(daemon_factory) -> None:
    d = await daemon_factory(make_config(params={"RobotRX90": 1}, daemon={"states_reply": "all"}))
    await wait_for(lambda: d.state["RX90_Stat"] == 1, what="robot up")
    d.operator_stop("console")
    c = await LineClient.connect(d.ihm_listener.port)
    assert (await c.ask_states())[11] == "-1"
    await c.close()
