"""The ``modlearn`` command line: the root app, its built-in commands and the plugins' commands.

Every command joins the app through the same hook, :func:`modlearn_register_commands`: the
built-in command modules (:data:`BUILTIN_COMMANDS`) implement it exactly as a plugin does, and are
registered from that list; a plugin's commands are added once, by :func:`build_app`. The shared
helpers (consoles, ``fail``, the error handler, option types) are :mod:`modlearn.cli_common`.
"""

from __future__ import annotations

import math
import sys
import typing
from collections.abc import Callable
from typing import Annotated, Any

import pluggy
import typer
from typer.core import TyperGroup

from modlearn import __version__, commands, deploy_command, scaffold
from modlearn.cli_common import err, out, user_errors
from modlearn.logs import level_for, setup_cli
from modlearn.plugins import get_plugins, new_plugin_manager

#: the modules of the built-in commands, each a plugin of the ``modlearn_register_commands`` hook
BUILTIN_COMMANDS = (commands, deploy_command, scaffold)


class _Group(TyperGroup):
    """The root command group: every command, built-in or a plugin's, runs inside :func:`user_errors`."""

    def invoke(self, ctx: Any) -> Any:
        with user_errors():
            return super().invoke(ctx)


def _version(value: bool) -> None:
    if value:
        out.print(f"modlearn {__version__}")
        raise typer.Exit()


def _root(
    version: Annotated[
        bool, typer.Option("--version", "-V", callback=_version, is_eager=True, help="print the version and exit")
    ] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="log DEBUG messages on stderr too")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="log warnings and errors only on stderr, no progress")] = False,
) -> None:
    """modlearn: modular learning and learning schedules for robots."""
    if verbose and quiet:
        raise typer.BadParameter("-v/--verbose and -q/--quiet cannot be given together")
    setup_cli(level_for(verbose, quiet))


def add_commands(app: typer.Typer, pm: pluggy.PluginManager, on_error: Callable[[str, str], None]) -> None:
    """Let each plugin of ``pm`` add its commands to ``app`` (its ``modlearn_register_commands``);
    one that raises leaves none of its commands behind and is passed to ``on_error(name, error)``."""
    for impl in pm.hook.modlearn_register_commands.get_hookimpls():
        before = list(app.registered_commands), list(app.registered_groups)
        try:
            impl.function(app=app)
        except Exception as exc:  # a broken plugin must not take the others down
            app.registered_commands[:], app.registered_groups[:] = before  # none of its commands stays
            on_error(impl.plugin_name, f"{type(exc).__name__}: {exc}")


def _builtin_failed(name: str, error: str) -> None:
    raise RuntimeError(f"the built-in commands of {name} failed to register: {error}")  # a bug


def new_app() -> typer.Typer:
    """The root app with the built-in commands (no plugin's)."""
    app = typer.Typer(
        name="modlearn",
        help="Modular model-based reinforcement learning: train in simulation, deploy to a robot.",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        context_settings={"help_option_names": ["-h", "--help"]},
        cls=_Group,
    )
    app.callback()(_root)
    builtins = new_plugin_manager()
    for module in BUILTIN_COMMANDS:
        builtins.register(module, name=module.__name__)
    add_commands(app, builtins, _builtin_failed)
    return app


app = new_app()


def _plugin_failed(name: str, error: str) -> None:
    """A plugin whose commands raised is reported and marked failed (unregistered: its run hooks do
    not run either)."""
    err.print(f"plugin '{name}' failed to add its commands: {error}", markup=False, soft_wrap=True)
    get_plugins().fail(name, f"modlearn_register_commands raised {error}")


_commands_added = False


def build_app() -> typer.Typer:
    """The whole command line: the built-in commands and every loaded plugin's (once)."""
    global _commands_added
    if not _commands_added:
        add_commands(app, get_plugins().pm, _plugin_failed)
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
