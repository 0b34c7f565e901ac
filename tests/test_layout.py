"""The package's layout (docs/workflow.md, "Code map"): each layer imports only the layers above it, no
module-level import circle, and no module over 500 lines."""

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "surfmnet"
#: the code map's layers, top first; a unit is a top-level module or subpackage of ``surfmnet``
LAYERS = [("__init__", "errors", "atomic"), ("specs",), ("geometry",), ("cache",), ("fmap",), ("networks",),
          ("methods",), ("evaluation",), ("workflow",), ("cli",)]
LAYER_OF = {unit: i for i, units in enumerate(LAYERS) for unit in units}


def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the package."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(name: str, path: Path, module_level_only: bool) -> set[str]:
    """The ``surfmnet`` modules (or packages) ``name`` imports, resolved to dotted names."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if module_level_only else list(ast.walk(tree))
    if module_level_only:  # also imports under a top-level if/try
        nodes = [n for top in tree.body for n in ([top] if isinstance(top, (ast.Import, ast.ImportFrom))
                                                   else ast.walk(top) if isinstance(top, (ast.If, ast.Try)) else [])]
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "surfmnet"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "surfmnet":
                found.add(target)
    return found


def _unit(dotted: str) -> str:
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_each_layer_imports_only_the_layers_above_it():
    modules = _modules()
    assert set(LAYER_OF) >= {_unit(m) for m in modules}, "a unit of the package is missing from LAYERS"
    wrong = [(m, t) for m, path in modules.items() for t in _imports(m, path, module_level_only=False)
             if LAYER_OF[_unit(t)] > LAYER_OF[_unit(m)]]
    assert not wrong, f"imports from a lower layer: {wrong}"


def _circle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import circle of ``graph`` (module -> modules it imports), or None."""
    state: dict[str, int] = {}

    def visit(m: str, stack: list[str]) -> list[str] | None:
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                return stack[stack.index(t):] + [t]
            if t not in state and (found := visit(t, stack + [t])):
                return found
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m, [m])):
            return found
    return None


def test_no_module_level_import_circle():
    modules = _modules()
    graph = {m: {t for t in _imports(m, p, module_level_only=True) if t in modules and t != m} for m, p in modules.items()}
    assert _circle(graph) is None, _circle(graph)
    assert _circle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]  # the check can fail


def test_the_layering_check_catches_an_upward_import(tmp_path):
    """The checks above can fail: an import of ``surfmnet.workflow`` from ``geometry`` is found."""
    path = tmp_path / "bad.py"
    path.write_text("def f():\n    from surfmnet.workflow.settings import basis_sizes\n")
    (target,) = _imports("surfmnet.geometry.bad", path, module_level_only=False)
    assert LAYER_OF[_unit(target)] > LAYER_OF["geometry"]
    assert _imports("surfmnet.geometry.bad", path, module_level_only=True) == set()


def test_no_module_over_500_lines():
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py") if (n := len(p.read_text().splitlines())) > 500}
    assert not long, long
