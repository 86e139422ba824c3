"""Background tasks (rx90tui.tasks, issue 21 fault 2): kept while they run, named, a failure
logged with its traceback wherever the task was started; and a wake-event wait that a
cancellation always ends (Python 3.11's ``wait_for`` could swallow one)."""

from __future__ import annotations

import asyncio
import gc
import logging

from rx90tui.tasks import cancel_all, spawn, wait_event
from tests.conftest import wait_for


async def test_a_task_is_kept_while_it_runs_even_with_no_other_reference() -> None:
    keep: set[asyncio.Task] = set()
    gate, done = asyncio.Event(), asyncio.Event()

    async def work() -> None:
        await gate.wait()
        done.set()

    task_id = id(spawn(work(), name="kept", keep=keep))  # no reference kept here
    await asyncio.sleep(0)  # it starts, and waits on the gate
    gc.collect()  # asyncio holds tasks weakly: only ``keep`` holds this one
    assert [id(t) for t in keep] == [task_id]
    gate.set()
    await asyncio.wait_for(done.wait(), 5.0)
    await wait_for(lambda: not keep, timeout=5.0, what="the task let go once it ended")


async def test_a_failing_task_is_logged_with_its_name_and_traceback(caplog) -> None:
    keep: set[asyncio.Task] = set()
    failures: list[BaseException] = []

    async def broken() -> None:
        raise KeyError("a bug")

    with caplog.at_level(logging.ERROR, logger="rx90tui.tasks"):
        task = spawn(
            broken(), name="vplus abort", keep=keep, on_failure=lambda t, e: failures.append(e)
        )
        await asyncio.gather(task, return_exceptions=True)
    (record,) = [r for r in caplog.records if "vplus abort" in r.getMessage()]
    assert record.exc_info is not None and "KeyError" in record.getMessage()
    assert isinstance(failures[0], KeyError)


async def test_a_cancelled_task_leaves_quietly(caplog) -> None:
    keep: set[asyncio.Task] = set()
    with caplog.at_level(logging.ERROR, logger="rx90tui.tasks"):
        spawn(asyncio.sleep(3600), name="sleeper", keep=keep)
        await cancel_all(keep)
    assert not caplog.records and keep == set()


async def test_every_daemon_side_task_that_fails_is_logged(caplog) -> None:
    """The daemon's side tasks (reconcile, reopen, reconnect, connect) all start through one
    helper: a failure in any of them is logged as that task's, never lost."""
    from rx90tui.config import parse_config
    from rx90tui.daemon import Daemon

    daemon = Daemon(parse_config({}))

    async def broken() -> None:
        raise RuntimeError("reopen went wrong")

    with caplog.at_level(logging.ERROR):
        task = daemon._spawn(broken(), "reopen ihm")
        await asyncio.gather(task, return_exceptions=True)
    assert any("reopen ihm" in r.getMessage() and r.exc_info is not None for r in caplog.records)


async def _loop_on(wait, event: asyncio.Event) -> None:
    while True:
        await wait(event)
        event.clear()


async def _stopped_when_woken_and_cancelled_at_once(wait) -> bool:
    event = asyncio.Event()
    task = asyncio.ensure_future(_loop_on(wait, event))
    for _ in range(3):
        await asyncio.sleep(0)  # the loop waits on its wake event
    event.set()
    task.cancel()  # a stop lands in the same turn as a wake-up
    for _ in range(10):
        await asyncio.sleep(0)
    stopped = task.done()
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    return stopped


async def test_a_stop_that_lands_with_a_wake_up_always_stops_the_loop() -> None:
    # The V+ drive loop and the control socket's stream wait on a wake event this way.
    assert await _stopped_when_woken_and_cancelled_at_once(lambda e: wait_event(e, 10.0))


async def test_wait_event_says_whether_the_event_came() -> None:
    event = asyncio.Event()
    assert await wait_event(event, 0.01) is False
    event.set()
    assert await wait_event(event, 0.01) is True
