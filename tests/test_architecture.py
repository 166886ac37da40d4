"""The package's layout keeps its promises (docs/architecture.md): no import circle, the
SUMO deployment below evaluation, training, studies and the command line, and rooms small
enough to read (no folder with more than 12 modules), read from the source itself."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "atd3_sumo"
TESTS = Path(__file__).resolve().parent
MAX_MODULES = 12
ABOVE_DEPLOYMENT = ("atd3_sumo.evaluation", "atd3_sumo.training", "atd3_sumo.studies",
                    "atd3_sumo.cli")


def _modules() -> dict[str, Path]:
    out = {}
    for p in PACKAGE.rglob("*.py"):
        parts = p.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
    return out


def _imports(name: str, path: Path, modules) -> set[str]:
    """The package's modules that ``name`` imports anywhere (functions' bodies too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join([*up, *([node.module] if node.module else [])])
            targets = [base, *(f"{base}.{a.name}" for a in node.names)]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        found |= {t for t in targets if t in modules and t != name}
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycle(graph) -> list[str] | None:
    """One import circle, as the modules along it; None where there is none."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m):
        state[m] = 1
        path.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                return path[path.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        state[m] = 2
        path.pop()
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_import_graph_has_no_circle():
    graph = _graph()
    assert len(graph) > 80  # the whole package was read
    assert _cycle(graph) is None, " -> ".join(_cycle(graph))


def test_a_circle_is_found():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_sumo_deployment_imports_nothing_above_it():
    bad = {m: sorted(t for t in targets if t.startswith(ABOVE_DEPLOYMENT))
           for m, targets in _graph().items() if m.startswith("atd3_sumo.sumo")}
    assert {m: t for m, t in bad.items() if t} == {}


def test_no_folder_holds_more_than_12_modules():
    folders = [d for root in (PACKAGE, TESTS) for d in (root, *root.rglob("*"))
               if d.is_dir() and d.name != "__pycache__"]
    crowded = {str(d): n for d in folders if (n := len(list(d.glob("*.py")))) > MAX_MODULES}
    assert crowded == {}
