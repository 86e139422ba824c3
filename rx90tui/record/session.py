"""``rx90tui session info|export|plot``: what a recorded session holds, for people and tools.

- :func:`summarize` / :func:`format_summary`: duration, counts by event kind, the parameter
  timeline (initial values from the header, then every change with its source), platform
  changes, move outcomes, rejected lines, safety events and holds, recorder overflows. A
  stretch of repeated safety events (a hold set and cleared again and again) is one line per
  event with its count and its first and last time (:func:`collapse_repeats`).
- :func:`export_csv`: one row per ``joints`` or ``sample`` event — commanded and measured joint
  angles (radians, the configured joint convention, SPEC §6) and the master-site pose (metres,
  radians, the site's frame) as columns; the cells of the other kind are empty.
- :func:`plot_session` (in :mod:`rx90tui.record.plot`): joints versus time, SVG or PNG.

All times in the output are seconds since the recording started (the header's ``t``).
"""

from __future__ import annotations

import csv
import datetime as dt
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from rx90tui.core.events import (
    Event,
    HoldChanged,
    JointsSampled,
    LineRejected,
    MoveReported,
    ParamChanged,
    PlatformChanged,
    RecorderReported,
    SafetyActed,
    SampleReceived,
)
from rx90tui.protocols.ihm_param import PARAM_NAMES
from rx90tui.record.format import Problem, SessionReader

#: The longest cycle of safety events collapsed as a repeat (a hold set then cleared is 2; a
#: safety event, its hold set and cleared is 3).
REPEAT_CYCLE_MAX = 4


@dataclass(frozen=True)
class Repeated:
    """A safety line of ``session info``: ``what`` happened ``count`` times in a row (or in a
    repeating cycle with its neighbours), first at ``first_t`` and last at ``last_t`` (seconds
    since the recording started)."""

    first_t: float
    last_t: float
    source: str
    what: str
    count: int = 1


def collapse_repeats(entries: list[tuple[float, str, str]]) -> list[Repeated]:
    """Collapse consecutive repeats of the same (source, description) — or of the same short
    cycle of them, at most :data:`REPEAT_CYCLE_MAX` long — into one :class:`Repeated` each.

    ``entries``: (time s, source, description) in time order. Of the cycles that repeat at a
    position, the one covering the most entries wins (the shortest, among equals).
    """
    keys = [(source, what) for _, source, what in entries]
    out: list[Repeated] = []
    i, n = 0, len(entries)
    while i < n:
        period, reps = 1, 1
        for p in range(1, REPEAT_CYCLE_MAX + 1):
            block = keys[i : i + p]
            if len(block) < p:
                break
            r = 1
            while keys[i + r * p : i + (r + 1) * p] == block:
                r += 1
            if r > 1 and r * p > period * reps:
                period, reps = p, r
        for j in range(period):
            first = entries[i + j]
            last = entries[i + j + (reps - 1) * period]
            out.append(Repeated(first[0], last[0], first[1], first[2], reps))
        i += period * reps
    return out


@dataclass
class SessionSummary:
    """The answers ``session info`` gives; times in seconds since the recording started."""

    path: Path
    parts: list[Path]
    header: dict[str, Any]
    start_t: float
    start_wall: float
    last_t: float
    counts: Counter[str] = field(default_factory=Counter)
    initial_params: dict[str, Any] = field(default_factory=dict)
    param_changes: list[tuple[float, str, str, Any, Any]] = field(default_factory=list)
    platform_changes: list[tuple[float, str, str]] = field(default_factory=list)
    safety: list[tuple[float, str, str]] = field(default_factory=list)
    moves: Counter[str] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)
    dropped: int = 0
    problems: list[Problem] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return max(0.0, self.last_t - self.start_t)

    @property
    def events(self) -> int:
        return sum(self.counts.values())


def summarize(path: str | Path) -> SessionSummary:
    """Read a session once and gather its summary (see :class:`SessionSummary`)."""
    reader = SessionReader(path)
    header = reader.header
    start_t = reader.start_t
    summary = SessionSummary(
        path=Path(path),
        parts=reader.parts,
        header=header,
        start_t=start_t,
        start_wall=float(header.get("wall", 0.0)),
        last_t=start_t,
    )
    fields = header.get("initial", {}).get("fields") or header.get("config", {}).get("params", {})
    summary.initial_params = {name: fields[name] for name in PARAM_NAMES if name in fields}
    for event in reader:
        summary.counts[event.kind] += 1
        summary.last_t = max(summary.last_t, event.t)
        t = event.t - start_t
        match event.payload:
            case ParamChanged(name, old, new):
                summary.param_changes.append((t, event.source, name, old, new))
            case PlatformChanged(number=number, name=name, host=host, port=port):
                summary.platform_changes.append(
                    (t, event.source, f"{number} ({name}) -> {host}:{port}")
                )
            case HoldChanged(name=name, hold_kind=kind, reason=reason, active=active):
                what = "set" if active else "cleared"
                summary.safety.append((t, event.source, f"hold {name} ({kind}) {what}: {reason}"))
            case SafetyActed(name, detail):
                summary.safety.append((t, event.source, f"safety {name}: {detail}"))
            case MoveReported(outcome=outcome):
                summary.moves[str(outcome)] += 1
            case LineRejected(protocol=protocol):
                summary.rejected[str(protocol)] += 1
            case RecorderReported(event="overflow", dropped=dropped):
                summary.dropped = max(summary.dropped, sum((dropped or {}).values()))
    summary.problems = reader.problems
    return summary


def format_summary(summary: SessionSummary) -> str:
    """The ``session info`` text."""
    header = summary.header
    started = dt.datetime.fromtimestamp(summary.start_wall).astimezone()
    lines = [
        f"session {summary.path}",
        f"  recorded by rx90tui {header.get('rx90tui_version')} (format {header.get('format')} "
        f"v{header.get('version')}), started {started.isoformat(timespec='seconds')}",
        f"  files: {', '.join(str(p) for p in summary.parts)}",
        f"  duration: {summary.duration_s:.3f} s, {summary.events} events",
        "",
        "events by kind:",
    ]
    lines += [f"  {kind:<11} {count}" for kind, count in sorted(summary.counts.items())]
    if summary.dropped:
        lines.append(
            f"  (the recording queue overflowed: {summary.dropped} samples/telemetry decimated)"
        )
    lines += ["", "parameters at start:"]
    lines.append(
        "  " + " ".join(f"{name}={value}" for name, value in summary.initial_params.items())
    )
    lines += ["", "parameter timeline:"]
    lines += [
        f"  {t:10.3f} s  {name} {old} -> {new}  ({source})"
        for t, source, name, old, new in summary.param_changes
    ] or ["  (no change)"]
    if summary.platform_changes:
        lines += ["", "platform changes:"]
        lines += [
            f"  {t:10.3f} s  {what}  ({source})" for t, source, what in summary.platform_changes
        ]
    if summary.moves:
        lines += [
            "",
            "move orders: " + ", ".join(f"{k} {v}" for k, v in sorted(summary.moves.items())),
        ]
    if summary.rejected:
        lines += [
            "",
            "rejected lines: " + ", ".join(f"{k} {v}" for k, v in sorted(summary.rejected.items())),
        ]
    lines += ["", "safety events:"]
    lines += [_safety_line(r) for r in collapse_repeats(summary.safety)] or ["  (none)"]
    if summary.problems:
        lines += ["", "damaged lines skipped:"]
        lines += [f"  {problem}" for problem in summary.problems]
    return "\n".join(lines) + "\n"


def _safety_line(r: Repeated) -> str:
    line = f"  {r.first_t:10.3f} s  {r.what}  ({r.source})"
    if r.count > 1:
        line += f"  {r.count} times, last at {r.last_t:.3f} s"
    return line


# -- CSV export ----------------------------------------------------------------------------------
JOINT_COLUMNS = [f"commanded_q{i}_rad" for i in range(1, 7)] + [
    f"measured_q{i}_rad" for i in range(1, 7)
]
POSE_COLUMNS = ["site", "site_time_s", "x_m", "y_m", "z_m", "phi_rad", "theta_rad", "psi_rad"]
CSV_COLUMNS = ["t_s", "wall_s", "kind", *JOINT_COLUMNS, *POSE_COLUMNS]


def _number(value: Any) -> str:
    """A cell: ``repr`` of a float (it reads back exactly), empty for a missing value."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, int | float):
        return repr(value)
    return str(value)


def csv_row(event: Event, start_t: float) -> list[str] | None:
    """The CSV row of a ``joints`` or ``sample`` event (None for any other kind)."""
    row = {"t_s": repr(event.t - start_t), "wall_s": repr(event.wall), "kind": event.kind}
    match event.payload:
        case JointsSampled(commanded_rad=commanded, measured_rad=measured):
            for prefix, q in (("commanded", commanded), ("measured", measured)):
                for i in range(6):
                    row[f"{prefix}_q{i + 1}_rad"] = _number(q[i] if i < len(q) else None)
        case SampleReceived(site=site, values=values):
            row["site"] = _number(site)
            for i, name in enumerate(POSE_COLUMNS[1:]):
                row[name] = _number(values[i] if i < len(values) else None)
        case _:
            return None
    return [row.get(column, "") for column in CSV_COLUMNS]


def export_csv(path: str | Path, out: TextIO) -> tuple[int, list[Problem]]:
    """Write the joints and poses of session ``path`` to ``out`` as CSV; (rows, problems)."""
    reader = SessionReader(path)
    start_t = reader.start_t
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    rows = 0
    for event in reader:
        row = csv_row(event, start_t)
        if row is not None:
            writer.writerow(row)
            rows += 1
    return rows, reader.problems


__all__ = [
    "CSV_COLUMNS",
    "JOINT_COLUMNS",
    "POSE_COLUMNS",
    "REPEAT_CYCLE_MAX",
    "Repeated",
    "SessionSummary",
    "collapse_repeats",
    "csv_row",
    "export_csv",
    "format_summary",
    "summarize",
]
