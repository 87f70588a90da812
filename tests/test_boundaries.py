"""The architecture boundary: the core never imports a plugin; a plugin imports only the core's
public modules (``modlearn.PUBLIC_MODULES``) and never another plugin."""

import ast
from pathlib import Path

import modlearn

ROOT = Path(__file__).resolve().parents[1]


def imports_of(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module
            for alias in node.names:
                yield node.lineno, f"{node.module}.{alias.name}"


def python_files(folder: Path):
    return [p for p in folder.rglob("*.py") if "__pycache__" not in p.parts]


def test_core_never_imports_a_plugin():
    bad = [
        f"{p.relative_to(ROOT)}:{line} imports {name}"
        for p in python_files(ROOT / "core" / "src")
        for line, name in imports_of(p)
        if name.split(".")[0].startswith("modlearn_")
    ]
    assert not bad, "\n".join(bad)


def _allowed(name: str) -> bool:
    if name == "modlearn":
        return True
    parts = name.split(".")
    # "from modlearn import X" yields "modlearn.X": fine when X is a public name or module
    if len(parts) == 2 and (parts[1] in modlearn.__all__ or name in modlearn.PUBLIC_MODULES):
        return True
    return any(name == m or name.startswith(m + ".") for m in modlearn.PUBLIC_MODULES if m != "modlearn")


def test_plugins_import_only_public_core_api_and_no_other_plugin():
    plugin_dirs = [d for d in (ROOT / "plugins").iterdir() if (d / "src").is_dir()]
    assert plugin_dirs, "no plugins found"
    bad = []
    for d in plugin_dirs:
        own = f"modlearn_{d.name}"
        for p in python_files(d / "src"):
            for line, name in imports_of(p):
                top = name.split(".")[0]
                if top.startswith("modlearn_") and top != own:
                    bad.append(f"{p.relative_to(ROOT)}:{line} imports another plugin: {name}")
                elif top == "modlearn" and not _allowed(name):
                    bad.append(f"{p.relative_to(ROOT)}:{line} imports internal core module: {name}")
    assert not bad, "\n".join(bad)


def test_boundary_check_detects_violations(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text("from modlearn.plugins import load_plugins\nimport modlearn_other.thing\n")
    names = [n for _, n in imports_of(bad)]
    assert not _allowed("modlearn.plugins.load_plugins")
    assert "modlearn_other.thing" in names
    assert _allowed("modlearn.Predictor") and _allowed("modlearn.testing.check_predictor")
