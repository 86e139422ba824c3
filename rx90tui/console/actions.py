"""Every action of the console, written once: its keys, its words, and where it works.

The app's ``BINDINGS``, each panel's ``BINDINGS``, the key bar (which shows the active
bindings), the command palette and the key hints on buttons and in messages are all made from
:data:`ACTIONS`, so a key, its description and its palette entry cannot disagree, and a new
action is reachable from the keyboard and the palette by adding one entry here (the idea of
harlequin's ``actions.py``).

An action runs a Textual action string on the node of its scope: the app for the global
actions (:data:`GLOBAL`), the panel for a panel's own actions. The palette shows the panel
first, then runs the panel's action.
"""

from __future__ import annotations

from dataclasses import dataclass

from textual.binding import Binding

from rx90tui.protocols.ihm_param import FIELD_BY_NAME

#: The scope of the actions that work on every panel (they run on the app).
GLOBAL = "app"


@dataclass(frozen=True)
class Tab:
    """One panel's tab: its id, its title, and the digit that shows it (``F<digit>`` too)."""

    id: str
    title: str
    key: str


TABS: tuple[Tab, ...] = (
    Tab("parameters", "Parameters", "1"),
    Tab("platforms", "Platforms", "2"),
    Tab("status", "Status", "3"),
    Tab("move", "Move", "4"),
    Tab("telemetry", "Telemetry", "5"),
    Tab("log", "Log", "6"),
    Tab("recording", "Recording", "7"),
    Tab("arm", "Arm", "8"),
)
TAB_TITLES: dict[str, str] = {t.id: t.title for t in TABS}

#: The 0/1 parameters of the Parameters panel and the key of each. ``Susp``'s letter belongs
#: to the clutch, a global action (the panel shows it beside the checkbox all the same).
TOGGLE_KEYS: dict[str, str] = {
    "IHM_Telem": "t",
    "DREAMS_Telem": "d",
    "RobotRX90": "o",
    "IGRIP": "g",
    "ABS_POS": "p",
    "ABS_ORI": "a",
    "Susp": "c",
    "ArtCart": "i",
}
#: The real parameters of the Parameters panel and the key that puts the cursor in each.
REAL_PARAM_KEYS: dict[str, str] = {"CoefDem": "e", "Retard": "w"}

_PANELS_GROUP = Binding.Group("Panels", compact=True)
_TOGGLE_GROUP = Binding.Group("Toggle", compact=True)


def key_label(key: str) -> str:
    """A key as written for the operator: ``F8`` for ``f8``, other keys as Textual names them."""
    if key[:1] == "f" and key[1:].isdigit():
        return key.upper()
    return key


@dataclass(frozen=True)
class Action:
    """One thing the operator can do, by key and from the command palette.

    ``keys[0]`` is the key shown in the key bar; the others are alternatives, not shown.
    ``priority`` makes ``keys[0]`` act even while an input has the focus, so it must not be a
    key that types (the safety F-keys only); the alternatives never have priority.
    """

    id: str
    scope: str  # GLOBAL or a panel id (a Tab.id)
    action: str  # Textual action string, run on the app (GLOBAL) or on the panel
    keys: tuple[str, ...]
    description: str  # the key bar's word(s)
    title: str  # the command palette's entry (the keys are added to it)
    help: str  # the palette's second line, and the binding's tooltip
    show: bool = True
    priority: bool = False
    group: Binding.Group | None = None

    @property
    def keys_label(self) -> str:
        """``F8, c``: every key of the action, the shown one first."""
        return ", ".join(key_label(k) for k in self.keys)

    @property
    def key_hint(self) -> str:
        """``F8``: the key shown in the key bar, as written for the operator."""
        return key_label(self.keys[0])

    @property
    def palette_title(self) -> str:
        """``Move: Go joints (j)``: the panel (for a panel's action), the title, the keys."""
        where = "" if self.scope == GLOBAL else f"{TAB_TITLES[self.scope]}: "
        return f"{where}{self.title} ({self.keys_label})"

    def bindings(self) -> list[Binding]:
        """The Textual bindings of this action: the shown key, then the alternatives."""
        first = Binding(
            self.keys[0],
            self.action,
            self.description,
            show=self.show,
            priority=self.priority,
            tooltip=self.help,
            id=self.id,
            group=self.group,
        )
        rest = [
            Binding(key, self.action, self.description, show=False, tooltip=self.help)
            for key in self.keys[1:]
        ]
        return [first, *rest]


def _toggle(name: str) -> Action:
    return Action(
        f"toggle-{name}",
        "parameters",
        f"toggle_param('{name}')",
        (TOGGLE_KEYS[name],),
        name,
        f"Toggle {name}",
        FIELD_BY_NAME[name].doc,
        group=_TOGGLE_GROUP,
    )


def _edit(name: str) -> Action:
    return Action(
        f"edit-{name}",
        "parameters",
        f"edit('{name}')",
        (REAL_PARAM_KEYS[name],),
        name,
        f"Edit {name}",
        f"{FIELD_BY_NAME[name].doc} (Enter applies)",
    )


#: The F-keys of the safety actions (clutch, STOP, clear holds): never a panel's.
SAFETY_FKEYS = frozenset({"f8", "f9", "f10"})


def _panel_keys(tab: Tab) -> tuple[str, ...]:
    """A panel's digit, and its F-key unless that is a safety key (F8 is the clutch)."""
    fkey = f"f{tab.key}"
    return (tab.key,) if fkey in SAFETY_FKEYS else (tab.key, fkey)


ACTIONS: tuple[Action, ...] = (
    *(
        Action(
            f"panel-{t.id}",
            GLOBAL,
            f"show_panel('{t.id}')",
            _panel_keys(t),
            t.title,
            f"Panel: {t.title}",
            f"Show the {t.title} panel",
            group=_PANELS_GROUP,
        )
        for t in TABS
    ),
    # The safety keys: the F-key works even while typing in an input, the letter elsewhere.
    Action(
        "clutch",
        GLOBAL,
        "clutch",
        ("f8", TOGGLE_KEYS["Susp"]),
        "Clutch",
        "Clutch: suspend / resume",
        "Toggle Susp: the arm holds while open",
        priority=True,
    ),
    Action(
        "stop",
        GLOBAL,
        "stop",
        ("f9", "s"),
        "STOP",
        "STOP",
        "Latched hold: the arm holds until cleared",
        priority=True,
    ),
    Action(
        "clear-holds",
        GLOBAL,
        "clear_holds",
        ("f10", "x"),
        "Clear holds",
        "Clear holds",
        "The explicit clear of every latched hold",
        priority=True,
    ),
    Action(
        "record",
        GLOBAL,
        "toggle_recording",
        ("r",),
        "Rec",
        "Recording: start / stop",
        "Record the session to the Recording panel's file",
    ),
    Action(
        "quit",
        GLOBAL,
        "quit",
        ("q",),
        "Quit",
        "Quit",
        "Asks first: the daemon stops with the console (the arm holds)",
    ),
    *(_toggle(name) for name in TOGGLE_KEYS if name != "Susp"),
    Action(
        "choose-site",
        "parameters",
        "choose_site",
        ("m",),
        "Site",
        "Choose the master site SiteM",
        f"{FIELD_BY_NAME['SiteM'].doc} (a picker: 0-3 selects, Esc keeps it)",
    ),
    *(_edit(name) for name in REAL_PARAM_KEYS),
    Action(
        "next-platform",
        "platforms",
        "next_platform",
        ("n",),
        "Next",
        "Next platform to edit",
        "Choose the platform the editor changes",
    ),
    Action(
        "edit-platform-host",
        "platforms",
        "edit_field('host')",
        ("h",),
        "Host",
        "Edit the platform's host",
        "Put the cursor in the host field (Enter applies, Esc leaves it)",
    ),
    Action(
        "edit-platform-port",
        "platforms",
        "edit_field('port')",
        ("p",),
        "Port",
        "Edit the platform's port",
        "Put the cursor in the port field (Enter applies, Esc leaves it)",
    ),
    Action(
        "apply-platform",
        "platforms",
        "apply",
        ("enter",),
        "Apply",
        "Apply the edit",
        "Same as a legacy 100 N Port AddIP line",
        show=False,
    ),
    Action(
        "go-joints",
        "move",
        "go_joints",
        ("j",),
        "Go joints",
        "Go joints",
        "Move to the joint form's angles (deg) in the given duration",
    ),
    Action(
        "go-cartesian",
        "move",
        "go_cartesian",
        ("l",),
        "Go Cartesian",
        "Go Cartesian",
        "Move the tool to the Cartesian form's pose (mm, deg)",
    ),
    Action(
        "preset-ready",
        "move",
        "preset_ready",
        ("h",),
        "READY",
        "READY preset",
        "Fill the joint form with READY (the arm straight up)",
    ),
    Action(
        "preset-current",
        "move",
        "preset_current",
        ("n",),
        "Current",
        "Current pose preset",
        "Fill both forms with where the arm is now",
    ),
    Action(
        "calibrate",
        "recording",
        "calibrate",
        ("k",),
        "Calibrate",
        "Calibrate a tracker from this recording",
        "Register the tracker to the robot from the active (stopped first) or last recording",
    ),
    Action(
        "reload-scene",
        "arm",
        "reload_scene",
        ("l",),
        "Reload scene",
        "Reload the scene from the configuration file",
        "Read [scene] again (kept if invalid, or while a move order runs; the reason is shown)",
    ),
    Action(
        "log-filter",
        "log",
        "edit_filter",
        ("f",),
        "Filter",
        "Filter",
        "Type text the log lines must contain",
    ),
    Action(
        "log-level",
        "log",
        "cycle_level",
        ("v",),
        "Level",
        "Cycle the level",
        "Minimum level shown: all, info, warning, error",
    ),
)
ACTION_BY_ID: dict[str, Action] = {a.id: a for a in ACTIONS}

#: The actions that change the cell: a read-only console greys them in its key bar (they
#: still answer "refused: read-only" when pressed, so an observer learns why nothing moved).
CHANGES_THE_CELL: frozenset[str] = frozenset(
    a.id
    for a in ACTIONS
    if a.id.startswith(("toggle-", "edit-"))
    or a.id
    in {
        "clutch",
        "stop",
        "clear-holds",
        "record",
        "choose-site",
        "apply-platform",
        "go-joints",
        "go-cartesian",
        "calibrate",
        "reload-scene",
    }
)


def bindings_for(scope: str) -> list[Binding]:
    """The ``BINDINGS`` of the app (:data:`GLOBAL`) or of one panel (its id)."""
    return [b for a in ACTIONS if a.scope == scope for b in a.bindings()]


def hint(action_id: str) -> str:
    """The shown key of an action, for labels and messages: ``hint("stop")`` is ``F9``."""
    return ACTION_BY_ID[action_id].key_hint


def hints(action_id: str) -> str:
    """``F10 (or x)``: an action's shown key and its alternatives, for messages."""
    action = ACTION_BY_ID[action_id]
    others = [key_label(k) for k in action.keys[1:]]
    return f"{action.key_hint} (or {', '.join(others)})" if others else action.key_hint


def app_action(action_id: str) -> str:
    """A global action as a Textual action string any widget can run (``app.stop``): how a
    panel's button asks for a global action without knowing the app."""
    action = ACTION_BY_ID[action_id]
    if action.scope != GLOBAL:
        raise ValueError(f"{action_id} is a {action.scope} panel action, not a global one")
    return f"app.{action.action}"
