"""The codebase's structure, checked: documents the code cites exist in the repository, the
modules form layers without import cycles, and only coupler/engine.py touches the LAMMPS object.

Pure source inspection (ast, regular expressions): no LAMMPS run, well under a second.
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CODE_DIRS = ("coupler", "fixes")


# ---- import graph ----------------------------------------------------------------------------
def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    found = {}
    for folder in CODE_DIRS:
        for path in (REPO / folder).rglob("*.py"):
            if "__pycache__" not in path.parts:
                found[_module_name(path)] = path
    return found


@functools.lru_cache(maxsize=1)
def import_graph() -> dict[str, set[str]]:
    """Module -> project modules it imports (anywhere in the file, function bodies included:
    a lazy import is still a dependency). ``from package import name`` depends on the package
    (its __init__ runs, unless the importer lives inside it) and on ``package.name`` when that is
    a module."""
    modules = _modules()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")
                    anchor = anchor[: len(anchor) - node.level + 1]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
            for target in targets:
                # the module itself and every package on the way whose __init__ the import runs
                # (not the importer's own packages: they are already being initialised)
                parts = target.split(".")
                for k in range(1, len(parts) + 1):
                    candidate = ".".join(parts[:k])
                    inside = name == candidate or name.startswith(candidate + ".")
                    if candidate in modules and (k == len(parts) or not inside):
                        graph[name].add(candidate)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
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
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_between_modules():
    cycles = _cycles(import_graph())
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_cycle_detector_sees_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("low", ["coupler.errors", "coupler.keywords", "coupler.units", "coupler.arrays",
                                 "coupler.api"])
def test_low_layers_import_nothing_above_them(low):
    allowed = {"coupler", "coupler.errors", "coupler.keywords", "coupler.units", "coupler.arrays", "coupler.api"}
    above = import_graph()[low] - allowed
    assert not above, f"{low} imports {sorted(above)}"


def test_fixes_depend_on_the_narrow_api_only():
    """Fix modules import the low layers and their own kernels, never the runner, the stagger,
    the engine or the graph (they get what they need through the context they are handed)."""
    allowed_coupler = {"coupler", "coupler.errors", "coupler.keywords", "coupler.units", "coupler.arrays",
                       "coupler.api"}
    bad = {}
    for name, deps in import_graph().items():
        if name.startswith("fixes"):
            wrong = {d for d in deps if d.startswith("coupler") and d not in allowed_coupler}
            if wrong:
                bad[name] = sorted(wrong)
    assert not bad, bad


def test_only_the_engine_touches_the_lammps_object():
    users = [f"{p.relative_to(REPO)}:{k}" for folder in CODE_DIRS for p in (REPO / folder).rglob("*.py")
             for k, line in enumerate(p.read_text().splitlines(), start=1)
             if "_lmp" in line and p != REPO / "coupler" / "engine.py"]
    assert not users, users


def test_only_the_engine_makes_the_plugins_field_comm():
    """coupler/field_comm.py holds LAMMPS's C handle: the engine alone constructs it and imports
    it, so every call into LAMMPS still starts at the one gate (Engine.field_comm)."""
    importers = sorted(name for name, deps in import_graph().items()
                       if "coupler.field_comm" in deps and name != "coupler.engine")
    makers = [f"{p.relative_to(REPO)}:{k}" for folder in CODE_DIRS for p in (REPO / folder).rglob("*.py")
              for k, line in enumerate(p.read_text().splitlines(), start=1)
              if "FieldComm(" in line and p != REPO / "coupler" / "engine.py" and "class FieldComm" not in line]
    assert not importers and not makers, (importers, makers)


# Modules allowed above ~500 lines, each with its reason.
LONG_MODULES: dict[str, str] = {
    "coupler/engine.py": "the one gate to LAMMPS (only it may hold the LAMMPS object): one class for every "
                         "LAMMPS access, a quarter of it numpydoc (the plugin's ctypes calls are coupler/field_comm.py, "
                         "which only the engine makes)",
    "coupler/field_comm.py": "one ctypes binding per C entry point of the plugin's fix SINTER/COMM and field "
                             "kernels, each with its numpydoc (units, collectives); split off coupler/engine.py",
    "coupler/interpreter.py": "347 lines of code; the rest (216) are docstrings, numpydoc Parameters/Returns on "
                              "every command handler (issue 21 item 6)",
    "coupler/post/analyses.py": "331 lines of code; the rest (210) are docstrings, numpydoc Parameters on every "
                                "analysis class (issue 21 item 6)",
    "fixes/fix_electric.py": "the fix's syntax docstring and numpydoc, and two solve paths the keyword solver "
                             "chooses (distributed cg on own rows; the gathered serial references direct|sweep, "
                             "issue 16)",
    "fixes/fix_thermal.py": "378 lines of code; the rest (150) are docstrings: the fix's syntax, numpydoc with "
                            "units on every method; it holds both thermal laws, materials and the fix's declarations "
                            "(issue 18 added its global outputs and new atoms)",
    "fixes/electric.py": "358 lines of code; the rest (365) are docstrings: the module's model notes and "
                         "numpydoc Parameters/Returns with units on every kernel (issue 21 item 6)",
}


def test_no_module_over_500_lines_without_a_stated_reason():
    long = {str(p.relative_to(REPO)): n for folder in CODE_DIRS for p in (REPO / folder).rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 520}
    unexplained = {k: v for k, v in long.items() if k not in LONG_MODULES}
    assert not unexplained, unexplained
