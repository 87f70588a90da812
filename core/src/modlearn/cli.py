"""The ``modlearn`` command line."""

from __future__ import annotations

import errno
import json
import math
import os
import sys
import traceback
import typing
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.table import Table
from typer.core import TyperGroup

from modlearn import __version__
from modlearn.config import CONFIG_KINDS, ConfigError, config_schema, load_config, read_yaml, validate_any
from modlearn.plugins import get_plugins

#: set to 1 to see the traceback of an unexpected error (a bug) instead of its one-line message
TRACEBACK_ENV = "MODLEARN_TRACEBACK"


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


class _Group(TyperGroup):
    """The root command group: every command, built-in or a plugin's, runs inside :func:`user_errors`."""

    def invoke(self, ctx: Any) -> Any:
        with user_errors():
            return super().invoke(ctx)


app = typer.Typer(
    name="modlearn",
    help="Modular model-based reinforcement learning: train in simulation, deploy to a robot.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=_Group,
)
config_app = typer.Typer(help="Check and describe experiment configs.", no_args_is_help=True)
app.add_typer(config_app, name="config")

out = Console()
err = Console(stderr=True)

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", help="override one value: dotted.key=value (validated like the file)"),
]


def fail(message: str, code: int = 2) -> None:
    """Print ``message`` to stderr and exit with ``code`` (2 = bad input)."""
    print(message, file=sys.stderr)
    raise typer.Exit(code)


def load_or_exit(path: Path, overrides: list[str] | None = None):  # noqa: ANN201
    """Load and validate a training config, or print the problem and exit 2; notes on what the
    overrides changed go to stderr."""
    notes: list[str] = []
    try:
        cfg = load_config(path, get_plugins().registry, overrides or [], notes)
    except ConfigError as exc:
        fail(str(exc))
    for note in notes:
        err.print(f"note: {note}", markup=False, soft_wrap=True)
    return cfg


def _version(value: bool) -> None:
    if value:
        out.print(f"modlearn {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="print the version and exit")
    ] = False,
) -> None:
    """modlearn: modular learning and learning schedules for robots."""


@app.command("plugins")
def plugins_command(as_json: Annotated[bool, typer.Option("--json", help="machine-readable output")] = False) -> None:
    """List the plugins found, their versions, what they registered, and load errors."""
    plugins = get_plugins()
    rows = [pi.as_dict() for pi in plugins.info.values()]
    if as_json:
        print(json.dumps({"modlearn": __version__, "plugins": rows}, indent=2))
        return
    table = Table(title=f"modlearn {__version__} plugins")
    for col in ("name", "distribution", "version", "status", "components"):
        table.add_column(col, overflow="fold")  # wrap long names instead of cutting them off
    for r in rows:
        status = r["status"] if not r["error"] else f"{r['status']} (below)"
        table.add_row(r["name"], r["distribution"] or "-", r["version"] or "-", status, "\n".join(r["components"]))
    out.print(table)
    for r in rows:  # whole, on their own lines: a reason cut off by the table's width is no reason
        if r["error"]:
            out.print(f"{r['name']} {r['status']}: {r['error']}", markup=False, soft_wrap=True)


KindOption = Annotated[
    str | None,
    typer.Option("--kind", help=f"the kind of config: {', '.join(CONFIG_KINDS)} (default: told by its keys)"),
]


@config_app.command("validate")
def config_validate(
    file: Annotated[Path, typer.Argument(help="a training (train, experiment) or deploy YAML file")],
    set_: SetOption = None,
    kind: KindOption = None,
) -> None:
    """Validate FILE against the schema of the loaded plugins (a training or a deploy config)."""
    from modlearn.config import apply_overrides, config_models, guess_kind

    registry = get_plugins().registry
    data, root = read_yaml(file)
    kind = kind or guess_kind(data)
    model = config_models(registry).get(kind)
    notes: list[str] = []
    data, applied = apply_overrides(data, set_ or [], model, notes)
    kind, cfg = validate_any(data, registry, kind=kind, source=str(file), root=root, overrides=applied)
    for note in notes:
        err.print(f"note: {note}", markup=False, soft_wrap=True)
    if kind == "deploy":
        out.print(f"{file}: valid deploy config (drive {cfg.drive.kind}, perception {cfg.perception.kind}, "
                  f"{cfg.rate_hz:g} Hz)", markup=False, soft_wrap=True)  # fmt: skip
        return
    out.print(f"{file}: valid ({cfg.environment.kind}, {cfg.agent.predictor.kind}/{cfg.agent.planner.kind}, "
              f"gate {cfg.agent.gate.kind}, {sum(s.trials for s in cfg.schedule)} trials)", markup=False, soft_wrap=True)  # fmt: skip


@config_app.command("schema")
def config_schema_command(kind: KindOption = None) -> None:
    """Print the JSON Schema of configs (every loaded plugin's components included): of one kind,
    or by default of any config the command line takes."""
    print(json.dumps(config_schema(get_plugins().registry, kind), indent=2))


def _add_plugin_commands() -> None:
    """Each plugin adds its commands; one that raises is reported and marked failed (unregistered:
    its run hooks do not run either)."""
    plugins = get_plugins()
    for impl in plugins.pm.hook.modlearn_register_commands.get_hookimpls():
        before = list(app.registered_commands), list(app.registered_groups)
        try:
            impl.function(app=app)
        except Exception as exc:  # a broken plugin must not take the others down
            app.registered_commands[:], app.registered_groups[:] = before  # none of its commands stays
            error = f"{type(exc).__name__}: {exc}"
            err.print(f"plugin '{impl.plugin_name}' failed to add its commands: {error}", markup=False, soft_wrap=True)
            plugins.fail(impl.plugin_name, f"modlearn_register_commands raised {error}")


_commands_added = False


def build_app() -> typer.Typer:
    """The whole command line: the built-in commands and every loaded plugin's (once)."""
    global _commands_added
    if not _commands_added:
        from modlearn import commands, deploy, scaffold  # noqa: F401  (their commands join the app)

        _add_plugin_commands()
        _commands_added = True
    return app


def _finite(callback: Any) -> Any:
    """A parameter callback that refuses NaN and infinities (then calls ``callback``)."""

    def check(ctx: Any, param: Any, value: Any) -> Any:
        for v in value if isinstance(value, list | tuple) else [value]:
            if isinstance(v, float) and not math.isfinite(v):
                raise typer.BadParameter(f"{v} is not a finite number")
        return callback(ctx, param, value) if callback is not None else value

    return check


def _refuse_non_finite(command: Any) -> Any:
    """No command takes NaN or an infinity for a number: every float parameter of ``command`` (a
    click command tree, plugin commands included) is checked before its own callback."""
    for param in getattr(command, "params", []):
        descriptor = getattr(param, "type_descriptor", None)
        annotation = getattr(descriptor, "annotation", None)
        if annotation is float or float in typing.get_args(annotation):
            param.callback = _finite(param.callback)
    for sub in getattr(command, "commands", {}).values():
        _refuse_non_finite(sub)
    return command


def main(argv: list[str] | None = None) -> None:
    """The ``modlearn`` entry point (``argv``: the arguments, default ``sys.argv[1:]``)."""
    command = _refuse_non_finite(typer.main.get_command(build_app()))
    try:
        command.main(args=argv, prog_name="modlearn")
    except KeyboardInterrupt:
        err.print("interrupted")
        sys.exit(130)


if __name__ == "__main__":
    main()
