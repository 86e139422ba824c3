"""Errors every robot backend raises."""

from __future__ import annotations


class RobotLinkError(Exception):
    """Connecting failed; the message says at which step and why (never empty)."""


def describe(exc: BaseException) -> str:
    """An exception as words for a hold's reason: its message, or its type when it has none."""
    text = str(exc).strip()
    return text if text else type(exc).__name__
