"""The core's module graph as a Mermaid diagram, read from the source with ``ast`` (nothing imported).

    python benchmarks/architecture_graph.py            # the diagram of docs/architecture.md
    python benchmarks/architecture_graph.py --modules  # one node per module (gates.fit, ...)

An arrow ``a --> b`` says that ``a`` imports ``b`` when it is imported (statements at module level,
not inside functions nor under ``if TYPE_CHECKING``): the direction the layers depend on each other.
By default the sub-packages (``gates``, ``hardware``, ``testing``) are one node each.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[1] / "core" / "src"
PACKAGE = "modlearn"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(CORE).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def module_level_imports(path: Path, modules: set[str]) -> set[str]:
    """The core modules ``path`` imports at module level."""
    found: set[str] = set()
    todo = list(ast.parse(path.read_text(encoding="utf-8"), filename=str(path)).body)
    while todo:
        node = todo.pop()
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            todo.extend(node.orelse)
        elif isinstance(node, ast.If | ast.Try | ast.With):
            for field in ("body", "orelse", "finalbody", "handlers"):
                for child in getattr(node, field, []):
                    todo.extend(child.body if isinstance(child, ast.ExceptHandler) else [child])
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name in modules}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            for a in node.names:
                full = f"{node.module}.{a.name}"
                if full in modules:
                    found.add(full)
                elif node.module in modules:
                    found.add(node.module)
    return found


def graph(per_module: bool = False) -> dict[str, set[str]]:
    """Node -> the nodes it imports; nodes are the core's modules without the ``modlearn.`` prefix
    (a sub-package is one node unless ``per_module``); the package itself (``modlearn``, whose
    ``__init__`` re-exports the public names) is left out."""
    files = {module_name(p): p for p in (CORE / PACKAGE).rglob("*.py") if "__pycache__" not in p.parts}

    def node(module: str) -> str:
        short = module.removeprefix(PACKAGE + ".")
        return short if per_module else short.split(".")[0]

    edges: dict[str, set[str]] = {}
    for module, path in sorted(files.items()):
        if module == PACKAGE:
            continue
        src = node(module)
        edges.setdefault(src, set())
        for target in module_level_imports(path, set(files)):
            if target != PACKAGE and node(target) != src:
                edges[src].add(node(target))
    return edges


def mermaid(edges: dict[str, set[str]]) -> str:
    ident = {n: n.replace(".", "_") for n in edges}
    lines = ["flowchart TD"]
    lines += [f"    {ident[n]}[{n}]" for n in sorted(edges)]
    lines += [f"    {ident[a]} --> {ident[b]}" for a in sorted(edges) for b in sorted(edges[a])]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--modules", action="store_true", help="one node per module")
    print(mermaid(graph(parser.parse_args().modules)))


if __name__ == "__main__":
    main()
