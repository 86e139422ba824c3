"""Textual's strips freed when dropped (``rx90tui/console/strips.py``): a strip divided at its
own length, or cropped to its own extent, gives itself back and must not keep itself in its
caches, or every line the compositor handles is a cycle only the collector frees."""

from __future__ import annotations

import gc

from rich.segment import Segment
from textual.strip import Strip

from rx90tui.console import strips


def _reaches(start: object, target: object, limit: int = 5000) -> bool:
    """Whether ``target`` is reachable from ``start``'s references (not through classes)."""
    seen = {id(start)}
    todo = list(gc.get_referents(start))
    while todo and len(seen) < limit:
        obj = todo.pop()
        if obj is target:
            return True
        if id(obj) in seen or isinstance(obj, type):
            continue
        seen.add(id(obj))
        todo.extend(gc.get_referents(obj))
    return False


def test_a_strip_that_gives_itself_back_does_not_keep_itself() -> None:
    strips.install()
    strip = Strip([Segment("hello, "), Segment("world")], 12)
    assert list(strip.divide([12])) == [strip]
    assert strip.crop_extend(0, 12, None) is strip
    assert not _reaches(strip, strip)
    # results that are other strips are still cached, as Textual does
    halves = strip.divide([5, 12])
    assert strip.divide([5, 12]) is halves
    cropped = strip.crop_extend(0, 5, None)
    assert cropped.text == "hello" and strip.crop_extend(0, 5, None) is cropped


def test_a_dropped_strip_is_freed_without_the_collector() -> None:
    strips.install()
    gc.collect()
    gc.disable()
    gc.set_debug(gc.DEBUG_SAVEALL)  # what the collector finds stays in gc.garbage
    try:
        for _ in range(100):
            strip = Strip([Segment("x" * 40)], 40)
            strip.divide([40])
            strip.crop_extend(0, 40, None)
        del strip
        gc.collect()
        left = [obj for obj in gc.garbage if isinstance(obj, Strip)]
    finally:
        gc.set_debug(0)
        gc.garbage.clear()
        gc.enable()
    assert left == []  # every strip was freed when dropped, none waited for the collector
