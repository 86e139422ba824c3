"""The shape of the imports: the daemon core never imports Textual, nothing imports "up" the
layering, and no two modules import each other (directly or round a longer circle).

Every module of the package is found by walking it (``pkgutil``, without importing anything),
so a new module is checked the day it is added: it cannot pull Textual into the daemon, or
reach up to a front end, unnoticed.
"""

from __future__ import annotations

import ast
import functools
import pkgutil
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import rx90tui

PACKAGE_DIR = Path(rx90tui.__file__).resolve().parent

#: The only modules allowed to import Textual: the console, a front end like any other.
TEXTUAL_ALLOWED = ("rx90tui.console",)
#: Modules never imported by a check: ``python -m rx90tui`` runs the program when imported.
NOT_IMPORTED = ("rx90tui.__main__",)

#: The floors, lowest first. A module may import its own floor and the floors below it.
#: Above the services sits the assembly, itself three floors (config → daemon → runtime):
#: the configuration reads every service's settings, the daemon runs the services on that
#: configuration, and the runtime hosts the daemon with the front ends that serve it (the
#: control socket), so a front end sits between the daemon and the runtime. The console,
#: which may host a runtime, and the commands are on top.
LAYERS = (
    "base",
    "codecs",
    "state",
    "services",
    "config",
    "daemon",
    "front ends",
    "runtime",
    "console",
    "commands",
)
#: The allowed edges, spelled out: layer -> the layers its modules may import.
ALLOWED: dict[str, set[str]] = {layer: set(LAYERS[: i + 1]) for i, layer in enumerate(LAYERS)}
#: Where each module sits: the longest matching prefix wins (``rx90tui`` itself only exactly).
LAYER_OF: dict[str, str] = {
    "rx90tui": "base",  # the package root: __version__
    "rx90tui.errors": "base",
    "rx90tui.clock": "base",
    "rx90tui.tasks": "base",  # the one way to start a background task (kept, named, logged)
    "rx90tui.workers": "base",  # the one device thread: bounded, guarded hand-off; OS errors in words
    "rx90tui.settings_util": "base",
    "rx90tui.protocols": "codecs",  # pure parse / format of the wire lines
    "rx90tui.core": "state",  # platforms, holds, the shared state, events
    "rx90tui.net": "services",
    "rx90tui.arm": "services",
    "rx90tui.teleop": "services",
    "rx90tui.scene": "services",  # the cell's obstacles ([scene]); the arm checks them
    "rx90tui.record": "services",
    "rx90tui.sim": "services",  # the stand-ins: simulated sites, trackers and controllers
    "rx90tui.drivers": "services",  # master-site drivers: tracker in, P1 lines out
    "rx90tui.robots": "services",  # the robot backends: the simulated arm, V+ serial, stream
    # the cell on ROS 2 over DDS: like the control socket, it serves the daemon to other
    # programs (its node takes the daemon and its command facade); its settings are a
    # configuration type
    "rx90tui.ros2": "front ends",
    "rx90tui.ros2.settings": "services",
    "rx90tui.gcpolicy": "services",
    # a front end's settings are a configuration type like the services' own: config reads it
    "rx90tui.control.settings": "services",
    "rx90tui.config": "config",  # it assembles the services' own settings
    "rx90tui.daemon": "daemon",
    "rx90tui.operations": "daemon",  # the one command facade the front ends call
    "rx90tui.demo": "daemon",  # the simulated master site of --demo, on the configuration
    "rx90tui.control": "front ends",  # the local control socket attached consoles use
    "rx90tui.tools": "front ends",  # the legacy line clients (rx90tui ihm / dreams)
    # the offline calibration: reads recorded sessions, rewrites the configuration file
    "rx90tui.calibration": "front ends",
    "rx90tui.runtime": "runtime",  # the session runtime that hosts the daemon and front ends
    "rx90tui.console": "console",  # a front end that may host the runtime itself
    "rx90tui.commands": "commands",
    "rx90tui.__main__": "commands",
}
#: Known imports against the layering in code this test does not own. Each one is reported;
#: the list only ever shrinks (the test fails when an entry is gone, to keep it honest).
KNOWN_UPWARD: set[tuple[str, str]] = set()
#: Inside the console: shared pieces, then the panels, then the app that assembles them.
CONSOLE_ORDER: dict[str, int] = {"rx90tui.console.panels": 1, "rx90tui.console.app": 2}


def all_modules() -> list[str]:
    """Every module of the package, by walking its folders (nothing is imported)."""
    found = ["rx90tui"]

    def walk(path: Path, prefix: str) -> None:
        for info in pkgutil.iter_modules([str(path)]):
            name = f"{prefix}.{info.name}"
            found.append(name)
            if info.ispkg:
                walk(path / info.name, name)

    walk(PACKAGE_DIR, "rx90tui")
    return sorted(found)


def source_of(module: str) -> Path:
    relative = Path(*module.split(".")[1:])
    package = PACKAGE_DIR / relative / "__init__.py"
    return package if package.exists() else PACKAGE_DIR / relative.with_suffix(".py")


@dataclass(frozen=True)
class Import:
    """One ``rx90tui`` import: who, what, where, and whether it waits for a function call."""

    module: str
    target: str
    line: int
    lazy: bool  # inside a function body: runs only when called


def imports_of(module: str, known: set[str]) -> Iterator[Import]:
    """The ``rx90tui`` modules ``module`` imports (``from a import b`` is ``a.b`` if a module)."""
    path = source_of(module)
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST, lazy: bool) -> Iterator[Import]:
        for child in ast.iter_child_nodes(node):
            inner = lazy or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
            if isinstance(child, ast.Import):
                for alias in child.names:
                    yield Import(module, alias.name, child.lineno, lazy)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:  # relative: from the package, up level - 1
                    parts = package.split(".")
                    base = ".".join(
                        parts[: len(parts) - child.level + 1] + ([base] if base else [])
                    )
                for alias in child.names:
                    sub = f"{base}.{alias.name}"
                    yield Import(module, sub if sub in known else base, child.lineno, lazy)
            yield from visit(child, inner)

    for found in visit(tree, False):
        if found.target == "rx90tui" or found.target.startswith("rx90tui."):
            yield found


def within(module: str, packages: tuple[str, ...]) -> bool:
    """Whether ``module`` is one of ``packages`` or inside one."""
    return any(module == p or module.startswith(p + ".") for p in packages)


def layer_of(module: str) -> str | None:
    if module == "rx90tui":
        return LAYER_OF["rx90tui"]
    prefixes = [p for p in LAYER_OF if p != "rx90tui" and within(module, (p,))]
    return LAYER_OF[max(prefixes, key=len)] if prefixes else None


def console_rank(module: str) -> int:
    prefixes = [p for p in CONSOLE_ORDER if within(module, (p,))]
    return CONSOLE_ORDER[max(prefixes, key=len)] if prefixes else 0


@functools.cache
def every_import() -> tuple[Import, ...]:
    """Parsed once per process (about 2 s): three tests read it, none changes it."""
    modules = all_modules()
    known = set(modules)
    return tuple(imp for m in modules for imp in imports_of(m, known))


# -- tests ---------------------------------------------------------------------------------
def test_the_walk_finds_the_whole_package() -> None:
    """The checks below are only as good as the list of modules they run on."""
    modules = all_modules()
    for expected in ("rx90tui.daemon", "rx90tui.core.state", "rx90tui.protocols.p3_ihm"):
        assert expected in modules
    assert "rx90tui.console.panels.base" in modules and len(modules) > 50


def test_no_module_outside_the_console_imports_textual() -> None:
    """Import every module but the console's, in a fresh interpreter: Textual stays out."""
    checked = [m for m in all_modules() if not within(m, TEXTUAL_ALLOWED + NOT_IMPORTED)]
    assert "rx90tui.daemon" in checked and "rx90tui.net.ihm_server" in checked
    # A finder first on sys.meta_path sees every import of Textual and names the rx90tui
    # module whose code asked for it (the innermost rx90tui frame), then lets it proceed.
    code = (
        "import importlib, sys\n"
        "culprits = set()\n"
        "class Spy:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.partition('.')[0] == 'textual':\n"
        "            f = sys._getframe(1)\n"
        "            while f and not f.f_globals.get('__name__', '').startswith('rx90tui'):\n"
        "                f = f.f_back\n"
        "            culprits.add(f.f_globals['__name__'] if f else '?')\n"
        "        return None\n"
        "sys.meta_path.insert(0, Spy())\n"
        f"for m in {checked!r}:\n"
        "    importlib.import_module(m)\n"
        "print(' '.join(sorted(culprits)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip() == "", f"these modules import Textual: {out.stdout.strip()}"


def test_every_module_has_a_layer() -> None:
    missing = [m for m in all_modules() if layer_of(m) is None]
    assert not missing, f"give these modules a layer in LAYER_OF: {missing}"


def test_no_module_imports_one_above_it_in_the_layering() -> None:
    """codecs → state → services → config → daemon → front ends → runtime → console →
    commands: imports only point down (or across).

    Imports inside functions count too: a lazy import upward is still a dependency upward.
    """
    upward = {
        (imp.module, imp.target): imp
        for imp in every_import()
        if layer_of(imp.target) not in ALLOWED[layer_of(imp.module) or "base"]
    }
    new = [
        f"{imp.module}:{imp.line} ({layer_of(imp.module)}) imports {imp.target} "
        f"({layer_of(imp.target)})"
        for key, imp in sorted(upward.items())
        if key not in KNOWN_UPWARD
    ]
    assert not new, "imports against the layering:\n" + "\n".join(new)
    gone = KNOWN_UPWARD - upward.keys()
    assert not gone, f"fixed: remove from KNOWN_UPWARD: {sorted(gone)}"


def test_inside_the_console_panels_never_import_the_app() -> None:
    """The app assembles the panels; a panel importing the app (even for a type) is the
    circle that tied ``panels/base.py`` to ``app.py``."""
    bad = [
        f"{imp.module}:{imp.line} imports {imp.target}"
        for imp in every_import()
        if imp.module.startswith("rx90tui.console.")
        and imp.target.startswith("rx90tui.console.")
        and console_rank(imp.target) > console_rank(imp.module)
    ]
    assert not bad, "console imports pointing up:\n" + "\n".join(bad)


def test_no_import_circle() -> None:
    """No module imports itself back through others, at module level (``TYPE_CHECKING``
    blocks included: a type-only circle still ties the two modules together)."""
    graph: dict[str, set[str]] = {}
    for imp in every_import():
        if not imp.lazy and imp.target != imp.module:
            graph.setdefault(imp.module, set()).add(imp.target)
    # Tarjan's strongly connected components: any component of two or more is a circle.
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def connect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in graph.get(node, ()):
            if nxt not in index:
                connect(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            connect(node)
    assert not circles, f"import circles: {circles}"
