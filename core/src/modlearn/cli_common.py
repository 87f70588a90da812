"""What every command of the ``modlearn`` command line shares: the consoles, :func:`fail`, the one
error handler (:func:`user_errors`, :func:`error_message`), the common option types and the config
loading with its notes.

The built-in command modules (:data:`modlearn.cli.BUILTIN_COMMANDS`) import from here, never from
:mod:`modlearn.cli`, which only assembles them: no module of the command line imports its assembler.
"""

from __future__ import annotations

import errno
import os
import sys
import traceback
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from pydantic import ValidationError
from rich.console import Console

from modlearn.config import CONFIG_KINDS, ConfigError, load_config
from modlearn.plugins import get_plugins

#: set to 1 to see the traceback of an unexpected error (a bug) instead of its one-line message
TRACEBACK_ENV = "MODLEARN_TRACEBACK"

out = Console()
err = Console(stderr=True)

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="override one value: dotted.key=value (validated like the file)"),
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
