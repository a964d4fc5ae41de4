"""The package's imports go one way: no import cycle among rfl_codegen modules, and nothing in
the library imports the command line (``rfl_codegen.cli``)."""

from __future__ import annotations

import ast
from pathlib import Path

import rfl_codegen

ROOT = Path(rfl_codegen.__file__).resolve().parent


def _modules() -> dict[str, Path]:
    mods = {}
    for p in ROOT.rglob("*.py"):
        parts = p.relative_to(ROOT.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    """Every rfl_codegen module ``name`` imports, at the top or inside functions."""
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] == "rfl_codegen"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "rfl_codegen":
                continue
            subs = [f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in mods]
            out |= set(subs) if len(subs) == len(node.names) else {target} | set(subs)
    return {m for m in out if m in mods and m != name}


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: _imports(m, p, mods) for m, p in mods.items()}


def test_the_walker_sees_imports():
    g = _graph()
    assert "rfl_codegen.codegen.emit" in g["rfl_codegen.codegen.check"]
    assert "rfl_codegen.control.registry" in g["rfl_codegen.control.design"]
    assert "rfl_codegen.cli.common" in g["rfl_codegen.cli"]


def test_no_import_cycle():
    g = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(g[m]):
            if state.get(d) == 1:
                cycle = stack[stack.index(d):] + [d]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)


def test_nothing_in_the_library_imports_the_cli():
    g = _graph()
    offenders = [m for m, deps in g.items()
                 if not (m == "rfl_codegen.cli" or m.startswith("rfl_codegen.cli.") or m == "rfl_codegen.__main__")
                 and any(d == "rfl_codegen.cli" or d.startswith("rfl_codegen.cli.") for d in deps)]
    assert offenders == []


def test_options_and_c_formatting_import_nothing_else_of_codegen():
    g = _graph()
    for m in ("rfl_codegen.codegen.options", "rfl_codegen.codegen.cformat"):
        assert not [d for d in g[m] if d.startswith("rfl_codegen.codegen")], m
