"""One way to start a background task: kept by reference (asyncio keeps tasks only weakly),
named, and its failure logged with its traceback — never lost as "Task exception was never
retrieved". A ``CancelledError`` is a cancellation, never a failure."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Coroutine
from typing import Any

log = logging.getLogger("rx90tui.tasks")

FailureCallback = Callable[[asyncio.Task, BaseException], None]


def spawn(
    coro: Coroutine[Any, Any, Any],
    *,
    name: str,
    keep: set[asyncio.Task],
    on_failure: FailureCallback | None = None,
    logger: logging.Logger | None = None,
) -> asyncio.Task:
    """Start ``coro`` as task ``name`` on the running loop, held in ``keep`` until it ends.

    A task that fails is logged (``logger``, else this module's) with its traceback and
    handed to ``on_failure``; one that is cancelled or returns leaves quietly.
    """
    task = asyncio.get_running_loop().create_task(coro, name=name)
    keep.add(task)

    def ended(t: asyncio.Task) -> None:
        keep.discard(t)
        if t.cancelled():
            return
        error = t.exception()
        if error is None:
            return
        (logger or log).error("task %s failed: %r", name, error, exc_info=error)
        if on_failure is not None:
            on_failure(t, error)

    task.add_done_callback(ended)
    return task


async def cancel_all(tasks: set[asyncio.Task]) -> None:
    """Cancel every task in ``tasks`` and wait for them to end."""
    pending = [t for t in tasks if not t.done()]
    for task in pending:
        task.cancel()
    if pending:
        await asyncio.gather(*pending, return_exceptions=True)


async def wait_event(event: asyncio.Event, timeout_s: float) -> bool:
    """Wait for ``event``, at most ``timeout_s``; True if it is set.

    A cancellation always goes through: on Python 3.11, ``asyncio.wait_for`` can swallow a
    cancel that lands just as the awaited wait completes, and a loop waiting on its wake event
    that way could then never be stopped. ``asyncio.timeout`` has no such window."""
    try:
        async with asyncio.timeout(max(0.0, timeout_s)):
            await event.wait()
    except TimeoutError:
        return event.is_set()
    return True
