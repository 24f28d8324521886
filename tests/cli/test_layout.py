"""The package's folders follow the pipeline: no import cycles, lower stages never import higher
ones, and ``import gspnr_cli`` loads no optional or heavy dependency."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import networkx as nx
import pytest

ROOT = Path(__file__).resolve().parents[2] / "gspnr_cli"

# stage -> the stages it may import (besides itself and the package root's errors/__version__)
ALLOWED = {
    "errors": set(),
    "jit": set(),
    "__main__": {"cli"},
    "model": {"errors"},
    "io": {"errors", "model"},
    "planning": {"errors", "jit", "model", "io"},
    "control": {"errors", "jit", "model", "io", "planning"},
    "simulation": {"errors", "jit", "model", "io", "planning", "control"},
    "evaluation": {"errors", "jit", "model", "io", "planning", "control"},
    "execution": {"errors", "jit", "model", "io", "planning", "control", "simulation"},
    "interop": {"errors", "jit", "model", "io", "planning", "control"},
    "sweep": {"errors", "jit", "model", "io", "planning", "control", "simulation", "evaluation"},
    "cli": {"errors", "jit", "model", "io", "planning", "control", "simulation", "evaluation", "execution", "interop",
            "sweep"},
}


def _modules() -> dict[str, Path]:
    mods = {}
    for p in ROOT.rglob("*.py"):
        parts = ("gspnr_cli",) + p.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _imports(name: str, path: Path, mods: dict[str, Path]) -> set[str]:
    """The package modules ``name`` imports (at any depth of its code, lazy imports included)."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
        else:
            continue
        out.update(t for t in targets if t in mods and t != name)
    return out


def _graph() -> nx.DiGraph:
    mods = _modules()
    g = nx.DiGraph()
    g.add_nodes_from(mods)
    for name, path in mods.items():
        for dep in _imports(name, path, mods):
            if dep != "gspnr_cli":  # the root only serves __version__ and lazy re-exports
                g.add_edge(name, dep)
    return g


def _stage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "root"


def test_no_import_cycles():
    cycles = list(nx.simple_cycles(_graph()))
    assert cycles == [], f"import cycles: {cycles}"


def test_lower_stages_never_import_higher_ones():
    bad = [(a, b) for a, b in _graph().edges
           if _stage(a) != _stage(b) and _stage(b) not in ALLOWED[_stage(a)]]
    assert bad == [], f"imports against the pipeline's order: {bad}"


def test_every_stage_is_known():
    assert {_stage(m) for m in _modules()} - {"root"} <= set(ALLOWED)


@pytest.mark.parametrize("name", ["load_net", "compose_mission", "explore", "build_mdp", "solve",
                                  "simulate", "evaluate", "Net", "GspnrError"])
def test_public_api_is_importable(name):
    import gspnr_cli

    assert callable(getattr(gspnr_cli, name))


def test_import_is_light():
    code = ("import sys, gspnr_cli, gspnr_cli.cli; "
            "print(sorted(m for m in ('rclpy', 'stormpy', 'matplotlib', 'scipy.sparse.linalg', 'dask', 'numba') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


# Modules allowed above MAX_LINES, each with its reason. A module not listed here that grows past
# the limit fails the test; one listed that shrinks below it must leave the list.
MAX_LINES = 600
LONG_MODULES = {
    "simulation/engine.py": "the compiled per-event loop is one kernel with its table-driven driver",
}


def test_no_module_is_longer_than_the_limit_without_a_reason():
    sizes = {str(p.relative_to(ROOT)): len(p.read_text(encoding="utf-8").splitlines()) for p in ROOT.rglob("*.py")}
    too_long = sorted(m for m, n in sizes.items() if n > MAX_LINES and m not in LONG_MODULES)
    assert too_long == [], f"modules over {MAX_LINES} lines with no stated reason: {too_long}"
    stale = sorted(m for m in LONG_MODULES if sizes.get(m, 0) <= MAX_LINES)
    assert stale == [], f"no longer over {MAX_LINES} lines (drop from LONG_MODULES): {stale}"


def test_io_imports_nothing_above_the_model():
    bad = sorted((a, b) for a, b in _graph().edges if _stage(a) == "io" and _stage(b) not in ("io", "errors", "model"))
    assert bad == [], f"io/ imports above the model: {bad}"


# Modules that define no ``__all__`` yet (issue 21), each to leave the list when it gets one.
# Every other module under gspnr_cli/ (but cli/ and private ``_*.py`` ones) lists in ``__all__``
# its public names and those other modules import from it.
NO_ALL_YET: set[str] = set()


def _all_modules() -> dict[str, Path]:
    """``folder/module.py`` -> path of every module that must define ``__all__``."""
    out = {}
    for p in ROOT.rglob("*.py"):
        rel = p.relative_to(ROOT)
        if rel.parts[0] == "cli" or (p.name.startswith("_") and p.name != "__init__.py"):
            continue
        out[rel.as_posix()] = p
    return out


def _top_level(body: list[ast.stmt]):
    """The module-level statements, those under a top-level ``if``/``try`` included."""
    for node in body:
        yield node
        if isinstance(node, (ast.If, ast.Try)):
            yield from _top_level(node.body + node.orelse + getattr(node, "finalbody", []) +
                                  [s for h in getattr(node, "handlers", []) for s in h.body])


def _all_names(path: Path) -> tuple[bool, list[str] | None, set[str]]:
    """Whether the module assigns ``__all__``, the names it lists (None when built by code, not
    literals), and the names the module level binds."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    has, names, bound = False, [], set()
    for node in _top_level(tree.body):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            bound.update((a.asname or a.name).split(".")[0] for a in node.names)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            bound.add(node.name)
        targets = (node.targets if isinstance(node, ast.Assign) else
                   [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else [])
        for t in targets:
            bound.update(n.id for n in ast.walk(t) if isinstance(n, ast.Name))
            if isinstance(t, ast.Name) and t.id == "__all__" and node.value is not None:
                has = True
                try:
                    value = ast.literal_eval(node.value)
                except ValueError:  # built by code (the package root's sorted(_API)): not checked by name
                    names = None
                    continue
                if names is not None:
                    names += list(value)
    return has, names, bound


def test_every_module_lists_its_public_names_in_all():
    found = {m: _all_names(p) for m, p in sorted(_all_modules().items())}
    missing = sorted(m for m, (has, _, _) in found.items() if not has and m not in NO_ALL_YET)
    assert missing == [], f"modules without __all__ (list their public names and those others import): {missing}"
    stale = sorted(m for m in NO_ALL_YET if m not in found or found[m][0])
    assert stale == [], f"define __all__ now or are gone (drop them from NO_ALL_YET): {stale}"
    unbound = sorted((m, n) for m, (_, names, bound) in found.items() for n in names or () if n not in bound)
    assert unbound == [], f"names in __all__ that the module neither defines nor imports: {unbound}"


def _names_imported_from(mods: dict[str, Path]) -> dict[str, set[tuple[str, str]]]:
    """Package module -> ``(name, importer)`` for every name another package module imports from
    it (``from gspnr_cli.x import a, b``, relative and lazy imports included; submodules and
    private ``_names`` left out)."""
    out: dict[str, set[tuple[str, str]]] = {}
    for importer, path in mods.items():
        pkg = importer if path.name == "__init__.py" else importer.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if not isinstance(node, ast.ImportFrom):
                continue
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            if base not in mods or base == importer:
                continue
            for a in node.names:
                if not a.name.startswith("_") and f"{base}.{a.name}" not in mods:
                    out.setdefault(base, set()).add((a.name, importer))
    return out


def test_names_other_modules_import_are_in_all():
    mods = _modules()
    listed = {name: _all_names(path)[1] for name, path in mods.items()
              if path in set(_all_modules().values())}  # cli/ modules (no __all__ rule) left out
    imported = _names_imported_from(mods)
    unlisted = sorted(f"{module}.{name} (imported by {importer})" for module, names in listed.items()
                      if names is not None  # built by code (the package root): not checked by name
                      for name, importer in imported.get(module, ()) if name not in names)
    assert unlisted == [], f"names other modules import but __all__ does not list: {unlisted}"
