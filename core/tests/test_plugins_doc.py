"""docs/plugins.md cannot drift from the code: its table of public modules is
``modlearn.PUBLIC_MODULES`` and names every name of their ``__all__``; the contract kit's table
has a row per check with the check's parameters and defaults."""

import ast
import importlib
import inspect
import re
from pathlib import Path

import modlearn
import modlearn.testing
import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs" / "plugins.md"


def table_rows(text: str, first_cell: str) -> dict[str, str]:
    """Rows of the markdown tables whose first cell matches ``first_cell``, by that cell."""
    rows = {}
    for line in text.splitlines():
        m = re.match(rf"^\| `({first_cell})` \|(.*)\|$", line)
        if m:
            rows[m.group(1)] = m.group(2)
    return rows


def test_the_public_modules_table_is_public_modules():
    rows = table_rows(DOCS.read_text(encoding="utf-8"), r"modlearn[a-z_.]*")
    assert sorted(rows) == sorted(modlearn.PUBLIC_MODULES)


@pytest.mark.parametrize("module", ["modlearn", "modlearn.testing", "modlearn.hardware", "modlearn.io"])
def test_the_public_modules_table_names_every_exported_name(module):
    row = table_rows(DOCS.read_text(encoding="utf-8"), re.escape(module))[module]
    missing = [n for n in importlib.import_module(module).__all__ if f"`{n}`" not in row]
    assert not missing, f"docs/plugins.md's row of {module} lacks {missing}"


@pytest.mark.parametrize("check", [n for n in modlearn.testing.__all__ if n.startswith("check_")])
def test_the_contract_kit_table_has_each_check_with_its_signature(check):
    rows = table_rows(DOCS.read_text(encoding="utf-8"), r"check_[a-z]+\([^)]*\)")
    doc = next((cell for cell in rows if cell.startswith(check + "(")), None)
    assert doc, f"docs/plugins.md's contract kit table has no row for {check}"
    documented = {}
    for part in doc[len(check) + 1 : -1].split(","):
        name, _, default = part.strip().partition("=")
        if name not in ("", "*"):
            documented[name] = ast.literal_eval(default) if default else inspect.Parameter.empty
    params = inspect.signature(getattr(modlearn.testing, check)).parameters
    assert documented == {n: p.default for n, p in params.items()}, f"docs/plugins.md documents {doc}"
