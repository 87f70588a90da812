"""``modlearn plugin new``: write a new, installable plugin package from the shipped template.

The template (``modlearn/templates/plugin``, package data: its only copy) is a tree of ``*.tmpl``
files with ``{{placeholder}}`` fields:

* ``package/`` becomes ``src/modlearn_<name>/``;
* a file named ``<stem>_<slot>.<ext>.tmpl`` is used only for that slot and loses the ``_<slot>``
  (``package/component_gate.py.tmpl`` -> ``src/modlearn_<name>/component.py`` for ``--kind gate``);
* files without ``.tmpl`` (the template's own README) are not copied.
"""

from __future__ import annotations

import keyword
import re
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import resources
from importlib.abc import Traversable
from pathlib import Path
from typing import Annotated

import typer

from modlearn import __version__
from modlearn.cli_common import fail, out
from modlearn.hookspecs import hookimpl
from modlearn.registry import CORE_SLOTS

SLOTS = CORE_SLOTS  # environment, predictor, planner, gate, drive, perception
SUFFIX = ".tmpl"
_FIELD = re.compile(r"\{\{(\w+)\}\}")
_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


@hookimpl
def modlearn_register_commands(app: typer.Typer) -> None:
    plugin_app = typer.Typer(help="Start a plugin of your own.", no_args_is_help=True)
    plugin_app.command("new")(new_command)
    app.add_typer(plugin_app, name="plugin")


class ScaffoldError(ValueError):
    """A plugin cannot be generated (bad name, existing target); ``str()`` says why."""


def template_root() -> Traversable:
    """The packaged template tree."""
    return resources.files("modlearn") / "templates" / "plugin"


def class_name(name: str, slot: str) -> str:
    """``windowed`` + ``gate`` -> ``WindowedGate``; ``my_gate`` + ``gate`` -> ``MyGate``."""
    camel = "".join(part.capitalize() for part in name.split("_") if part)
    suffix = slot.capitalize()
    return camel if camel.endswith(suffix) else camel + suffix


def _yaml_example(slot: str, kind: str) -> str:
    if slot == "environment":
        return f"environment: {{kind: {kind}}}"
    if slot in ("predictor", "planner", "gate"):
        return f"agent:\n  {slot}: {{kind: {kind}}}"
    return f"# a deploy config (modlearn deploy)\n{slot}: {{kind: {kind}}}"


def fields_for(name: str, slot: str) -> dict[str, str]:
    """The placeholder values for plugin ``name`` of ``slot``."""
    check_name(name)
    if slot not in SLOTS:
        raise ScaffoldError(f"unknown kind '{slot}'; choose one of: {', '.join(SLOTS)}")
    base = __version__.split("+")[0]
    return {
        "name": name,
        "kind": name,
        "slot": slot,
        "package": f"modlearn_{name}",
        "dist": f"modlearn-{name}",
        "class_name": class_name(name, slot),
        "modlearn_version": base if base != "0.0.0" else "0.1",
        "yaml_example": _yaml_example(slot, name),
    }


def check_name(name: str) -> None:
    if not _NAME.match(name):
        raise ScaffoldError(
            f"plugin name '{name}' must be lower case letters, digits and '_', starting with a letter "
            "(it becomes the kind, the entry-point name and the package modlearn_<name>)"
        )
    if keyword.iskeyword(name):
        raise ScaffoldError(f"plugin name '{name}' is a Python keyword")


def render(text: str, fields: dict[str, str], source: str = "<template>") -> str:
    """Replace every ``{{field}}``; an unknown field is an error, not left in the output."""

    def sub(m: re.Match[str]) -> str:
        if m.group(1) not in fields:
            raise ScaffoldError(f"{source}: unknown template field '{{{{{m.group(1)}}}}}'")
        return fields[m.group(1)]

    return _FIELD.sub(sub, text)


def _walk(node: Traversable, prefix: tuple[str, ...] = ()) -> Iterator[tuple[tuple[str, ...], Traversable]]:
    for child in sorted(node.iterdir(), key=lambda c: c.name):
        if child.name == "__pycache__":
            continue
        if child.is_dir():
            yield from _walk(child, prefix + (child.name,))
        else:
            yield prefix + (child.name,), child


def plan_files(slot: str, fields: dict[str, str], root: Traversable | None = None) -> dict[str, str]:
    """Relative output path -> rendered text, for ``slot``."""
    files: dict[str, str] = {}
    for parts, node in _walk(root if root is not None else template_root()):
        leaf = parts[-1]
        if not leaf.endswith(SUFFIX):
            continue
        leaf = leaf[: -len(SUFFIX)]
        stem, dot, ext = leaf.partition(".")
        owner = next((s for s in SLOTS if stem.endswith("_" + s)), None)
        if owner is not None:
            if owner != slot:
                continue
            leaf = stem[: -len(owner) - 1] + dot + ext
        dirs = ["src", fields["package"]] + list(parts[1:-1]) if parts[0] == "package" else list(parts[:-1])
        rel = "/".join(dirs + [leaf])
        files[rel] = render(node.read_text(encoding="utf-8"), fields, "/".join(parts))
    return files


@dataclass
class Generated:
    root: Path
    files: list[Path]
    fields: dict[str, str]


def generate(name: str, slot: str, directory: Path | str = ".", *, force: bool = False) -> Generated:
    """Write plugin ``name`` (``slot``) into ``directory/name``; return what was written."""
    fields = fields_for(name, slot)
    target = Path(directory) / name
    if target.exists() and any(target.iterdir()) and not force:
        raise ScaffoldError(f"{target} exists and is not empty (pass --force to write into it)")
    files = plan_files(slot, fields)
    written = []
    for rel, text in files.items():
        path = target / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
        written.append(path)
    return Generated(target, written, fields)


def new_command(
    name: Annotated[str, typer.Argument(help="the plugin's name: the kind, the entry point, package modlearn_NAME")],
    kind: Annotated[
        str, typer.Option("--kind", "-k", help=f"the slot the component plugs into: {'|'.join(SLOTS)}")
    ] = "gate",
    directory: Annotated[Path, typer.Option("--dir", "-d", help="where to create the NAME/ folder")] = Path("."),
    force: Annotated[bool, typer.Option("--force", help="write into an existing, non-empty folder")] = False,
) -> None:
    """Write a new plugin package NAME: pyproject with the entry point, a component with its
    config model, and tests that run the contract kit."""
    try:
        result = generate(name, kind, directory, force=force)
    except ScaffoldError as exc:
        fail(str(exc))
        return
    f = result.fields
    out.print(f"wrote {len(result.files)} files to {result.root}/ ({f['slot']} '{f['kind']}', class {f['class_name']})")
    out.print("next:", markup=False)
    out.print(f"  pip install -e {result.root}", markup=False)
    out.print(f"  modlearn plugins          # {f['name']}: loaded, {f['slot']}:{f['kind']}", markup=False)
    out.print(f"  python -m pytest {result.root}/tests", markup=False)
