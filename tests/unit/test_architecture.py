"""The house's shape (docs/architecture.md): layers as folders, each importing only from the
layers before it, and no import circle. Every import of a module counts, at the top or inside a
function (an import moved into a function still ties the two modules); imports under
``if TYPE_CHECKING:`` are annotations only and do not."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import bilateral

ROOT = Path(bilateral.__file__).resolve().parent
#: the layers, lowest first: a module may import from its own layer and the ones before it
LAYERS = ("model", "config", "sim", "analysis", "plots", "io", "batch", "live", "console", "cli")
#: beside the layers, used by all, importing none of them
BASE = ("bilateral", "bilateral._core", "bilateral.errors", "bilateral.cache")
#: the documented import paths of the README's examples (each re-exports a module; nothing imports them)
API = ("bilateral.scenario", "bilateral.stability", "bilateral.summary")
#: the imports up the layers that are allowed, each with its reason
ALLOWED_UP = {
    ("bilateral.sim.result", "bilateral.io.results"):
        "RunResult.save, the README's API: a result knows how to save itself (DESIGN.md), the saving is io's",
}


def _modules() -> dict[str, Path]:
    out = {}
    for f in ROOT.rglob("*.py"):
        if "__pycache__" in f.parts:
            continue
        parts = f.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = f
    return out


def _is_type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"


def import_graph(modules: dict[str, Path]) -> dict[str, dict[str, int]]:
    """``{module: {imported module: line}}`` over every bilateral import outside TYPE_CHECKING."""

    def resolve(name: str) -> str:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name

    graph: dict[str, dict[str, int]] = {}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        typing_only = {id(sub) for node in ast.walk(tree) if _is_type_checking(node) for sub in ast.walk(node)}
        edges: dict[str, int] = {}
        for node in ast.walk(tree):
            if id(node) in typing_only or not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:
                    up = package.split(".")[:len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                targets = [f"{base}.{a.name}" for a in node.names]
            for target in targets:
                found = resolve(target) if target.startswith("bilateral") else ""
                if found and found != name and not name.startswith(found + "."):
                    edges.setdefault(found, node.lineno)
        graph[name] = edges
    return graph


def layer_of(module: str) -> int:
    """The module's layer index (-1: the base; len(LAYERS): the API re-exports)."""
    if module in BASE or module.startswith(("bilateral.scenarios", "bilateral.templates")):
        return -1
    if module in API:
        return len(LAYERS)
    return LAYERS.index(module.split(".")[1])


def upward_imports(graph) -> list[str]:
    return sorted(f"{a} -> {b} (line {line})" for a, edges in graph.items() for b, line in edges.items()
                  if layer_of(b) > layer_of(a) and (a, b) not in ALLOWED_UP)


def import_circles(graph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), the allowed upward
    imports left out."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
            if (v, w) in ALLOWED_UP:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return circles


@pytest.fixture(scope="module")
def graph():
    return import_graph(_modules())


def test_every_module_lives_in_a_layer_or_the_base():
    strays = [m for m in _modules() if m.count(".") >= 1 and m.split(".")[1] not in LAYERS
              and layer_of(m) != -1 and m not in API]
    assert strays == []


def test_every_layer_says_its_role_in_its_init():
    for layer in LAYERS:
        doc = ast.get_docstring(ast.parse((ROOT / layer / "__init__.py").read_text(encoding="utf-8")))
        assert doc and len(doc) > 30, f"bilateral.{layer} has no role in its __init__"


@pytest.mark.slow
def test_no_import_goes_up_the_layers(graph):
    assert upward_imports(graph) == []


def test_no_import_circle(graph):
    assert import_circles(graph) == []


def test_nothing_imports_the_api_re_exports(graph):
    assert [a for a, edges in graph.items() for b in edges if b in API and a not in API] == []


def test_the_checks_fail_on_a_broken_graph(graph):
    """The checks can fail: an import from model up to live, and a circle between two modules."""
    broken = {a: dict(edges) for a, edges in graph.items()}
    broken["bilateral.model.channel"]["bilateral.live.node"] = 1
    assert upward_imports(broken) == ["bilateral.model.channel -> bilateral.live.node (line 1)"]
    broken["bilateral.model.shaping"]["bilateral.model.channel"] = 1
    broken["bilateral.model.channel"]["bilateral.model.shaping"] = 1
    assert any({"bilateral.model.channel", "bilateral.model.shaping"} <= set(c) for c in import_circles(broken))
