"""The import structure, read from the sources with ``ast`` (nothing is imported):

* the orchestrator's rooms import each other only as the table ``ROOMS`` allows (cosim's own
  rooms as ``COSIM_ROOMS`` does), and every
  module of the orchestrator is in a room of the table;
* ``components`` imports nothing of the orchestrator;
* no import cycle between modules of ``orchestrator`` or of ``components``;
* ``benchmarks`` imports nothing from ``tests`` and ``tests`` nothing from ``benchmarks``.

Every import counts: at module level, inside functions, under ``if TYPE_CHECKING:``, relative
ones resolved, and ``importlib.import_module("literal")``. ``from a.b import c`` depends on the
module ``a.b.c`` when there is one, else on ``a.b`` (for a package: its ``__init__``).
"""

from __future__ import annotations

import ast
import itertools
from dataclasses import dataclass
from functools import cache
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("orchestrator", "components")
COMPONENTS = "components"  # the room name for every module of the components package
ANY = None

#: room of the orchestrator -> the other rooms its modules may import (``ANY``: every one).
#: A room is a sub-package (``orchestrator/cosim/``) or a top-level module (``orchestrator/cli.py``);
#: ``__init__`` is ``orchestrator/__init__.py``. A new room needs a line here.
BASE = frozenset({"errors", "paths", "fields", "files", "native", "definitions"})  # what every room may import
ROOMS: dict[str, frozenset[str] | None] = {
    "errors": frozenset(),
    "paths": frozenset(),
    "fields": frozenset({"errors"}),
    "files": frozenset({"errors"}),
    "definitions": frozenset({"errors"}),
    "native": frozenset(),
    "cosim": BASE | {COMPONENTS},
    "progress": BASE | {"cosim"},
    "logs": BASE | {"cosim"},
    "studies": BASE | {"logs", "cosim", "progress"},
    "interop": BASE | {"logs", "cosim", COMPONENTS},
    "sweeps": BASE | {"studies", "logs", "cosim", "progress"},
    "calibration": BASE | {"studies", "logs", "cosim", "progress"},
    "live": BASE | {"logs", "cosim"},
    "commands": ANY,
    "cli": ANY,
    "__init__": ANY,
    "__main__": ANY,
}
#: the rooms inside cosim (``orchestrator/cosim/<room>/`` or ``<room>.py``), from the vocabulary
#: every one shares up to the run that uses them all; each may import the rooms listed
COSIM_ROOMS: dict[str, frozenset[str]] = {
    "timebase": frozenset(),
    "status": frozenset(),
    "fmi": frozenset({"timebase", "status"}),
    "tables": frozenset({"timebase", "status", "fmi"}),
    "supervision": frozenset({"timebase", "status", "fmi"}),
    "slaves": frozenset({"timebase", "status", "fmi", "tables", "supervision"}),
    "run": frozenset({"timebase", "status", "fmi", "tables", "supervision", "slaves"}),
}


@dataclass(frozen=True)
class Import:
    importer: str  # module name
    target: str  # the module it depends on
    line: int

    def where(self, modules: dict[str, Path]) -> str:
        path = modules.get(self.importer)
        return f"{path.relative_to(ROOT) if path else self.importer}:{self.line}"


def module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_import_module(func: ast.expr) -> bool:
    if isinstance(func, ast.Attribute):
        return func.attr == "import_module" and isinstance(func.value, ast.Name) and func.value.id == "importlib"
    return isinstance(func, ast.Name) and func.id in ("import_module", "__import__")


def imports_of(
    name: str, is_package: bool, source: str, known: set[str], tops: tuple[str, ...] = PACKAGES
) -> list[tuple[str, int]]:
    """(module depended on, line) for every import in ``source`` of a module under ``tops``.
    ``name`` is the importing module, ``known`` every module name there is."""
    package = name if is_package else name.rpartition(".")[0]
    found: list[tuple[str, int]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".") if package else []
                if node.level > len(base):
                    raise ValueError(f"{name}:{node.lineno}: relative import beyond the top-level package")
                base = base[: len(base) - (node.level - 1)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            for alias in node.names:
                sub = f"{module}.{alias.name}"
                found.append((sub if sub in known else module, node.lineno))
        elif (
            isinstance(node, ast.Call)
            and _is_import_module(node.func)
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and not node.args[0].value.startswith(".")
        ):
            found.append((node.args[0].value, node.lineno))
    return [(target, line) for target, line in found if target.split(".")[0] in tops]


def existing(target: str, known: set[str]) -> str | None:
    """The module ``target`` runs: itself, or the longest existing package above it."""
    while target and target not in known:
        target = target.rpartition(".")[0]
    return target or None


@cache
def scan(tops: tuple[str, ...] = PACKAGES) -> tuple[dict[str, Path], tuple[Import, ...]]:
    """Every module under ``ROOT/<top>`` and every import of a module under ``tops``."""
    modules = {
        module_name(p): p for top in tops for p in sorted((ROOT / top).rglob("*.py")) if "__pycache__" not in p.parts
    }
    known = set(modules)
    imports = [
        Import(name, target, line)
        for name, path in modules.items()
        for target, line in imports_of(name, path.name == "__init__.py", path.read_text(), known, tops)
    ]
    return modules, tuple(imports)


def room(module: str) -> str:
    """The room of a module name: ``components`` for the components package, else the
    orchestrator's sub-package or top-level module it is in."""
    top, _, rest = module.partition(".")
    if top == COMPONENTS:
        return COMPONENTS
    return rest.split(".")[0] if rest else "__init__"


def rule_violations(imports, modules: dict[str, Path], rooms=ROOMS) -> list[str]:
    """One line per import of an orchestrator module that its room may not make."""
    out = []
    for imp in imports:
        if imp.importer.split(".")[0] != "orchestrator":
            continue
        mine, theirs = room(imp.importer), room(imp.target)
        allowed = rooms.get(mine, frozenset())
        if mine == theirs or allowed is ANY or theirs in allowed:
            continue
        may = ", ".join(sorted({mine} | allowed))
        out.append(f"{imp.where(modules)}: {imp.importer} imports {imp.target}: room '{mine}' may import only {may}")
    return out


def cosim_room(module: str) -> str | None:
    """The room inside cosim of a module name (``orchestrator.cosim.slaves.fmi2``: slaves)."""
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[:2] == ["orchestrator", "cosim"] else None


def cosim_violations(imports, modules: dict[str, Path]) -> list[str]:
    """One line per import between cosim's rooms that ``COSIM_ROOMS`` does not allow."""
    out = []
    for imp in imports:
        mine, theirs = cosim_room(imp.importer), cosim_room(imp.target)
        if mine is None or theirs is None or mine == theirs or theirs in COSIM_ROOMS.get(mine, ()):
            continue
        may = ", ".join(sorted({mine} | COSIM_ROOMS.get(mine, frozenset())))
        out.append(
            f"{imp.where(modules)}: {imp.importer} imports {imp.target}: cosim's room '{mine}' may import only {may}"
        )
    return out


def unknown_rooms(modules, rooms=ROOMS) -> list[str]:
    """One line per orchestrator module whose room is not in the table."""
    return sorted(
        {
            f"{modules[m].relative_to(ROOT)}: room '{room(m)}' is not in the table: add it to ROOMS in "
            f"tests/test_structure.py with the rooms it may import"
            for m in modules
            if m.startswith("orchestrator") and room(m) not in rooms
        }
    )


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Import cycles [m0, m1, ..., m0], one at a time until none is left (the standard library's
    topological sorter names one cycle per failure; its first edge is then cut)."""
    graph = {k: set(v) - {k} for k, v in graph.items()}
    found = []
    while True:
        try:
            TopologicalSorter(graph).prepare()
            return found
        except CycleError as exc:
            cycle = exc.args[1][::-1]  # the sorter lists it against the import direction
            found.append(cycle)
            graph[cycle[0]].discard(cycle[1])


def import_graph(imports, modules) -> tuple[dict[str, set[str]], dict[tuple[str, str], Import]]:
    """Module -> the modules it imports (self-imports left out), and the first import of each edge."""
    known = set(modules)
    graph: dict[str, set[str]] = {m: set() for m in modules}
    first: dict[tuple[str, str], Import] = {}
    for imp in imports:
        target = existing(imp.target, known)
        if target and target != imp.importer:
            graph[imp.importer].add(target)
            first.setdefault((imp.importer, target), imp)
    return graph, first


# -- the tree ------------------------------------------------------------------------------------


def test_the_scan_sees_the_tree():
    modules, imports = scan()
    assert "orchestrator.cli" in modules and "components.core.declare" in modules
    assert any(i.importer == "orchestrator.__main__" and i.target == "orchestrator.cli" for i in imports)
    assert any(i.importer.startswith("components.") and i.target.startswith("components.") for i in imports)


def test_every_orchestrator_module_is_in_a_room_of_the_table():
    modules, _ = scan()
    problems = unknown_rooms(modules)
    assert not problems, "\n".join(problems)


def test_the_orchestrator_rooms_import_only_what_the_table_allows():
    modules, imports = scan()
    problems = rule_violations(imports, modules)
    assert not problems, "imports against the dependency rule of the rooms:\n" + "\n".join(problems)


def test_every_cosim_module_is_in_a_room_of_the_cosim_table():
    modules, _ = scan()
    problems = sorted(
        f"{modules[m].relative_to(ROOT)}: cosim's room '{cosim_room(m)}' is not in COSIM_ROOMS"
        for m in modules
        if cosim_room(m) is not None and cosim_room(m) not in COSIM_ROOMS
    )
    assert not problems, "\n".join(problems)


def test_the_cosim_rooms_import_only_what_their_table_allows():
    modules, imports = scan()
    problems = cosim_violations(imports, modules)
    assert not problems, "imports against the dependency rule of cosim's rooms:\n" + "\n".join(problems)


def test_components_import_nothing_of_the_orchestrator():
    modules, imports = scan()
    problems = [
        f"{i.where(modules)}: {i.importer} imports {i.target}"
        for i in imports
        if i.importer.startswith(COMPONENTS) and i.target.split(".")[0] == "orchestrator"
    ]
    assert not problems, "components must not import the orchestrator:\n" + "\n".join(problems)


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycle(package):
    modules, imports = scan()
    graph, first = import_graph(imports, modules)
    found = [cycle for cycle in cycles(graph) if cycle[0].split(".")[0] == package]
    lines = []
    for cycle in found:
        lines.append(" -> ".join(cycle) + ":")
        lines += [f"    {first[a, b].where(modules)}: {a} imports {b}" for a, b in itertools.pairwise(cycle)]
    assert not found, f"import cycles in {package}:\n" + "\n".join(lines)


def test_benchmarks_import_nothing_from_tests():
    """Benchmarks stand alone; tests may use the benchmarks' independent references."""
    modules, imports = scan(("tests", "benchmarks"))
    problems = [
        f"{i.where(modules)}: {i.importer} imports {i.target}"
        for i in imports
        if i.importer.split(".")[0] == "benchmarks" and i.target.split(".")[0] == "tests"
    ]
    assert not problems, "\n".join(problems)


# -- the checks themselves, on made-up modules ---------------------------------------------------

KNOWN = {
    "orchestrator",
    "orchestrator.cosim",
    "orchestrator.cosim.scenario",
    "orchestrator.cosim.master",
    "orchestrator.logs",
    "orchestrator.logs.reader",
    "orchestrator.paths",
    "components",
    "components.core",
    "components.core.declare",
}
SOURCE = """
from __future__ import annotations
import os
import orchestrator.logs.reader as r
from typing import TYPE_CHECKING
from orchestrator.cosim import scenario, Thing
from . import master
from .. import paths
from ..logs.reader import read_log
from ..logs import *
if TYPE_CHECKING:
    from components.core.declare import Component

def f():
    from components import load
    import importlib
    importlib.import_module("orchestrator.logs")
    importlib.import_module(f"orchestrator.{os.name}")
"""


def test_imports_are_found_everywhere_and_resolved():
    found = imports_of("orchestrator.cosim.system", False, SOURCE, KNOWN)
    assert sorted(found, key=lambda f: f[1]) == [
        ("orchestrator.logs.reader", 4),
        ("orchestrator.cosim.scenario", 6),
        ("orchestrator.cosim", 6),
        ("orchestrator.cosim.master", 7),
        ("orchestrator.paths", 8),
        ("orchestrator.logs.reader", 9),
        ("orchestrator.logs", 10),
        ("components.core.declare", 12),
        ("components", 15),
        ("orchestrator.logs", 17),
    ]
    # in a package's __init__, "." is the package itself
    assert imports_of("orchestrator.cosim", True, "from . import master\nfrom .scenario import load\n", KNOWN) == [
        ("orchestrator.cosim.master", 1),
        ("orchestrator.cosim.scenario", 2),
    ]
    with pytest.raises(ValueError, match="beyond the top-level package"):
        imports_of("orchestrator.paths", False, "from .. import x\n", KNOWN)


def test_the_rule_refuses_an_upward_import_and_an_unknown_room():
    modules = {
        m: ROOT / (m.replace(".", "/") + ".py")
        for m in ("orchestrator.cosim.run.master", "orchestrator.logs.reader", "orchestrator.gadgets.thing")
    }
    imports = [
        Import("orchestrator.cosim.run.master", "orchestrator.logs.reader", 3),  # upward: refused
        Import("orchestrator.logs.reader", "orchestrator.cosim.run.master", 4),  # downward: fine
        Import("orchestrator.cosim.run.master", "components.core.declare", 5),  # cosim may use components
        Import("orchestrator.logs.reader", "components", 6),  # logs may not
        Import("orchestrator.paths", "orchestrator.errors", 7),  # leaves import no other module
        Import("orchestrator.cli", "orchestrator.studies.runner", 8),
    ]  # cli may import anything
    problems = rule_violations(imports, modules)
    assert [p.split(": ")[1] for p in problems] == [
        "orchestrator.cosim.run.master imports orchestrator.logs.reader",
        "orchestrator.logs.reader imports components",
        "orchestrator.paths imports orchestrator.errors",
    ]
    assert [p.split(":")[0] for p in unknown_rooms(modules)] == ["orchestrator/gadgets/thing.py"]


def test_the_cosim_rule_refuses_an_import_from_a_higher_room():
    modules = {
        m: ROOT / (m.replace(".", "/") + ".py")
        for m in ("orchestrator.cosim.run.master", "orchestrator.cosim.slaves.fmi2", "orchestrator.cosim.fmi.cache")
    }
    imports = [
        Import("orchestrator.cosim.slaves.fmi2", "orchestrator.cosim.run.master", 3),  # upward: refused
        Import("orchestrator.cosim.run.master", "orchestrator.cosim.slaves.fmi2", 4),  # downward: fine
        Import("orchestrator.cosim.fmi.cache", "orchestrator.cosim.timebase", 5),  # the vocabulary: fine
        Import("orchestrator.cosim.fmi.cache", "orchestrator.logs.reader", 6),
    ]  # not cosim's rule
    assert [p.split(": ")[1] for p in cosim_violations(imports, modules)] == [
        "orchestrator.cosim.slaves.fmi2 imports orchestrator.cosim.run.master"
    ]


def test_cycles_are_found_with_their_modules():
    def rotations(cycle):  # a cycle as the set of its edges
        return set(itertools.pairwise(cycle))

    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"f"}, "f": {"e"}, "g": {"a"}}
    assert sorted(map(rotations, cycles(graph)), key=sorted) == [
        {("a", "b"), ("b", "c"), ("c", "a")},
        {("e", "f"), ("f", "e")},
    ]
    assert all(len(c) > 2 and c[0] == c[-1] for c in cycles({"a": {"b", "c"}, "b": {"a", "c"}, "c": {"b"}}))
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set(), "d": {"d"}}) == []  # a module importing itself is no cycle
    chain = {f"m{i:05d}": {f"m{i + 1:05d}"} for i in range(5000)} | {"m05000": {"m00000"}}
    [cycle] = cycles(chain)
    assert len(cycle) == 5002
