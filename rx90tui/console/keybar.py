"""The key bar at the bottom of the console: the keys of the panel shown, in one line.

It replaces Textual's ``Footer`` for the daemon's sake. The ``Footer`` rebuilds itself — one
widget per key, each with its CSS applied — whenever the focus moves, and on every panel
switch that cost ~0.1–0.3 s of the UI thread's time holding the GIL (measured with py-spy,
``bench/console_latency.py``), which the daemon's control thread then waited behind. The key
bar is one widget: a focus change redraws one line of text, without a layout pass.

It shows the same thing as the ``Footer`` (the active bindings with ``show``, a group's keys
together under its name, the command palette key) and a click on a key presses it.
"""

from __future__ import annotations

from collections import defaultdict
from itertools import groupby
from typing import Any

from rich.style import Style
from rich.text import Text
from textual import events
from textual.binding import Binding
from textual.widget import Widget

from rx90tui.console.actions import CHANGES_THE_CELL, SAFETY_FKEYS

#: The safety keys (clutch, STOP, clear holds; ``actions.SAFETY_FKEYS``) kept in view at
#: the right end of the bar whatever else is cut.
PINNED_KEYS = SAFETY_FKEYS
#: Abbreviation levels of the bar: full; without the palette's word and the panels' digits
#: (the tabs show them); only the short descriptions (and the groups' names); only keys (and
#: the groups' names). A description is shown whole or not at all.
LEVELS = 4
#: The longest description kept at the third level (``Site``, ``Rec``, ``Quit``, ``Toggle``).
SHORT_WORD = 6


class KeyBar(Widget):
    """One line: ``key description`` for each binding the focused widget can use."""

    COMPONENT_CLASSES = {"keybar--key", "keybar--description", "keybar--disabled"}

    DEFAULT_CSS = """
    KeyBar { dock: bottom; height: 1; width: 100%; background: $footer-background; }
    KeyBar > .keybar--key { text-style: bold; color: $footer-key-foreground; }
    KeyBar > .keybar--description { color: $footer-description-foreground; }
    KeyBar > .keybar--disabled { text-style: dim; }
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._entries: list[tuple[str, str, str, bool, bool]] | None = None
        #: (first column, end column, key) of each key shown, for clicks
        self._hits: list[tuple[int, int, str]] = []
        #: pinned key -> its hidden alternatives as displayed (``f9`` -> ``s``)
        self._alternatives: dict[str, str] = {}

    def _alternatives_of(self, screen: Any) -> dict[str, str]:
        """The hidden keys bound to the same action as each pinned key (``s`` for STOP)."""
        active = screen.active_bindings
        actions = {b.action: k for k, (_n, b, _e, _t) in active.items() if k in PINNED_KEYS}
        out: dict[str, list[str]] = {}
        for key, (_node, binding, _enabled, _tooltip) in active.items():
            if not binding.show and binding.action in actions:
                out.setdefault(actions[binding.action], []).append(key)
        return {k: "/".join(v) for k, v in out.items()}

    def on_mount(self) -> None:
        self.screen.bindings_updated_signal.subscribe(self, self.bindings_changed)
        self.bindings_changed(self.screen)

    def on_unmount(self) -> None:
        self.screen.bindings_updated_signal.unsubscribe(self)

    def entries(self) -> list[tuple[str, str, str, bool, bool]]:
        """What the bar shows: (key to press, key as displayed, description, enabled, grouped).

        A group's keys come with an empty description but the last, which has the group's.
        """
        active = self.screen.active_bindings
        # an observer's key bar greys what it cannot do (issue 18)
        read_only = bool(getattr(getattr(self.app, "bridge", None), "read_only", False))
        by_action: defaultdict[str, list[tuple[Binding, bool]]] = defaultdict(list)
        for _node, binding, enabled, _tooltip in active.values():
            if binding.show:
                refused = read_only and binding.id in CHANGES_THE_CELL
                by_action[binding.action].append((binding, enabled and not refused))
        out: list[tuple[str, str, str, bool, bool]] = []
        for group, members in groupby(by_action.values(), lambda m: m[0][0].group):
            members = list(members)
            if group is not None and len(members) > 1:
                for i, same in enumerate(members):
                    binding, enabled = same[0]
                    label = group.description if i == len(members) - 1 else ""
                    out.append(
                        (binding.key, self.app.get_key_display(binding), label, enabled, True)
                    )
            else:
                for same in members:
                    binding, enabled = same[0]
                    key_display = self.app.get_key_display(binding)
                    out.append((binding.key, key_display, binding.description, enabled, False))
        palette = active.get(self.app.COMMAND_PALETTE_BINDING)
        if self.app.ENABLE_COMMAND_PALETTE and palette is not None:
            binding = palette.binding
            key_display = self.app.get_key_display(binding)
            out.append((binding.key, key_display, binding.description, palette.enabled, False))
        return out

    def bindings_changed(self, screen: Any) -> None:
        if not self.is_attached or screen is not self.screen:
            return
        entries = self.entries()
        if entries == self._entries:
            return  # the usual case on a focus change inside a panel: nothing to redraw
        self._entries = entries
        self._alternatives = self._alternatives_of(screen)
        self.refresh()  # one line of fixed height: a repaint, no layout

    def render(self) -> Text:
        """Like the compact ``Footer``: ``tdogpai Toggle m Site …  ▏f8/c Clutch f9/s STOP …▏^p``.

        The safety keys (clutch, STOP, clear holds, with their letter alternatives) and the
        command palette key are pinned at the right end, so they are visible on every panel
        at 80 columns. The other keys come first; when they do not fit, their descriptions
        are abbreviated, then left out, and only then is the rest cut.
        """
        width = self.size.width
        for level in range(LEVELS):
            line, hits = self._line(level, width)
            if line.cell_len <= width:
                break
        self._hits = hits
        return line

    def _line(self, level: int, width: int) -> tuple[Text, list[tuple[int, int, str]]]:
        """The bar at abbreviation ``level`` (0 full … ``LEVELS`` - 1 shortest), its click spots."""
        key_style = self.get_component_rich_style("keybar--key")
        description_style = self.get_component_rich_style("keybar--description")
        disabled_style = self.get_component_rich_style("keybar--disabled")
        palette_key = self.app.COMMAND_PALETTE_BINDING
        left = Text(no_wrap=True, overflow="crop", end="")
        right = Text(no_wrap=True, end="")
        hits: list[tuple[int, int, str]] = []
        right_hits: list[tuple[int, int, str]] = []
        previous_grouped = False
        for key, display, description, enabled, grouped in self._entries or []:
            pinned = key in PINNED_KEYS
            line, spots = (right, right_hits) if pinned or key == palette_key else (left, hits)
            if key == palette_key:
                line.append("▏")
                description = description if level < 1 else ""
            elif pinned:
                line.append(" ")
                alternatives = self._alternatives.get(key, "")
                display = f"{display}/{alternatives}" if alternatives else display
                if level >= 2 and description != "STOP":
                    description = description.split()[0]
            else:
                if grouped and level >= 1 and key.isdigit():
                    continue  # the panels' digits: the tabs show them already
                if not (grouped and previous_grouped):
                    line.append(" ")
                # Shorter by whole words only: a cut word ("Toggl") reads as a typo (issue 18).
                shorter = level >= 3 or (level == 2 and len(description) > SHORT_WORD)
                if shorter and not grouped:
                    description = ""
            previous_grouped = grouped and not description and key not in PINNED_KEYS
            start = line.cell_len
            extra = disabled_style if not enabled else Style()
            line.append(display, key_style + extra)
            spots.append((start, line.cell_len, key))
            if description:
                line.append(f" {description}", description_style + extra)
        room = max(0, width - right.cell_len)
        if left.cell_len > room:
            if level < LEVELS - 1:
                return Text(" " * (width + 1)), []  # too long: the caller tries shorter
            left.truncate(room)
        else:
            left.append(" " * (room - left.cell_len))
        offset = left.cell_len
        spots = [h for h in hits if h[1] <= room] + [
            (a + offset, b + offset, k) for a, b, k in right_hits
        ]
        left.append_text(right)
        return left, spots

    def key_at(self, x: int) -> str | None:
        """The key shown at column ``x``, or None."""
        for start, end, key in self._hits:
            if start <= x < end:
                return key
        return None

    def on_click(self, event: events.Click) -> None:
        key = self.key_at(event.x)
        if key is not None:
            self.app.simulate_key(key)
