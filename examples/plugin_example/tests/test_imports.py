"""A plugin imports only modlearn's public modules and never another plugin (the simulator's
opponent interface is duck-typed, not imported)."""

import ast
from pathlib import Path

import modlearn

SRC = Path(__file__).resolve().parents[1] / "src"


def test_only_public_modlearn_modules_and_no_other_plugin():
    bad = []
    for path in SRC.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                names = [node.module]
            for name in names:
                top = name.split(".")[0]
                if top.startswith("modlearn_") and top != "modlearn_plugin_example":
                    bad.append(f"{path.name}: {name}")
                if top == "modlearn" and name != "modlearn" and name not in modlearn.PUBLIC_MODULES:
                    bad.append(f"{path.name}: {name}")
    assert not bad, bad
