"""Status panel: the eight states, teleoperation, the holds, the clients, rejected lines."""

from __future__ import annotations

from rich.text import Text
from textual.app import ComposeResult
from textual.widgets import Static

from rx90tui.console.actions import hints
from rx90tui.console.bridge import Snapshot
from rx90tui.console.format import site_silence, state_glyph
from rx90tui.console.panels.base import Panel
from rx90tui.protocols.ihm_param import SITE_NAMES, STATE_NAMES

#: Teleoperation statuses that mean the arm is held, and their colour.
TELEOP_STYLES = {
    "engaged": "bold green",
    "waiting": "yellow",
    "suspended": "yellow",
    "holding": "bold red",
    "joint_bound": "bold yellow",
    "slowed": "yellow",
    "halted": "bold red",
    "idle": "dim",
}


def states_text(snap: Snapshot, columns: int) -> Text:
    """The eight states as indicators, ``columns`` to a line."""
    text = Text()
    for i, name in enumerate(STATE_NAMES):
        glyph, style = state_glyph(snap.fields[name])
        text.append(f"{name:<16}", style="bold")
        text.append(f"{glyph:<9}", style=style)
        text.append("\n" if (i + 1) % columns == 0 else "  ")
    return text


def engagement_advice(status: str, detail: str) -> str | None:
    """What the operator can do about a refused engagement (None: nothing to advise).

    Teleoperation refuses to engage from a singular pose (SPEC: the arm must be able to
    follow in every direction); the way out is to select the IHM as the master site, move
    the arm away with a move order, then select the tracker again.
    """
    if status != "holding" or "engagement refused" not in detail:
        return None
    away = "move away from the singularity (Move panel, 4: e.g. bend J5 by 10°)"
    what = away if "singular" in detail else "move the arm to a pose it can follow from"
    return f"select the IHM (m then 3), {what}, then select the tracker again"


def teleop_text(snap: Snapshot) -> Text:
    t = snap.teleop
    text = Text("teleoperation ")
    text.append(t.status, style=TELEOP_STYLES.get(t.status, ""))
    if t.detail:
        text.append(f" — {t.detail}")
    advice = engagement_advice(t.status, t.detail)
    if advice:
        text.append(f"\nwhat to do: {advice}", style="bold")
    site = int(snap.fields["SiteM"])
    text.append(f"\nmaster site {site} {SITE_NAMES.get(site, '?')}; site lines {snap.site_lines}")
    silent = site_silence(snap)  # the age is live on Platforms; here once it is a silence
    if silent is not None:
        text.append(f"; {silent}", style="bold yellow")
    text.append(f"; moves: {'refused — ' + snap.move_refusal if snap.move_refusal else 'accepted'}")
    return text


def holds_text(snap: Snapshot) -> Text:
    if not snap.holds:
        return Text("holds: none", style="green")
    text = Text("holds:\n", style="bold")
    for h in snap.holds:
        style = "bold white on red" if h.kind == "latched" else "bold yellow"
        text.append(f" {h.kind.upper():<9} {h.name} ", style=style)
        text.append(f" {h.reason} (by {h.source})\n")
    if any(h.kind == "latched" for h in snap.holds):
        text.append(f" clear latched holds with {hints('clear-holds')}", style="italic")
    return text


def clients_text(snap: Snapshot) -> Text:
    text = Text()
    text.append(
        f"IHM on :{snap.ihm_port or '-'}  DREAMS on :{snap.dreams_port or '-'}  ", style="bold"
    )
    text.append(f"telemetry lines {snap.telemetry_lines}\n")
    if not snap.clients:
        text.append("clients: none\n", style="dim")
    for c in sorted(snap.clients, key=lambda c: (c.role, c.peer)):
        text.append(f" {c.role.upper():<7}{c.peer}\n")
    rejected = ", ".join(f"{k} {v}" for k, v in sorted(snap.rejected.items())) or "none"
    text.append(f"rejected lines: {rejected}")
    return text


class StatusPanel(Panel):
    """Read-only: what the daemon is doing now."""

    def compose(self) -> ComposeResult:
        yield Static("", id="status-states")
        yield Static("", id="status-teleop", classes="message")
        yield Static("", id="status-holds", classes="message")
        yield Static("", id="status-clients", classes="message")

    def update_view(self, snap: Snapshot) -> None:
        # Counters (site lines, telemetry lines) move all the time: redrawn once a second,
        # everything else when the state changed.
        second = int(snap.taken_wall)
        if snap.version == self.last_version and self._shown.get("_second") == second:
            return
        self.last_version = snap.version
        self._shown["_second"] = second
        columns = 4 if self.size.width >= 4 * 27 else 2
        self.show("status-states", states_text(snap, columns))
        self.show("status-teleop", teleop_text(snap))
        self.show("status-holds", holds_text(snap))
        self.show("status-clients", clients_text(snap))
