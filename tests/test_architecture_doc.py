"""docs/architecture.md's module graph is what its command prints for the code as it is."""

import re
import runpy
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_architecture_diagram_is_the_command_s_output():
    tool = runpy.run_path(str(ROOT / "benchmarks" / "architecture_graph.py"))
    doc = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```mermaid\n(.*?)\n```", doc, flags=re.S)
    assert blocks == [tool["mermaid"](tool["graph"]())], (
        "docs/architecture.md's graph is out of date: paste the output of python benchmarks/architecture_graph.py"
    )


def test_the_graph_reads_module_level_imports_only():
    tool = runpy.run_path(str(ROOT / "benchmarks" / "architecture_graph.py"))
    edges = tool["graph"]()
    assert "registry" in edges["plugins"] and "interfaces" in edges["learner"]
    assert "cli" not in {b for targets in edges.values() for b in targets}  # nothing imports the assembler
