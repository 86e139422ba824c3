"""The device thread (rx90tui.workers): a bounded, guarded hand-off to the loop, a stop that
joins, a failing body said with its traceback; and OS errors in one set of words."""

from __future__ import annotations

import asyncio
import errno
import logging
import threading

import serial

from rx90tui.workers import Worker, os_error_words
from tests.conftest import wait_for


async def test_posts_reach_the_loop_in_order_and_the_stop_joins_the_thread() -> None:
    got: list[int] = []

    def body(worker: Worker) -> None:
        n = 0
        while not worker.stopping:
            worker.post(got.append, n)
            n += 1
            worker.pause(0.001)

    worker = Worker("test device", body)
    worker.start()
    await wait_for(lambda: len(got) >= 20, timeout=10.0, what="20 posts on the loop")
    assert await worker.stop(timeout_s=5.0)
    assert not worker.alive
    assert not [t for t in threading.enumerate() if t.name == "test device"]
    assert got == list(range(len(got)))  # in order, none lost while the loop kept up


async def test_a_loop_that_falls_behind_gets_at_most_max_pending_calls() -> None:
    got: list[int] = []
    posted = threading.Event()

    def body(worker: Worker) -> None:
        for n in range(50):
            worker.post(got.append, n)
        posted.set()

    worker = Worker("flooding device", body, max_pending=8)
    worker.start()
    # the loop does not run while the thread posts 50 calls: 8 wait, 42 are dropped
    posted.wait(5.0)
    assert worker.dropped == 42
    await wait_for(lambda: len(got) >= 8, timeout=10.0, what="the 8 waiting calls run")
    assert got == list(range(8))
    await worker.stop()


def test_a_post_to_a_closed_loop_is_dropped_not_raised_in_the_thread() -> None:
    loop = asyncio.new_event_loop()
    results: list[bool] = []
    worker = Worker("late device", lambda w: results.append(w.post(print, "never")))
    loop.close()
    worker.start(loop)
    assert worker.stop_blocking(5.0)
    assert results == [False] and worker.dropped == 1 and worker.failure is None


def test_a_stop_wakes_a_body_waiting_out_its_backoff() -> None:
    started = threading.Event()

    def body(worker: Worker) -> None:
        started.set()
        worker.pause(3600.0)  # a long backoff: the stop must end it at once

    worker = Worker("backing off", body)
    worker.start(asyncio.new_event_loop())
    started.wait(5.0)
    assert worker.stop_blocking(5.0)


def test_a_failing_body_is_logged_with_its_traceback(caplog) -> None:
    def body(worker: Worker) -> None:
        raise ZeroDivisionError("a bug in the device code")

    worker = Worker("buggy device", body)
    with caplog.at_level(logging.ERROR, logger="rx90tui.workers"):
        worker.start(asyncio.new_event_loop())
        worker.stop_blocking(5.0)
    assert isinstance(worker.failure, ZeroDivisionError)
    (record,) = [r for r in caplog.records if "buggy device" in r.getMessage()]
    assert record.exc_info is not None


def test_os_errors_read_the_same_from_every_device() -> None:
    missing = serial.SerialException(errno.ENOENT, "could not open port x: [Errno 2] No such…")
    assert os_error_words(missing) == (
        "No such file or directory (not there: is it plugged in, or its program running?)"
    )
    assert os_error_words(FileNotFoundError(errno.ENOENT, "x")) == os_error_words(missing)
    assert "no permission" in os_error_words(PermissionError(errno.EACCES, "x"))
    assert "busy: another program holds it" in os_error_words(
        serial.SerialException("Could not exclusively lock port /dev/ttyS0")
    )
    assert "nobody is listening" in os_error_words(ConnectionRefusedError(errno.ECONNREFUSED, ""))
    assert os_error_words(EOFError()) == "EOFError"
    assert os_error_words(ValueError("bad baud")) == "bad baud"
