"""``rx90tui serve``: read-only consoles in a browser, behind a secret URL (issue 18).

`textual-serve <https://github.com/Textualize/textual-serve>`_ runs one console process per
browser tab and relays its screen over a WebSocket. On its own it serves anyone who can open
the port, and any web page the operator's browser shows could open that WebSocket. This
module keeps its relay and adds what a cell needs around it:

- **a token per serve**: every page, file and WebSocket lives under ``/<token>/``; a request
  without it gets 403 before anything is served (a random 32-character URL-safe secret from
  :mod:`secrets`, compared in constant time);
- **the Origin checked**: a WebSocket handshake must come from a page of the served host
  (``Origin: http://HOST:PORT``); browsers always send ``Origin`` on a WebSocket, so a page of
  another site (``http://evil.example``) gets 403 — the same-origin rule a WebSocket server
  has to apply itself (RFC 6455 §10.2);
- **a limit of viewers** (``--max-viewers``): a tab beyond it gets 503 and no process;
- **each viewer its own console**: ``rx90tui attach --read-only --name "web viewer N (ADDR)"``
  at the observers' CPU priority, in a session of its own; it ends when its tab goes (asked to
  quit, then killed after :data:`QUIT_GRACE_S`), all of them end when ``serve`` ends, and the
  kernel kills them if ``serve`` dies (``PR_SET_PDEATHSIG``).

The consoles are observers of the daemon's control socket (``[control] max_observers``): the
daemon counts them apart from read-write consoles, so viewers never take an operator's slot.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import hmac
import ipaddress
import json
import logging
import os
import secrets
import signal
import sys
from typing import Any

import aiohttp_jinja2
import jinja2
from aiohttp import WSMsgType, web
from textual_serve.app_service import AppService
from textual_serve.server import Server, to_int

log = logging.getLogger("rx90tui.serve")

#: Seconds a viewer's console has to quit after its tab went, before it is killed.
QUIT_GRACE_S = 2.0
#: The default of ``rx90tui serve --max-viewers``.
MAX_VIEWERS = 4

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
_LIBC = ctypes.CDLL(None, use_errno=True) if sys.platform.startswith("linux") else None


def _die_with_parent() -> None:
    """In the child, before exec: the kernel sends SIGKILL when ``serve`` dies (prctl(2))."""
    if _LIBC is not None:
        _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def same_host_origins(host: str, port: int) -> frozenset[str]:
    """The ``Origin`` values of pages served from ``host:port``: the URL printed, and its
    other loopback name where it is a loopback address (a browser may say either)."""
    origins = {f"http://{host}:{port}"}
    with contextlib.suppress(ValueError):
        if host == "localhost" or ipaddress.ip_address(host).is_loopback:
            origins |= {f"http://localhost:{port}", f"http://127.0.0.1:{port}"}
    return frozenset(origins)


class ViewerConsole(AppService):
    """One tab's console process: started with ``argv`` (no shell) in a session of its own,
    so that it and anything it starts can be ended together."""

    def __init__(self, argv: list[str], **kw: Any) -> None:
        super().__init__(" ".join(argv), **kw)
        self.argv = argv

    @property
    def pid(self) -> int | None:
        return self._process.pid if self._process is not None else None

    async def _open_app_process(self, width: int = 80, height: int = 24) -> Any:
        self._process = process = await asyncio.create_subprocess_exec(
            *self.argv,
            stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE,
            env=self._build_environment(width=width, height=height),
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
        assert process.stdin is not None
        self._stdin = process.stdin
        return process

    async def end(self) -> None:
        """Ask the console to quit; kill its session if it has not within the grace time."""
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self.stop(), QUIT_GRACE_S)
        process = self._process
        if process is None:
            return
        if process.returncode is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
        with contextlib.suppress(Exception):
            await asyncio.wait_for(process.wait(), QUIT_GRACE_S)
        if self._task is not None:  # its relay ends with the process's output
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None


class ViewerServer(Server):
    """textual-serve's server with the token, the Origin check, the viewer limit and viewer
    consoles that end with their tab (see the module docstring).

    ``argv`` is the console's command line, without ``--name`` (added per viewer).
    """

    def __init__(
        self,
        argv: list[str],
        *,
        host: str,
        port: int,
        max_viewers: int = MAX_VIEWERS,
        title: str = "rx90tui (read-only)",
        token: str | None = None,
    ) -> None:
        super().__init__(" ".join(argv), host=host, port=port, title=title)
        self.argv = argv
        self.max_viewers = max_viewers
        self.token = token or secrets.token_urlsafe(24)
        self.origins = same_host_origins(host, port)
        #: The viewers connected now, by number (None while one is being set up).
        self.viewers: dict[int, tuple[web.WebSocketResponse, ViewerConsole] | None] = {}
        self.refused = 0
        self._numbered = 0

    @property
    def url(self) -> str:
        """The address to open: the served host, and the token."""
        return f"{self.public_url}/{self.token}/"

    def initialize_logging(self) -> None:
        """The command set rx90tui's logging up already; textual-serve's own is not used.
        aiohttp's access log is silenced: each of its lines would carry the token."""
        logging.getLogger("aiohttp.access").setLevel(logging.WARNING)

    async def on_startup(self, app: web.Application) -> None:
        log.info(
            "serving read-only consoles at %s (at most %d viewers)",
            self.public_url,
            self.max_viewers,
        )

    async def on_shutdown(self, app: web.Application) -> None:
        """``serve`` ends: every viewer's console ends, every tab is closed."""
        ending = [entry for entry in self.viewers.values() if entry is not None]
        await asyncio.gather(*(console.end() for _ws, console in ending), return_exceptions=True)
        for websocket, _console in ending:
            with contextlib.suppress(Exception):
                await websocket.close()
        if ending:
            log.info("serve stopping: %d viewer console(s) ended", len(ending))

    async def _make_app(self) -> web.Application:
        app = web.Application(middlewares=[self._guard])
        aiohttp_jinja2.setup(app, loader=jinja2.FileSystemLoader(self.templates_path))
        base = f"/{self.token}"
        app.add_routes(
            [
                web.get(f"{base}/", self.handle_index, name="index"),
                web.get(f"{base}/ws", self.handle_websocket, name="websocket"),
                web.get(base + "/download/{key}", self.handle_download, name="download"),
                web.static(f"{base}/static", self.statics_path, name="static"),
            ]
        )
        app.on_startup.append(self.on_startup)
        app.on_shutdown.append(self.on_shutdown)
        return app

    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        """403 for a request without the token, or a WebSocket from another site's page."""
        who = request.remote or "?"
        first = request.path.lstrip("/").split("/", 1)[0]
        if not hmac.compare_digest(first.encode(), self.token.encode()):
            return self._forbid(
                who, "without the token", "this address needs the URL rx90tui serve printed"
            )
        websocket = request.headers.get("Upgrade", "").lower() == "websocket"
        origin = request.headers.get("Origin")
        if (websocket or origin is not None) and origin not in self.origins:
            shown = repr(origin[:80]) if origin is not None else "none"
            return self._forbid(who, f"from origin {shown}", "a page of another site")
        return await handler(request)

    def _forbid(self, who: str, what: str, text: str) -> web.Response:
        self.refused += 1
        log.warning("refused a request from %s %s (403)", who, what)
        return web.Response(status=403, text=f"403 Forbidden: {text}\n")

    async def handle_websocket(self, request: web.Request) -> web.StreamResponse:
        """One tab: its own read-only console, relayed until the tab or ``serve`` goes."""
        who = request.remote or "?"
        if len(self.viewers) >= self.max_viewers:
            self.refused += 1
            why = f"limit of {self.max_viewers} viewers (rx90tui serve --max-viewers)"
            log.warning("refused a viewer from %s: %s", who, why)
            return web.Response(status=503, text=f"503 {why}\n")
        self._numbered += 1
        number = self._numbered
        self.viewers[number] = None  # the slot is taken before anything is awaited
        websocket = web.WebSocketResponse(heartbeat=15)
        width = to_int(request.query.get("width", "80"), 80)
        height = to_int(request.query.get("height", "24"), 24)
        console = ViewerConsole(
            [*self.argv, "--name", f"web viewer {number} ({who})"],
            write_bytes=websocket.send_bytes,
            write_str=websocket.send_str,
            close=websocket.close,
            download_manager=self.download_manager,
        )
        try:
            await websocket.prepare(request)
            self.viewers[number] = (websocket, console)
            await console.start(width, height)
            log.info("viewer %d from %s: console pid %s", number, who, console.pid)
            await self._process_messages(websocket, console)
        except (asyncio.CancelledError, ConnectionError):
            pass
        finally:
            await console.end()
            self.viewers.pop(number, None)
            log.info("viewer %d from %s left: its console ended", number, who)
        return websocket

    async def _process_messages(
        self, websocket: web.WebSocketResponse, app_service: AppService
    ) -> None:
        """The tab's keys, size and focus to its console; a message that is not of that form
        is logged and skipped (textual-serve's own loop stops on it with a traceback)."""
        async for message in websocket:
            if message.type != WSMsgType.TEXT:
                continue
            try:
                envelope = json.loads(message.data)
                kind, data = envelope[0], envelope[1]
                if kind == "stdin":
                    await app_service.send_bytes(str(data).encode("utf-8"))
                elif kind == "resize":
                    await app_service.set_terminal_size(int(data["width"]), int(data["height"]))
                elif kind == "ping":
                    await websocket.send_json(["pong", data])
                elif kind == "blur":
                    await app_service.blur()
                elif kind == "focus":
                    await app_service.focus()
            except (ValueError, TypeError, KeyError, IndexError, RecursionError) as exc:
                log.warning(
                    "a viewer sent a message that is not textual-serve's: %s", str(exc)[:80]
                )
