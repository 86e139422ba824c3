"""The optional extras of the session tools, and the one error for a missing one.

The base install stays small: the Foxglove SDK (MCAP export, live view) and matplotlib (plots)
are extras, imported only by the commands that need them. A missing one is reported by name,
with the command that installs it.
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: How each optional extra is installed; named in every message about a missing package.
FOXGLOVE_EXTRA = "pip install 'rx90tui[foxglove]'"
PLOT_EXTRA = "pip install 'rx90tui[plot]'"


class MissingExtraError(RuntimeError):
    """An optional package is not installed; the message says which extra to install."""


def import_extra(module: str, what: str, install: str) -> ModuleType:
    """``importlib.import_module(module)``, or :class:`MissingExtraError` naming ``install``."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{what} is not installed ({exc}); install it with: {install}"
        ) from None


__all__ = ["FOXGLOVE_EXTRA", "PLOT_EXTRA", "MissingExtraError", "import_extra"]
