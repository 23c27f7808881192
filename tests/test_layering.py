"""The import layering of the project, read from the source with ast (nothing is imported):

- shotsim (the core) imports no other project package;
- no library package imports shotsim_cli;
- the package graph has no cycle, of any length;
- no module imports a private name (`_x`, or a `_module`) from another package;
- the modules of one package import each other without a cycle (function-local imports count; imports under
  `if TYPE_CHECKING:` and a package's `__init__` do not: the re-exports of an `__init__` are not a module's
  dependency on its siblings).

The checker is run on the project, and on trees with deliberate bad imports to show that it can fail.
"""
from __future__ import annotations

import ast
import functools
import shutil
from pathlib import Path

PKGS = ("shotsim", "sweeps", "results", "planner", "robot_link", "shotsim_cli")
CORE, CLI = "shotsim", "shotsim_cli"
ROOT = Path(__file__).resolve().parents[1]


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def imports(root: Path):
    """(package, imported module, imported names, 'file:line') for every absolute import of a project
    package from another one, anywhere in a module (function-local imports included)."""
    out = []
    for pkg in PKGS:
        for path in sorted((root / pkg).rglob("*.py")):
            where = path.relative_to(root).as_posix()
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
                if isinstance(node, ast.Import):
                    found = [(a.name, ()) for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    found = [(node.module, tuple(a.name for a in node.names))]
                else:
                    continue                       # relative imports stay inside their package
                for module, names in found:
                    top = module.split(".")[0]
                    if top in PKGS and top != pkg:
                        out.append((pkg, module, names, f"{where}:{node.lineno}"))
    return out


def _module_name(root: Path, path: Path) -> str:
    rel = path.relative_to(root).with_suffix("").parts
    return ".".join(rel[:-1] if rel[-1] == "__init__" else rel)


def _type_checking_nodes(tree) -> set:
    """ids of the nodes under `if TYPE_CHECKING:` (imports for annotations only)."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in node.body:
                skip.update(id(n) for n in ast.walk(sub))
    return skip


def module_graph(root: Path) -> dict:
    """{module: {modules of the same package it imports}} over every module file (not `__init__`), absolute
    and relative imports, function-local ones included; `from pkg import mod` counts as an import of pkg.mod."""
    graph = {}
    for pkg in PKGS:
        for path in sorted((root / pkg).rglob("*.py")):
            me = _module_name(root, path)
            if path.name == "__init__.py":
                continue
            tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
            skip = _type_checking_nodes(tree)
            is_module = lambda name: (root / Path(*name.split("."))).with_suffix(".py").is_file()
            for node in ast.walk(tree):
                if id(node) in skip:
                    continue
                if isinstance(node, ast.Import):
                    targets = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    base = node.module or ""
                    if node.level:
                        here = me.split(".")[:-1]
                        base = ".".join(here[:len(here) - node.level + 1] + ([base] if base else []))
                    targets = [f"{base}.{a.name}" if is_module(f"{base}.{a.name}") else base for a in node.names]
                else:
                    continue
                for t in targets:
                    if t.split(".")[0] == pkg and t != me and is_module(t):
                        graph.setdefault(me, set()).add(t)
    return graph


def cycles(graph: dict) -> list[list[str]]:
    """The strongly connected components of more than one package (Tarjan), each sorted."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def violations(root: Path) -> list[str]:
    """One line per broken rule (empty: the layering holds)."""
    bad, graph, first = [], {}, {}
    for pkg, module, names, where in imports(root):
        top = module.split(".")[0]
        graph.setdefault(pkg, set()).add(top)
        first.setdefault((pkg, top), where)
        private = [p for p in module.split(".")[1:] if _private(p)] + [n for n in names if _private(n)]
        if private:
            bad.append(f"{where}: imports private {', '.join(private)} from {module}")
    for (pkg, top), where in sorted(first.items()):
        if pkg == CORE:
            bad.append(f"{where}: the core shotsim imports {top}")
        if top == CLI:
            bad.append(f"{where}: library {pkg} imports shotsim_cli")
    for comp in cycles(graph):
        arrows = [f"{a}->{b} ({first[a, b]})" for a in comp for b in comp if (a, b) in first]
        bad.append(f"cycle between {', '.join(comp)}: {'; '.join(arrows)}")
    for comp in cycles(module_graph(root)):
        bad.append(f"module cycle: {' <-> '.join(comp)}")
    return bad


@functools.cache
def project_violations() -> tuple:
    """violations(ROOT), read once per process (the source tree does not change during the run)."""
    return tuple(violations(ROOT))


def test_project_layering():
    assert project_violations() == ()


def _tree(root: Path, files: dict) -> Path:
    for pkg in PKGS:
        (root / pkg).mkdir(parents=True, exist_ok=True)
        (root / pkg / "__init__.py").touch()
    for rel, text in files.items():
        (root / rel).write_text(text)
    return root


def test_checker_reports_every_kind_of_bad_import(tmp_path):
    clean = {"shotsim/core.py": "import numpy\nfrom shotsim import core\nfrom . import other\n",
             "planner/a.py": "from shotsim.core import f, __version__\n",
             "results/b.py": "import planner.a\n",
             "shotsim_cli/c.py": "from results import b\nfrom planner.a import g\n"}
    assert violations(_tree(tmp_path / "clean", clean)) == []
    bad = _tree(tmp_path / "bad", {
        **clean,
        "shotsim/core.py": "def f():\n    import sweeps.s\n",               # the core, inside a function
        "results/b.py": "from shotsim_cli.c import main\n",                 # a library using the CLI
        "planner/a.py": "from results.b import x\n",                        # planner -> results ...
        "sweeps/s.py": "from planner import a\n",                           # ... sweeps -> planner
        "results/d.py": "import sweeps.s\n",                                # ... results -> sweeps: a 3-cycle
        "robot_link/r.py": "from planner.a import _hidden\nimport planner._impl\n",   # private names
    })
    got = violations(bad)
    assert any(g.startswith("shotsim/core.py:2: the core shotsim imports sweeps") for g in got), got
    assert any(g.startswith("results/b.py:1: library results imports shotsim_cli") for g in got), got
    assert "robot_link/r.py:1: imports private _hidden from planner.a" in got, got
    assert "robot_link/r.py:2: imports private _impl from planner._impl" in got, got
    cyc = [g for g in got if g.startswith("cycle")]
    assert len(cyc) == 1 and cyc[0].startswith("cycle between planner, results, shotsim_cli, sweeps:"), cyc
    assert "planner->results (planner/a.py:1)" in cyc[0] and "sweeps->planner (sweeps/s.py:1)" in cyc[0]


def test_checker_fails_on_one_bad_import_in_a_copy_of_the_project(tmp_path):
    for pkg in PKGS:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    assert tuple(violations(tmp_path)) == project_violations()
    target = tmp_path / "results" / "analysis.py"
    lines = target.read_text().splitlines()
    target.write_text("\n".join(lines + ["from shotsim_cli.main import main  # a deliberate bad import", ""]))
    new = sorted(set(violations(tmp_path)) - set(project_violations()))
    where = f"results/analysis.py:{len(lines) + 1}"
    assert len(new) == 2 and new[1] == f"{where}: library results imports shotsim_cli", new
    assert new[0].startswith("cycle between ") and f"results->shotsim_cli ({where})" in new[0], new


def test_checker_reports_a_cycle_between_modules_of_one_package(tmp_path):
    """Within one package: a -> b -> c -> a (c's import inside a function, b's relative) is one cycle; the same
    tree with c's import moved under `if TYPE_CHECKING:` has none, nor has a package __init__ that re-exports
    from every module."""
    files = {"results/__init__.py": "from results.a import f\nfrom results.c import h\n",
             "results/a.py": "from results import b\n\ndef f():\n    return b.g()\n",
             "results/b.py": "from . import c\n\ndef g():\n    return c.h()\n",
             "results/c.py": "def h():\n    from results.a import f\n    return f\n",
             "results/d.py": "import results.a\n"}
    got = violations(_tree(tmp_path / "bad", files))
    assert got == ["module cycle: results.a <-> results.b <-> results.c"], got
    fixed = dict(files, **{"results/c.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                             "    from results.a import f\n\ndef h():\n    return 1\n"})
    assert violations(_tree(tmp_path / "good", fixed)) == []
    two = dict(files, **{"results/c.py": "def h():\n    return 1\n", "results/d.py": "from results.e import x\n",
                         "results/e.py": "from results.d import y\n"})
    assert violations(_tree(tmp_path / "two", two)) == ["module cycle: results.d <-> results.e"]
