"""What the daemon's scene is now, for the front ends: where it came from, what it holds,
and how the last reload went (issue 20; docs/scene.md "Reloading the scene").

Plain values only (a snapshot crosses threads and the control socket).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class SceneStatus:
    """The scene in force and the last reload's outcome.

    ``generation`` grows with every scene put in force (1: the one the daemon started
    with); ``source`` the configuration file it came from ("" for the built-in defaults);
    ``shapes`` the scene's shape names; ``bodies`` how many collision bodies are checked
    (the arm's links, the tool and the scene's shapes); ``table`` the ``[scene]`` table in
    force (:meth:`~rx90tui.scene.settings.SceneSettings.to_mapping`), for a front end to
    draw it. ``last`` says what the last reload did: "" (none yet), "loaded", "unchanged"
    or "refused"; ``reason`` why it was refused (the key named), ``at_wall`` when (s, Unix
    time), ``by`` who asked for it.
    """

    generation: int
    source: str
    shapes: tuple[str, ...]
    bodies: int
    table: dict[str, Any]
    last: str = ""
    reason: str = ""
    at_wall: float = 0.0
    by: str = ""

    @property
    def source_label(self) -> str:
        """The file's name (its directory is in the log), or "built-in defaults"."""
        return Path(self.source).name if self.source else "built-in defaults"

    def describe(self) -> str:
        """One line: ``scene 3 shapes (table, block, wall) from cell.toml, 11 bodies``."""
        names = ", ".join(self.shapes) if self.shapes else "none"
        return (
            f"scene {len(self.shapes)} shape{'s' if len(self.shapes) != 1 else ''} ({names}) "
            f"from {self.source_label}, {self.bodies} bodies"
        )
