"""A version of the package code each workflow stage runs, so that editing it re-runs that stage.

Details: ``docs/design/workflow_codeversion.md``.
"""

from __future__ import annotations

import ast
import hashlib
from functools import cache
from pathlib import Path

PACKAGE = "surfmnet"


@cache
def _parse(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


@cache
def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def _segment(path: Path, node: ast.stmt) -> str:
    return "\n".join(_lines(path)[node.lineno - 1 : node.end_lineno])


def _module_path(root: Path, module: str) -> Path | None:
    """File of a ``surfmnet.x.y`` module under ``root`` (the folder holding the package)."""
    parts = module.split(".")
    if parts[0] != PACKAGE:
        return None
    base = root.joinpath(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    """The absolute module name of a (possibly relative) ``from ... import``."""
    if node.level == 0:
        return node.module or ""
    parts = module.split(".")
    if not is_package:
        parts = parts[:-1]
    parts = parts[: len(parts) - (node.level - 1)] if node.level > 1 else parts
    return ".".join(parts + ([node.module] if node.module else []))


def _imports(tree: ast.AST, module: str, is_package: bool) -> list[tuple[str, list[str] | None]]:
    """(module, names or None for the whole module) of every package import inside ``tree``."""
    found: list[tuple[str, list[str] | None]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            target = _absolute(node, module, is_package)
            if target.split(".")[0] == PACKAGE:
                found.append((target, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            found += [(a.name, None) for a in node.names if a.name.split(".")[0] == PACKAGE]
    return found


@cache
def _analyse(path: Path, module: str) -> dict:
    """Per file, once: its top-level definitions with the names and package imports each uses,
    and the module-level statements with theirs."""
    tree = _parse(path)
    is_package = path.name == "__init__.py"
    defs, module_level = {}, []
    for node in tree.body:
        entry = {"source": _segment(path, node), "imports": _imports(node, module, is_package)}
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            entry["names"] = {n.id for n in ast.walk(node) if isinstance(n, ast.Name)}
            defs[node.name] = entry
        else:
            module_level.append(entry)
    return {"defs": defs, "module_level": module_level, "imports": _imports(tree, module, is_package)}


def _collect(root: Path, module: str, names: list[str] | None, parts: dict[str, str], seen: set) -> None:
    """Add to ``parts`` (key -> source) what ``names`` of ``module`` need (all of it if None)."""
    path = _module_path(root, module)
    if path is None:
        return
    key = (module, tuple(sorted(names)) if names is not None else None)
    if key in seen:
        return
    seen.add(key)
    info = _analyse(path, module)
    defs = info["defs"]
    if names is None or any(n not in defs for n in names):
        parts[str(path.relative_to(root))] = "\n".join(_lines(path))
        for target, sub in info["imports"]:
            _collect(root, target, sub, parts, seen)
            for name in sub or []:  # `from surfmnet.pkg import module`
                if _module_path(root, f"{target}.{name}") is not None:
                    _collect(root, f"{target}.{name}", None, parts, seen)
        return
    # the named definitions, the helpers they use (transitively), and the module-level statements
    wanted, queue = set(), list(names)
    while queue:
        name = queue.pop()
        if name in wanted or name not in defs:
            continue
        wanted.add(name)
        queue += sorted(defs[name]["names"] & set(defs))
    entries = info["module_level"] + [defs[n] for n in sorted(wanted)]
    parts[f"{path.relative_to(root)}:{','.join(sorted(wanted))}"] = "\n".join(e["source"] for e in entries)
    for entry in entries:
        for target, sub in entry["imports"]:
            _collect(root, target, sub, parts, seen)


def code_version(script: str | Path, root: str | Path | None = None) -> str:
    """A short hash of the package code ``script`` runs (12 hex digits).

    Parameters
    ----------
    script : a workflow script (or any Python file) importing from ``surfmnet``
    root : folder holding the ``surfmnet`` package (default: the one this module belongs to)
    """
    root = Path(root) if root is not None else Path(__file__).resolve().parents[2]
    tree = _parse(Path(script).resolve())
    parts: dict[str, str] = {}
    seen: set = set()
    for target, names in _imports(tree, "__main__", False):
        _collect(root, target, names, parts, seen)
    digest = hashlib.sha256()
    for key in sorted(parts):
        digest.update(key.encode() + b"\0" + parts[key].encode() + b"\0")
    return digest.hexdigest()[:12]


def code_files(script: str | Path, root: str | Path | None = None) -> list[str]:
    """The package files (and ``file:functions``) that :func:`code_version` hashes, for inspection."""
    root = Path(root) if root is not None else Path(__file__).resolve().parents[2]
    parts: dict[str, str] = {}
    for target, names in _imports(_parse(Path(script).resolve()), "__main__", False):
        _collect(root, target, names, parts, set())
    return sorted(parts)
