"""What every command shares: ``--config``/``-v``/``--log`` arguments, logging, the configuration."""

from __future__ import annotations

import argparse
import atexit
import inspect
import logging
import logging.handlers
import math
import queue
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

from rx90tui.config import Config, load_config
from rx90tui.errors import ConfigError

#: The master sites a stand-in or a replay may stand for, by command-line name (SPEC §2.2).
SITE_NUMBERS = {"opto": 0, "fob": 1, "souris": 2}

LOG_FORMAT = "%(asctime)s %(levelname)-7s %(name)s: %(message)s"


def add_common_args(
    p: argparse.ArgumentParser, *, top: bool = False, log_file: bool = False
) -> None:
    """``--config FILE`` and ``-v`` (and ``--log FILE`` where a command runs for long).

    On a subcommand the defaults are SUPPRESS: a value given before the subcommand
    (``rx90tui --config F daemon``) must not be overwritten by the subcommand's default.
    """
    default = None if top else argparse.SUPPRESS
    p.add_argument(
        "--config",
        metavar="FILE",
        default=default,
        help="TOML configuration file (default: built-in loopback defaults)",
    )
    p.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        default=False if top else argparse.SUPPRESS,
        help="log debug messages",
    )
    if log_file:
        p.add_argument(
            "--log",
            metavar="FILE",
            default=default,
            help="also write the log to FILE, rotated (default: [daemon] log_file, else none)",
        )


def port_arg(text: str) -> int:
    """An argparse type for every ``--port``: 0..65535 (0: any free port, for a listener),
    refused with argparse's one-line message otherwise (never a traceback from ``bind``)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0..65535, got {port}")
    return port


def subcommand(
    sub: argparse._SubParsersAction,
    func: Callable[[argparse.Namespace], int],
    help: str | None = None,
    description: str | None = None,
    *,
    log_file: bool = False,
) -> argparse.ArgumentParser:
    """The subcommand ``func`` runs, with the options every command takes
    (:func:`add_common_args`), named after it (``cmd_vplus_sim``: ``vplus-sim``). What it does
    is said once, in ``func``'s docstring: its first paragraph is the help line (unless
    ``help`` is given), the rest the description (unless ``description`` is)."""
    summary, _, rest = (inspect.getdoc(func) or "").partition("\n\n")
    if help is None:
        help = summary[:1].lower() + summary[1:].rstrip(".")
    elif not rest:
        rest = summary
    name = func.__name__.removeprefix("cmd_").replace("_", "-")
    p = sub.add_parser(name, help=help, description=description or rest or None)
    add_common_args(p, log_file=log_file)
    p.set_defaults(func=func)
    return p


def listen_args(
    p: argparse.ArgumentParser, port_help: str, *, port: int | None = None, required: bool = False
) -> None:
    """``--host`` (default 127.0.0.1: nothing outside this machine can connect) and ``--port``
    of a command that serves on a TCP port."""
    p.add_argument(
        "--host",
        default="127.0.0.1",
        metavar="H",
        help="address to listen on (default 127.0.0.1, loopback: nothing outside this machine "
        "can connect)",
    )
    p.add_argument(
        "--port", type=port_arg, default=port, required=required, metavar="P", help=port_help
    )


def number_arg(
    kind: Callable[[str], float] = float,
    *,
    above: float | None = None,
    lo: float | None = None,
    hi: float | None = None,
    unit: str = "",
) -> Callable[[str], float]:
    """An argparse type for a finite number, above ``above`` (or at least ``lo``) and at most
    ``hi``: argparse's one-line message names the allowed range otherwise."""
    low = f"({above:g}" if above is not None else f"[{lo:g}" if lo is not None else "(-inf"
    interval = f"{low}, {hi:g}]" if hi is not None else f"{low}, inf)"

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
        if (
            (above is not None and value <= above)
            or (lo is not None and value < lo)
            or (hi is not None and value > hi)
        ):
            raise argparse.ArgumentTypeError(f"must be within {interval}{unit}, got {text}")
        return value

    return parse


def load(args: argparse.Namespace) -> Config:
    """The configuration named by ``--config`` (built-in defaults without one)."""
    return load_config(getattr(args, "config", None))


def setup_logging(
    verbose: bool,
    stream: TextIO | None = None,
    *,
    log_file: str | Path | None = None,
    max_bytes: int = 10_000_000,
    backups: int = 5,
) -> None:
    """Log to ``stream`` (stderr), and to ``log_file`` if given, rotated at ``max_bytes``
    with ``backups`` old files kept (``FILE.1`` … the standard library's rotation).

    Raises :class:`ConfigError` naming the file if it cannot be opened.
    """
    level = logging.DEBUG if verbose else logging.INFO
    handlers: list[logging.Handler] = [logging.StreamHandler(stream or sys.stderr)]
    if log_file is not None:
        handlers.append(rotating_file_handler(log_file, max_bytes, backups))
    formatter = logging.Formatter(LOG_FORMAT)
    for handler in handlers:
        handler.setFormatter(formatter)
    logging.basicConfig(level=level, handlers=[off_the_loop(handlers)], force=True)


def off_the_loop(handlers: list[logging.Handler]) -> logging.Handler:
    """One handler that only queues each record; a thread of its own writes them to
    ``handlers`` (stderr, the log file and its rotation), so that a log line never makes the
    daemon's loop wait for a pipe or the disk (issue 21). The thread drains the queue at exit."""
    records: queue.SimpleQueue[logging.LogRecord] = queue.SimpleQueue()
    listener = logging.handlers.QueueListener(records, *handlers, respect_handler_level=True)
    listener.start()
    atexit.register(listener.stop)
    handler = logging.handlers.QueueHandler(records)
    handler.setFormatter(logging.Formatter("%(message)s"))  # the writers add time and name
    return handler


def rotating_file_handler(
    log_file: str | Path, max_bytes: int, backups: int
) -> logging.handlers.RotatingFileHandler:
    """The log file's handler (standard library rotation: ``FILE.1`` … ``FILE.<backups>``);
    raises :class:`ConfigError` naming the file if it cannot be opened."""
    try:
        handler = logging.handlers.RotatingFileHandler(
            log_file, maxBytes=max_bytes, backupCount=backups, encoding="utf-8"
        )
    except OSError as exc:
        raise ConfigError(
            "log file", f"cannot open the log file {log_file}: {exc.strerror or exc}"
        ) from exc
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    return handler


def log_to_file_only(args: argparse.Namespace, config: Config) -> str | None:
    """For the console (which owns the terminal): ``--log FILE`` / ``[daemon] log_file`` as
    the only extra log output. Returns the file (None: none)."""
    log_file = getattr(args, "log", None) or config.daemon.log_file or None
    if log_file:
        handler = rotating_file_handler(
            log_file, config.daemon.log_max_bytes, config.daemon.log_backups
        )
        logger = logging.getLogger("rx90tui")
        logger.addHandler(off_the_loop([handler]))
        if logger.getEffectiveLevel() > logging.INFO:
            logger.setLevel(logging.INFO)
    return log_file


def setup_logging_for(args: argparse.Namespace, config: Config) -> str | None:
    """Logging for a long-running command: stderr, plus ``--log FILE`` or else the
    configuration's ``[daemon] log_file``, rotated as ``[daemon]`` says. Returns the file."""
    log_file = getattr(args, "log", None) or config.daemon.log_file or None
    setup_logging(
        getattr(args, "verbose", False),
        log_file=log_file,
        max_bytes=config.daemon.log_max_bytes,
        backups=config.daemon.log_backups,
    )
    return log_file
