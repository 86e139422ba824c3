"""Textual's strips without self-references: rendered lines freed when dropped, not collected.

Two of :class:`textual.strip.Strip`'s memo caches can hold the strip itself: ``divide`` at a
single cut at the strip's own length gives ``[self]``, and ``crop_extend`` to the strip's own
extent gives ``self``, and each result is cached on the strip. A strip that points to itself
is freed only by the cyclic garbage collector, not when its last user drops it. The
compositor does both to nearly every line of every widget at every refresh, so the console
made about 4,000 such cycles a second (each strip with its seven caches and its segments):
about 40 young collections a second, the generation-1 ones 2–4 ms each, every one holding
the interpreter's lock — and the control cycle, on its own thread in the same process, waited
for them (measured with ``bench/console_latency.py``; docs/benchmarks.md).

:func:`install` wraps the two methods so that a result that is the strip itself is returned
but not kept (the cache is emptied: what it held is as cheap to compute again). Results and
the rendering are unchanged; only the self-reference goes. Textual 8.2 (see the test that
checks the cycles are gone, which fails if a later version changes the caches).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import wraps

from textual.strip import Strip

_installed = False


def _drop_self(method: Callable, cache: str, is_self: Callable[[Strip, object], bool]) -> Callable:
    @wraps(method)
    def wrapper(strip: Strip, *args, **kwargs):
        result = method(strip, *args, **kwargs)
        if is_self(strip, result):
            getattr(strip, cache).clear()
        return result

    return wrapper


def _one_self(strip: Strip, strips: Sequence[Strip]) -> bool:
    return len(strips) == 1 and strips[0] is strip


def install() -> None:
    """Patch :class:`~textual.strip.Strip` once (idempotent)."""
    global _installed
    if _installed:
        return
    Strip.divide = _drop_self(Strip.divide, "_divide_cache", _one_self)  # type: ignore[method-assign]
    Strip.crop_extend = _drop_self(  # type: ignore[method-assign]
        Strip.crop_extend, "_crop_extend_cache", lambda strip, result: result is strip
    )
    _installed = True
