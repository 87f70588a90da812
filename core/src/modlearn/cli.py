"""The ``modlearn`` command line."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from modlearn import __version__
from modlearn.config import ConfigError, config_schema, load_config
from modlearn.plugins import get_plugins

app = typer.Typer(
    name="modlearn",
    help="Modular model-based reinforcement learning: train in simulation, deploy to a robot.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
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
    """Load and validate a config, or print the problem and exit 2."""
    try:
        return load_config(path, get_plugins().registry, overrides or [])
    except ConfigError as exc:
        fail(str(exc))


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


@config_app.command("validate")
def config_validate(
    file: Annotated[Path, typer.Argument(help="an experiment YAML file")],
    set_: SetOption = None,
) -> None:
    """Validate FILE against the schema of the loaded plugins."""
    cfg = load_or_exit(file, set_)
    out.print(f"{file}: valid ({cfg.environment.kind}, {cfg.agent.predictor.kind}/{cfg.agent.planner.kind}, "
              f"gate {cfg.agent.gate.kind}, {sum(s.trials for s in cfg.schedule)} trials)")  # fmt: skip


@config_app.command("schema")
def config_schema_command() -> None:
    """Print the JSON Schema of experiment configs (every loaded plugin's components included)."""
    print(json.dumps(config_schema(get_plugins().registry), indent=2))


def _add_plugin_commands() -> None:
    plugins = get_plugins()
    for name, error in plugins.call_each("modlearn_register_commands", app=app):
        err.print(f"plugin '{name}' failed to add its commands: {error}", markup=False)


_commands_added = False


def main() -> None:
    global _commands_added
    if not _commands_added:
        from modlearn import commands, deploy, scaffold  # noqa: F401  (their commands join the app)

        _add_plugin_commands()
        _commands_added = True
    try:
        app()
    except KeyboardInterrupt:
        err.print("interrupted")
        sys.exit(130)


if __name__ == "__main__":
    main()
