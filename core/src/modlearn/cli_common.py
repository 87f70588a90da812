"""What every command of the ``modlearn`` command line shares: the consoles, :func:`fail`, the one
error handler (:func:`user_errors`, :func:`error_message`), the common option types, the config
loading with its notes, and the progress of long commands on stderr (:class:`ProgressReport`).

The built-in command modules (:data:`modlearn.cli.BUILTIN_COMMANDS`) import from here, never from
:mod:`modlearn.cli`, which only assembles them: no module of the command line imports its assembler.
"""

from __future__ import annotations

import errno
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.console import Console

from modlearn.config import CONFIG_KINDS, ConfigError, load_config
from modlearn.logs import stderr_quiet
from modlearn.plugins import get_plugins

#: set to 1 to see the traceback of an unexpected error (a bug) instead of its one-line message
TRACEBACK_ENV = "MODLEARN_TRACEBACK"

out = Console()
err = Console(stderr=True)

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="override one value: dotted.key=value (validated like the file)"),
]

ExecutorOption = Annotated[str, typer.Option(help="local or ray (RAY_ADDRESS or --ray-address)")]
RayAddressOption = Annotated[str | None, typer.Option("--ray-address", help="the Ray cluster of --executor ray")]
RerunOption = Annotated[
    bool, typer.Option("--force", help="OUT holds runs of another config: set them aside and run them again")
]

OpponentOption = Annotated[
    list[str] | None,
    typer.Option("--opponent", help="this opponent policy only (repeatable; default: each of the environment's)"),
]

ExploreOption = Annotated[
    bool, typer.Option("--explore", help="act with the planners' remaining exploration (default: greedy)")
]

KindOption = Annotated[
    str | None,
    typer.Option("--kind", help=f"the kind of config: {', '.join(CONFIG_KINDS)} (default: told by its keys)"),
]


def _pydantic_message(exc: ValidationError) -> str:
    problems = [f"{'.'.join(str(k) for k in e['loc']) or '(top level)'}: {e['msg']}"
                + (f" (got {e['input']!r})" if not isinstance(e.get("input"), dict | list) else "")
                for e in exc.errors()]  # fmt: skip
    return f"invalid {exc.title}: " + "; ".join(problems)


def _os_message(exc: OSError) -> str:
    what = exc.strerror or str(exc) or type(exc).__name__
    paths = [p for p in (exc.filename, exc.filename2) if p is not None]
    return f"error: {what}: {' -> '.join(str(p) for p in paths)}" if paths else f"error: {what}"


def error_message(exc: BaseException) -> tuple[str, int]:
    """The one message and the exit code for an exception that ends a command: bad input (a config,
    an argument, a file's content) exits 2, an OS error (disk full, permissions, a missing device)
    exits 1 naming the path; anything else is a bug: one line saying where, exit 1."""
    if isinstance(exc, ConfigError):
        return str(exc), 2
    if isinstance(exc, ValidationError):  # before ValueError: pydantic's error is one
        return _pydantic_message(exc), 2
    if isinstance(exc, ValueError | LookupError):  # registry lookups are LookupErrors
        text = str(exc)
        return (text if text.startswith("error") else f"error: {text}"), 2
    if isinstance(exc, OSError):
        return _os_message(exc), 1
    last = traceback.extract_tb(exc.__traceback__)[-1:] if exc.__traceback__ else []
    where = f" at {last[0].filename}:{last[0].lineno}" if last else ""
    return (f"internal error: {type(exc).__name__}: {exc}{where} (a bug: please report it; "
            f"{TRACEBACK_ENV}=1 shows the traceback)"), 1  # fmt: skip


@contextmanager
def user_errors() -> Iterator[None]:
    """The command line's one error handler: an exception becomes :func:`error_message` on stderr
    and its exit code (typer's and click's own exits and usage errors pass through)."""
    try:
        yield
    except (typer.Exit, typer.Abort, typer.TyperException, KeyboardInterrupt, SystemExit):
        raise  # typer's exits and usage errors (bad parameters) are printed by typer, exit 2
    except Exception as exc:
        if isinstance(exc, OSError) and exc.errno == errno.EPIPE:
            raise  # a closed pipe (| head): click ends quietly
        if os.environ.get(TRACEBACK_ENV) == "1":
            raise
        message, code = error_message(exc)
        print(message, file=sys.stderr, flush=True)
        raise typer.Exit(code) from None


def fail(message: str, code: int = 2) -> None:
    """Print ``message`` to stderr and exit with ``code`` (2 = bad input)."""
    print(message, file=sys.stderr)
    raise typer.Exit(code)


def print_notes(notes: Iterable[str]) -> None:
    """The notes of config loading (what the overrides changed), one line each on stderr."""
    for note in notes:
        err.print(f"note: {note}", markup=False, soft_wrap=True)


def load_or_exit(path: Path, overrides: list[str] | None = None):  # noqa: ANN201
    """Load and validate a training config, or print the problem and exit 2; notes on what the
    overrides changed go to stderr."""
    notes: list[str] = []
    try:
        cfg = load_config(path, get_plugins().registry, overrides or [], notes)
    except ConfigError as exc:
        fail(str(exc))
    print_notes(notes)
    return cfg


def clock_text(seconds: float | None) -> str:
    """``3723.4`` -> ``1:02:03``; ``None`` (not known yet) -> ``-:--:--``."""
    if seconds is None:
        return "-:--:--"
    whole = max(0, int(round(seconds)))
    return f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}"


class ProgressReport:
    """The progress of a long command (``done`` of ``total`` units) on stderr, with the elapsed
    time and an ETA (the rate of this command's own units, so a resumed run estimates from the
    trials it runs, not from those it starts after).

    On a terminal, a rich progress bar. Anywhere else (a pipe, a log file, CI) plain lines, no bar
    and no wrapping at 80 columns: the first unit, then one line whenever ``every_n`` units
    (default: a twentieth of the total, at least 10) or ``every_s`` seconds have passed since the last line,
    and the last one. ``enabled=False`` prints nothing, nor does the root option ``-q``
    (:func:`modlearn.logs.stderr_quiet`). ``clock`` (seconds, monotonic) is
    injectable for tests; ``console`` defaults to :data:`err`.

    Use as a context manager (or :meth:`start`, :meth:`stop`); :meth:`update` sets the count,
    :meth:`advance` adds to it, each with an optional ``info`` text shown after the count.
    """

    def __init__(
        self, description: str, total: int, *, completed: int = 0, unit: str = "trials", enabled: bool = True,
        console: Console | None = None, clock: Callable[[], float] = time.monotonic, every_n: int | None = None,
        every_s: float = 10.0,
    ) -> None:  # fmt: skip
        self.description, self.total, self.unit = description, max(0, int(total)), unit
        self.enabled = enabled and not stderr_quiet()
        self.completed = self._first = min(max(int(completed), 0), self.total)
        self.console = console if console is not None else err
        self.clock, self.every_s = clock, float(every_s)
        self.every_n = max(1, int(every_n) if every_n is not None else max(10, self.total // 20))
        self.info = ""
        self._bar: Any = None
        self._task: Any = None
        self._started = False
        self._t0 = 0.0
        self._last_line: tuple[int, float] | None = None  # (count, time) of the last plain line

    # -- the figures ----------------------------------------------------------------------------
    def elapsed(self) -> float:
        return self.clock() - self._t0 if self._started else 0.0

    def eta(self) -> float | None:
        """Seconds left at this command's rate so far; None before its first unit."""
        ran = self.completed - self._first
        if ran <= 0:
            return None
        return self.elapsed() / ran * (self.total - self.completed)

    def line(self) -> str:
        """The plain progress line, as printed when stderr is not a terminal."""
        pct = 100.0 * self.completed / self.total if self.total else 100.0
        info = f"  {self.info}" if self.info else ""
        return (f"{self.description}: {self.completed}/{self.total} {self.unit} ({pct:.0f}%){info}  "
                f"elapsed {clock_text(self.elapsed())}  eta {clock_text(self.eta())}")  # fmt: skip

    # -- the life cycle -------------------------------------------------------------------------
    def start(self) -> None:
        if self._started:
            return
        self._started, self._t0 = True, self.clock()
        if self.enabled and self.console.is_terminal:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)  # fmt: skip

            self._bar = Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[info]}"), TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
                console=self.console, get_time=self.clock,
            )  # fmt: skip
            self._task = self._bar.add_task(self.description, total=self.total, completed=self.completed, info="")
            self._bar.start()

    def update(self, completed: int, info: str | None = None) -> None:
        self.start()
        self.completed = min(max(int(completed), 0), self.total)
        if info is not None:
            self.info = info
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.update(self._task, completed=self.completed, info=self.info)
            return
        now = self.clock()
        last = self._last_line
        if (last is None or self.completed >= self.total or self.completed - last[0] >= self.every_n
                or now - last[1] >= self.every_s):  # fmt: skip
            self._print_line(now)

    def advance(self, n: int = 1, info: str | None = None) -> None:
        self.update(self.completed + n, info)

    def _print_line(self, now: float) -> None:
        self._last_line = (self.completed, now)
        self.console.print(self.line(), markup=False, highlight=False, soft_wrap=True)

    def stop(self) -> None:
        """End the display: the bar's last frame, or a last plain line if the count moved since."""
        if not self._started:
            return
        if self._bar is not None:
            self._bar.stop()
            self._bar = None
        elif self.enabled and self._last_line is not None and self._last_line[0] != self.completed:
            self._print_line(self.clock())
        self._started = False

    def __enter__(self) -> ProgressReport:
        self.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
