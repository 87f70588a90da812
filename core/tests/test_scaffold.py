"""``modlearn plugin new``: every slot's generated plugin installs, loads and passes its own tests."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest
from modlearn import scaffold

ROOT = Path(__file__).resolve().parents[2]
MODLEARN = [sys.executable, "-c", "from modlearn.cli import main; main()"]


def run(cmd, cwd=None, pythonpath=None, timeout=120):
    env = dict(os.environ, COLUMNS="200")
    if pythonpath:
        env["PYTHONPATH"] = os.pathsep.join([str(pythonpath), env.get("PYTHONPATH", "")])
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def test_template_is_neither_a_plugin_nor_a_test_directory():
    """The one template is the packaged one (``modlearn/templates/plugin``), not a plugin of the repository."""
    tmpl = Path(scaffold.template_root())
    assert tmpl == ROOT / "core" / "src" / "modlearn" / "templates" / "plugin"
    assert not (ROOT / "plugins" / "_template").exists()
    assert not (tmpl / "src").exists()
    assert not list(tmpl.rglob("*.py")), "template files must end in .tmpl so pytest does not collect them"


@pytest.mark.parametrize("slot", scaffold.SLOTS)
def test_generated_plugin_installs_loads_and_its_tests_pass(slot, tmp_path):
    name = f"my_{slot}"
    res = run(MODLEARN + ["plugin", "new", name, "--kind", slot, "--dir", str(tmp_path)])
    assert res.returncode == 0, res.stderr
    root = tmp_path / name
    assert "{{" not in "".join(p.read_text() for p in root.rglob("*") if p.is_file())
    site = tmp_path / "site"
    res = run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
               "--disable-pip-version-check", "--target", str(site), str(root)])  # fmt: skip
    assert res.returncode == 0, res.stderr
    ep = next(site.glob("*.dist-info")) / "entry_points.txt"
    assert f"{name} = modlearn_{name}.plugin" in ep.read_text()

    res = run(MODLEARN + ["plugins"], pythonpath=site)
    row = next(line for line in res.stdout.splitlines() if f" {name} " in line)
    assert "loaded" in row and f"{slot}:{name}" in row and "0.1.0" in row

    res = run([sys.executable, "-m", "pytest", "-q", "-p", "no:randomly", "-p", "no:cacheprovider", "tests"],
              cwd=root, pythonpath=site)  # fmt: skip
    assert res.returncode == 0, res.stdout + res.stderr
    assert " passed" in res.stdout and "failed" not in res.stdout


def _boundary_rules():
    spec = importlib.util.spec_from_file_location("repo_boundaries", ROOT / "tests" / "test_boundaries.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("slot", scaffold.SLOTS)
def test_generated_plugin_keeps_the_architecture_rule(slot, tmp_path):
    """Generated code imports only modlearn's public modules (tests/test_boundaries.py's rule)."""
    rules = _boundary_rules()
    result = scaffold.generate(f"rule_{slot}", slot, tmp_path)
    bad = [
        f"{p.name}:{line} {name}"
        for p in (result.root / "src").rglob("*.py")
        for line, name in rules.imports_of(p)
        if (name.split(".")[0] == "modlearn" and not rules._allowed(name))
        or (name.startswith("modlearn_") and name.split(".")[0] != f"modlearn_rule_{slot}")
    ]
    assert not bad, bad


def test_generated_names_and_layout(tmp_path):
    result = scaffold.generate("windowed", "gate", tmp_path)
    rel = sorted(str(p.relative_to(result.root)) for p in result.files)
    assert rel == ["README.md", "pyproject.toml", "src/modlearn_windowed/__init__.py",
                   "src/modlearn_windowed/component.py", "src/modlearn_windowed/plugin.py",
                   "tests/test_component.py", "tests/test_plugin.py"]  # fmt: skip
    assert result.fields["class_name"] == "WindowedGate"
    assert 'windowed = "modlearn_windowed.plugin"' in (result.root / "pyproject.toml").read_text()
    plugin_py = (result.root / "src/modlearn_windowed/plugin.py").read_text()
    assert "import numpy" not in plugin_py.split("def modlearn_register_components")[0]  # light entry module


@pytest.mark.parametrize(
    "args, message",
    [
        (["Bad-Name"], "lower case"),
        (["ok_name", "--kind", "optimizer"], "unknown kind 'optimizer'"),
        (["class"], "Python keyword"),
    ],
)
def test_bad_input_exits_2_with_a_message(args, message, tmp_path):
    res = run(MODLEARN + ["plugin", "new", *args, "--dir", str(tmp_path)])
    assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr


def test_refuses_to_overwrite(tmp_path):
    scaffold.generate("twice", "planner", tmp_path)
    res = run(MODLEARN + ["plugin", "new", "twice", "--kind", "planner", "--dir", str(tmp_path)])
    assert res.returncode == 2 and "exists" in res.stderr
    scaffold.generate("twice", "planner", tmp_path, force=True)


def test_unknown_template_field_is_an_error():
    with pytest.raises(scaffold.ScaffoldError, match="nope"):
        scaffold.render("x {{nope}}", {"name": "a"})
