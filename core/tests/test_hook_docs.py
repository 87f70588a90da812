"""The hook documentation cannot drift: every hookspec is documented in docs/plugins.md and
exercised by some test of the repository."""

import inspect
import re
from pathlib import Path

import pytest
from modlearn import hookspecs

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs" / "plugins.md"
HOOKS = sorted(
    name for name, fn in vars(hookspecs).items()
    if inspect.isfunction(fn) and hasattr(fn, "modlearn_spec")
)  # fmt: skip


def test_hookspecs_are_found():
    assert "modlearn_register_components" in HOOKS and len(HOOKS) >= 5


def test_test_files():
    files = list(_test_files())
    assert any(p.name == "test_run_hooks.py" for p in files)
    assert not any("_template" in p.parts for p in files)


def _test_files():
    dirs = [ROOT / "core" / "tests", ROOT / "tests", ROOT / "examples"] + sorted((ROOT / "plugins").glob("*/tests"))
    for d in dirs:
        for p in d.rglob("test_*.py"):
            if p.resolve() != Path(__file__).resolve() and "__pycache__" not in p.parts:
                yield p


@pytest.mark.parametrize("hook", HOOKS)
def test_hook_is_documented(hook):
    text = DOCS.read_text(encoding="utf-8")
    heading = re.search(rf"^#+ `?{hook}\(([^)]*)\)`?\s*$", text, re.MULTILINE)
    assert heading, f"docs/plugins.md has no heading '### `{hook}(...)`'"
    params = [p for p in inspect.signature(getattr(hookspecs, hook)).parameters]
    documented = [p.strip().split(":")[0].strip() for p in heading.group(1).split(",") if p.strip()]
    assert documented == params, f"docs/plugins.md documents {hook}({', '.join(documented)}), the spec takes {params}"


@pytest.mark.parametrize("hook", HOOKS)
def test_hook_is_exercised_by_a_test(hook):
    users = [p for p in _test_files() if re.search(rf"\b{hook}\b", p.read_text(encoding="utf-8"))]
    assert users, f"no test implements or calls {hook}"
