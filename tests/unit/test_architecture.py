"""The package layout of ARCHITECTURE.md: the import-linter contracts of pyproject.toml (the
layer order, MPI in pdem.parallel only, kernels without files or MPI), no import circle,
no function-level import of a pdem module that climbs a floor, and a top level a newcomer
reads (at most 8 modules beside the packages)."""

from __future__ import annotations

import ast
import os

import pytest

import pdem

PKG = os.path.dirname(pdem.__file__)
ROOT = os.path.dirname(PKG)
# function-level imports of pdem modules that are there on purpose (see ARCHITECTURE.md):
# the CLI loads a subcommand's modules only when it runs (``pdem --help`` loads no numba),
# and the audit is imported only when PDEM_AUDIT asks for it.
LAZY = {"pdem.cli", "pdem.run.launch"}


def _modules():
    out = {}
    for folder, _, files in os.walk(PKG):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(folder, f)
                name = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".")
                out[name.removesuffix(".__init__")] = path
    return out


def _imports(name: str, path: str):
    """(target module, line, inside a function) of every import of a pdem module."""
    tree = ast.parse(open(path).read())
    package = name if path.endswith("__init__.py") else name.rsplit(".", 1)[0]
    mods = _modules()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names = [target + "." + a.name for a in node.names] + [target]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for t in names:
            if t in mods and t != name:
                yield t, node.lineno, node.col_offset > 0
                break


def test_the_import_linter_contracts_hold():
    importlinter = pytest.importorskip("importlinter.cli")
    assert importlinter.lint_imports(config_filename=os.path.join(ROOT, "pyproject.toml"), no_cache=True) == 0


def test_no_import_circle():
    mods = _modules()
    graph = {m: {t for t, _, _ in _imports(m, p) if not (t == "pdem" or m.startswith(t + "."))}
             for m, p in mods.items()}
    state, stack = {}, []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in graph[m]:
            if state.get(t) == 1:
                raise AssertionError("import circle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(mods):
        if m not in state:
            visit(m)


def test_function_level_imports_only_where_meant():
    found = [(m, t, line) for m, p in _modules().items() if m not in LAZY
             for t, line, inner in _imports(m, p) if inner]
    assert found == [], found


def test_at_most_eight_top_level_modules():
    top = sorted(f for f in os.listdir(PKG) if f.endswith(".py") and f != "__init__.py")
    assert len(top) <= 8, top
