"""The house's rules (issue 30), computed from the code: no import circle, no import that runs up
the rooms, at least five rooms, no module over 500 lines, no import of a module that is not there,
and derive/ importing nothing of the runtime.

The imports are read from the AST of every ``.py`` file of ``twip_codegen/`` and ``derive/``:
``import`` and ``from ... import`` at module level and inside functions (and classes, ``try:``
blocks, ...), relative and absolute, and ``importlib.import_module("literal")``; in the package's
``__init__.py`` also the lazy public names (its ``_LAZY`` table, which ``__getattr__`` imports on
first use).  ``from . import name``, where ``name`` is a submodule, is an edge to that submodule,
not to the package's ``__init__``; ``from pkg.mod import name``, where ``name`` is not a module, is
an edge to ``pkg.mod``.  Left out: imports under ``if TYPE_CHECKING:`` (they never run), and the
initialisation of parent packages that every import of a submodule implies (it runs down the tree,
never up a room).  ``twip_codegen/firmware/templates/`` is not package code (it is copied into the
exported bundle) and is skipped.

The rooms, lowest first (``RANKS``): ``core < model < sim < control < {studies, firmware, identify} < cli``.
An import from a room goes to the same room or a lower one; ``studies``, ``firmware`` and
``identify`` share a floor and none imports another.  control sits above sim because the robust design and the
controllers' certificates simulate closed loops; sim takes any law through the ``ControlLaw`` ABI
(a ctypes struct) and imports nothing of control.  Three modules stand outside the rooms
(``OUTSIDE``, with what each may import): the package's ``__init__`` (the public names: core
eagerly; model, sim, control, and the requests of studies and firmware lazily), ``__main__``
(``python -m twip_codegen``: cli) and ``_buildspec`` (read by CMakeLists.txt at configure time:
model's build rules).  A room may import one of them only from above every room that module may
import: ``cli`` takes ``__version__`` from the package's ``__init__``; ``model`` could not (the
``__init__`` loads control and the studies).

derive/ has floors of its own (``DERIVE_ORDER``, bottom to top: symbols, the physics, the paper
and its errata, the laws, code generation, the documents, ``__main__``): a module imports only
modules below it, at module level, and its packages' ``__init__`` files import nothing.

``python tests/test_layout.py`` prints the room graph (which room imports which, with the number
of module-to-module edges), the modules and lines per room, and what breaks a rule.

derive/'s reading of runtime files (the robot presets, strings naming the package) is checked on
its source text by ``tests/test_reference.py::test_derive_does_not_hash_or_read_runtime_files``;
:func:`test_derive_imports_nothing_of_the_runtime` here checks its imports (by the AST, every
module, subpackages included, ``import_module`` with a literal name too).
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "twip_codegen"
DERIVE = "derive"
# Rank of each room: an import may go to a room of lower rank, or to its own room.  Equal rank,
# different rooms: siblings, which do not import each other.
RANKS = {"core": 0, "model": 1, "sim": 2, "control": 3, "studies": 4, "firmware": 4, "identify": 4, "cli": 5}
# The modules outside the rooms and the rooms each may import.
OUTSIDE = {PACKAGE: {"core", "model", "sim", "control", "studies", "firmware"},
           f"{PACKAGE}.__main__": {"cli"},
           f"{PACKAGE}._buildspec": {"model"}}
NOT_CODE = (f"{PACKAGE}/firmware/templates",)
# derive/'s own floors, bottom to top: a module imports only modules before it in this list, and
# only at module level (derive runs once, at `make derive`: no import waits inside a function);
# the packages' __init__ files (derive, derive.laws, derive.codegen) import nothing.
DERIVE_ORDER = (
    # the ground floor: symbols, model assumptions, exact rational algebra, the reference robot
    "derive.symbols", "derive.assumptions", "derive.rational", "derive.reference", "derive.units",
    "derive.parameters3d",
    # the physics: eqs. (1)-(14), the 3-D model and its independent check
    "derive.freebody", "derive.eliminate", "derive.linearize", "derive.model3d", "derive.kane3d",
    # the paper as printed, and the errata (printed vs derived)
    "derive.paper", "derive.errata",
    # the laws and the estimator, as SymPy expressions
    "derive.laws.law", "derive.laws.smc", "derive.laws.ismc", "derive.laws.sta", "derive.laws.state_feedback",
    "derive.laws.registry", "derive.laws.estimator",
    # code generation: SymPy -> CasADi -> C
    "derive.codegen.translate", "derive.codegen.c_code", "derive.codegen.lanes", "derive.codegen.planar",
    "derive.codegen.physics3d", "derive.codegen.law_functions", "derive.codegen.functions",
    "derive.codegen.estimator",
    # the documents, and the entry point
    "derive.render", "derive.__main__",
)
MAX_LINES = 500
MIN_ROOMS = 5


@dataclass(frozen=True)
class Import:
    source: str          # the importing module
    target: str          # the absolute dotted name imported (a module of the tree, or external)
    line: int
    in_function: bool
    missing: str = ""    # what the tree lacks for this import to run ('' if nothing)

    def where(self) -> str:
        return f"line {self.line}" + (", inside a function" if self.in_function else "")


def modules(root: Path, package: str, skip: tuple[str, ...] = ()) -> dict[str, Path]:
    """Dotted name -> file of every module of ``root/package`` (``__init__`` is its package's name),
    leaving out the folders ``skip`` (paths relative to ``root``)."""
    found = {}
    for path in sorted((root / package).rglob("*.py")):
        relative = path.relative_to(root)
        if any(relative.is_relative_to(s) for s in skip) or "__pycache__" in relative.parts:
            continue
        parts = list(relative.with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        found[".".join(parts)] = path
    return found


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _resolve(name: str, known) -> str:
    """The longest prefix of ``name`` that is a module of the tree ('' if none)."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name


class _Imports(ast.NodeVisitor):
    def __init__(self, module: str, is_package: bool, known):
        self.module, self.known = module, known
        self.package = module if is_package else module.rpartition(".")[0]
        self.depth = 0
        self.found: list[Import] = []

    def _add(self, target: str, node: ast.AST, needs: str | None = None) -> None:
        """``needs``: the module of the tree the import reads (None: an external one)."""
        missing = needs if needs is not None and needs not in self.known else ""
        self.found.append(Import(self.module, target, node.lineno, self.depth > 0, missing))

    def _ours(self, name: str) -> bool:
        top = self.module.split(".")[0]
        return name == top or name.startswith(f"{top}.")

    def _function(self, node) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_If(self, node: ast.If) -> None:
        if _is_type_checking(node.test):        # never runs: only the else branch counts
            for child in node.orelse:
                self.visit(child)
        else:
            self.generic_visit(node)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(_resolve(alias.name, self.known) or alias.name, node,
                      alias.name if self._ours(alias.name) else None)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        base = self._relative(node.level, node.module) if node.level else node.module
        if base is None:                            # `from ...x import y` above the top package
            self.found.append(Import(self.module, "." * node.level + (node.module or ""), node.lineno,
                                     self.depth > 0, "package above the top one"))
            return
        for alias in node.names:
            candidate = f"{base}.{alias.name}" if base else alias.name
            # `from . import smc`: the submodule; `from .base import register`: the module base
            self._add(candidate if candidate in self.known else (_resolve(base, self.known) or base), node,
                      base if self._ours(base) else None)

    def _relative(self, level: int, module: str | None) -> str | None:
        """The absolute name of a relative import; None if it runs above the top package."""
        parts = self.package.split(".")
        if level - 1 >= len(parts):
            return None
        base = ".".join(parts[:len(parts) - (level - 1)])
        return f"{base}.{module}" if module else base

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        name = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
        if name == "import_module" and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            target = node.args[0].value
            if target.startswith("."):
                dots = len(target) - len(target.lstrip("."))
                target = self._relative(dots, target[dots:] or None) or target
            self._add(_resolve(target, self.known) or target, node, target if self._ours(target) else None)
        self.generic_visit(node)

    def visit_Assign(self, node: ast.Assign) -> None:
        # The package's lazy public names: `_LAZY = {name: "submodule", ...}` (entries may be
        # `**dict.fromkeys(names, "submodule")`), imported relative to the package by __getattr__.
        if any(isinstance(t, ast.Name) and t.id == "_LAZY" for t in node.targets) and isinstance(node.value, ast.Dict):
            for key, value in zip(node.value.keys, node.value.values):
                if key is None and isinstance(value, ast.Call) and len(value.args) == 2:
                    value = value.args[1]               # **dict.fromkeys(names, "submodule")
                if isinstance(value, ast.Constant) and isinstance(value.value, str):
                    target = f"{self.package}.{value.value}"
                    self._add(target, value, target)
        self.generic_visit(node)


def imports(root: Path, package: str, skip: tuple[str, ...] = ()) -> list[Import]:
    """Every import of every module of ``root/package`` (targets absolute; external ones too)."""
    known = modules(root, package, skip)
    found = []
    for name, path in known.items():
        visitor = _Imports(name, path.name == "__init__.py", known)
        visitor.visit(ast.parse(path.read_text(), str(path)))
        found += visitor.found
    return found


def graph(root: Path, package: str, skip: tuple[str, ...] = ()) -> dict[str, set[str]]:
    """Module -> the modules of the same tree it imports."""
    known = modules(root, package, skip)
    edges = {name: set() for name in known}
    for i in imports(root, package, skip):
        if i.target in known:
            edges[i.source].add(i.target)
    return edges


def tangles(edges: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module, and the modules that import
    themselves (Tarjan's algorithm, iterative)."""
    index, low, on_stack, stack, components = {}, {}, set(), [], []
    counter = 0
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = set()
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.add(member)
                        if member == node:
                            break
                    components.append(component)
            elif child not in index:
                index[child] = low[child] = counter
                counter += 1
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(edges.get(child, ())))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])
    return sorted((c for c in components if len(c) > 1 or min(c) in edges[min(c)]), key=min)


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """One circle (``[a, b, ..., a]``) through each tangle, from its first module."""
    return [_cycle_through(min(c), c, edges) for c in tangles(edges)]


def describe_cycles(tree: str, edges: dict[str, set[str]]) -> str:
    """A line per tangle: one circle, and the other modules of the tangle if there are more."""
    lines = []
    for component in tangles(edges):
        cycle = _cycle_through(min(component), component, edges)
        rest = sorted(component - set(cycle))
        lines.append(" -> ".join(cycle) + (f"  (in one tangle with {', '.join(rest)})" if rest else ""))
    return f"import circles in {tree}/:\n" + "\n".join(lines)


def _cycle_through(first: str, component: set[str], edges) -> list[str]:
    """The shortest path from ``first`` back to itself inside its component."""
    paths, seen = [[first]], set()
    while paths:
        path = paths.pop(0)
        for child in sorted(edges[path[-1]] & component):
            if child == first:
                return path + [first]
            if child not in seen:
                seen.add(child)
                paths.append(path + [child])
    raise AssertionError(f"no cycle through {first}")


def room(module: str, outside=OUTSIDE) -> str | None:
    """The room of a module (``twip_codegen.sim.simulate`` -> ``sim``); None for the modules
    outside the rooms."""
    parts = module.split(".")
    return None if module in outside or len(parts) < 2 else parts[1]


def broken_floors(root: Path, package: str = PACKAGE, ranks=RANKS, outside=OUTSIDE,
                  skip: tuple[str, ...] = NOT_CODE) -> list[str]:
    """Every import that runs up a room, across to a sibling, from a room to a module outside the
    rooms, or from an outside module to a room it may not use; and every module in no known room."""
    known = modules(root, package, skip)
    unknown = {name for name in known if name not in outside and room(name, outside) not in ranks}
    problems = [f"{name}: in no room (rooms: {', '.join(ranks)})" for name in sorted(unknown)]
    for i in imports(root, package, skip):
        if i.target not in known or i.source == i.target or {i.source, i.target} & unknown:
            continue
        src, dst = room(i.source, outside), room(i.target, outside)
        if src is None:
            if dst is not None and dst not in outside[i.source]:
                problems.append(f"{i.source} (outside the rooms) imports {i.target} ({dst}), {i.where()}; "
                                f"it may import {sorted(outside[i.source])}")
        elif dst is None:
            # an outside module stands for the rooms it may import: the package's __init__ (for
            # __version__) from cli or studies is fine, from model it would load control
            above = sorted(r for r in outside[i.target] if r != src and ranks[r] >= ranks[src])
            if above:
                problems.append(f"{i.source} ({src}) imports {i.target} (outside the rooms, which imports "
                                f"{', '.join(above)}), {i.where()}")
        elif src != dst and ranks[dst] >= ranks[src]:
            kind = "a sibling" if ranks[dst] == ranks[src] else "up"
            problems.append(f"{i.source} ({src}) imports {i.target} ({dst}: {kind}), {i.where()}")
    return problems


def derive_order_problems(root: Path, package: str = DERIVE, order=DERIVE_ORDER) -> list[str]:
    """What breaks derive/'s floors (:data:`DERIVE_ORDER`): a module that is in no place of the
    order, an import of a later module, an import inside a function, an import in a package's
    ``__init__``."""
    known = modules(root, package)
    packages = {name for name, path in known.items() if path.name == "__init__.py"}
    place = {name: i for i, name in enumerate(order)}
    problems = [f"{name}: in no place of DERIVE_ORDER" for name in known
                if name not in place and name not in packages]
    for i in imports(root, package):
        if i.target not in known:
            continue
        if i.source in packages:
            problems.append(f"{i.source} ({i.where()}): a package's __init__ imports {i.target}")
        elif i.in_function:
            problems.append(f"{i.source} ({i.where()}): imports {i.target} inside a function")
        elif i.target not in packages and place.get(i.target, -1) >= place.get(i.source, -1):
            problems.append(f"{i.source} ({i.where()}): imports {i.target}, which is not below it")
    return problems


def oversize(root: Path, package: str, skip: tuple[str, ...] = (), limit: int = MAX_LINES) -> list[tuple[str, int]]:
    """``(file, lines)`` of every module over ``limit`` lines, longest first."""
    long = [(str(path.relative_to(root)), len(path.read_text().splitlines()))
            for path in modules(root, package, skip).values()]
    return sorted(((f, n) for f, n in long if n > limit), key=lambda item: -item[1])


def subpackages(root: Path, package: str, skip: tuple[str, ...] = ()) -> list[str]:
    """The direct subpackages of ``package`` (folders with an ``__init__.py``)."""
    return sorted(p.parent.name for p in (root / package).glob("*/__init__.py")
                  if not any(p.relative_to(root).is_relative_to(s) for s in skip))


def runtime_imports(root: Path, package: str, runtime: str = PACKAGE) -> list[str]:
    """Every import of ``runtime`` from the modules of ``root/package``."""
    return [f"{i.source} imports {i.target}, {i.where()}" for i in imports(root, package)
            if i.target == runtime or i.target.startswith(f"{runtime}.")]


def unresolved(root: Path, package: str, skip: tuple[str, ...] = ()) -> list[str]:
    """Every import of the tree's own modules that names no module of the tree (a module moved
    or split away, a relative import with a dot too many): it fails when it runs."""
    return [f"{i.source} imports {i.target}, {i.where()}: no {i.missing}" for i in imports(root, package, skip)
            if i.missing]


def room_graph(root: Path = ROOT, package: str = PACKAGE) -> Counter:
    """``(importing room, imported room) -> number of module-to-module edges``, the modules outside
    the rooms under their own names."""
    counts = Counter()
    for source, targets in graph(root, package, NOT_CODE).items():
        for target in targets:
            src, dst = room(source) or source, room(target) or target
            if src != dst:
                counts[src, dst] += 1
    return counts


def print_room_graph(root: Path = ROOT, package: str = PACKAGE, out=sys.stdout) -> None:
    """What ``python tests/test_layout.py`` prints: the rooms with their modules and lines, which
    room imports which, and what breaks a rule."""
    known = modules(root, package, NOT_CODE)
    per_room = Counter(room(m) or m for m in known)
    lines = Counter()
    for name, path in known.items():
        lines[room(name) or name] += len(path.read_text().splitlines())
    order = sorted(per_room, key=lambda r: (RANKS.get(r, -1), r))
    print(f"{package}/: {len(known)} modules; per room (and the modules outside the rooms):", file=out)
    for r in order:
        print(f"  {r:<24} {per_room[r]:>3} modules {lines[r]:>6} lines", file=out)
    print("room imports (module-to-module edges):", file=out)
    counts = room_graph(root, package)
    for r in order:
        targets = sorted(((d, n) for (s, d), n in counts.items() if s == r), key=lambda t: (RANKS.get(t[0], -1), t[0]))
        print(f"  {r:<24} -> " + (", ".join(f"{d} ({n})" for d, n in targets) or "nothing"), file=out)
    for tree, skip in ((package, NOT_CODE), (DERIVE, ())):
        edges = graph(root, tree, skip)
        if tangles(edges):
            print(describe_cycles(tree, edges), file=out)
        for name, n in oversize(root, tree, skip):
            print(f"over {MAX_LINES} lines: {name} ({n})", file=out)
    for problem in broken_floors(root, package):
        print(f"floor: {problem}", file=out)


# --- the rules on this repository --------------------------------------------------------------

@pytest.mark.parametrize("tree", [PACKAGE, DERIVE])
def test_no_import_circle(tree):
    edges = graph(ROOT, tree, NOT_CODE)
    assert not tangles(edges), describe_cycles(tree, edges)


@pytest.mark.parametrize("tree", [PACKAGE, DERIVE])
def test_every_import_of_the_tree_names_one_of_its_modules(tree):
    # the other rules read only imports that resolve: one that names nothing would escape them
    found = unresolved(ROOT, tree, NOT_CODE)
    assert not found, "imports that fail when they run:\n" + "\n".join(found)


def test_imports_run_down_the_rooms():
    problems = broken_floors(ROOT)
    assert not problems, "imports against the rooms' order:\n" + "\n".join(problems)


def test_the_package_has_at_least_five_rooms():
    rooms = subpackages(ROOT, PACKAGE, NOT_CODE)
    assert len(rooms) >= MIN_ROOMS, rooms
    assert set(rooms) <= set(RANKS), f"subpackages in no room: {set(rooms) - set(RANKS)}"


@pytest.mark.parametrize("tree", [PACKAGE, DERIVE])
def test_no_module_over_500_lines(tree):
    long = oversize(ROOT, tree, NOT_CODE)
    assert not long, f"modules over {MAX_LINES} lines:\n" + "\n".join(f"{f}: {n}" for f, n in long)


def test_derive_imports_nothing_of_the_runtime():
    found = runtime_imports(ROOT, DERIVE)
    assert not found, "\n".join(found)


def test_derive_runs_down_its_floors():
    problems = derive_order_problems(ROOT)
    assert not problems, "derive/ against DERIVE_ORDER:\n" + "\n".join(problems)


def test_the_room_graph_prints():
    import io
    out = io.StringIO()
    print_room_graph(out=out)
    text = out.getvalue()
    assert all(f"  {r} " in text for r in RANKS), text


# --- each checker catches what it is for: small packages in tmp_path ---------------------------

def _write(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def _house(root: Path, extra: dict[str, str] | None = None) -> Path:
    """A package ``pkg`` with the rooms of :data:`RANKS` and an outside ``__init__`` and ``__main__``, all
    importing down, and ``extra`` files on top."""
    files = {f"pkg/{r}/__init__.py": "" for r in RANKS}
    files.update({
        "pkg/__init__.py": "from .core.errors import Oops\n_LAZY = {'Plant': 'model.plant'}\n",
        "pkg/__main__.py": "from .cli import main\n",
        "pkg/core/errors.py": "class Oops(Exception):\n    pass\n",
        "pkg/model/plant.py": "from ..core.errors import Oops\n",
        "pkg/sim/simulate.py": "from ..model import plant\nimport pkg.core.errors\n",
        "pkg/control/__init__.py": "from . import smc\nfrom .base import register\n",
        "pkg/control/base.py": "def register():\n    from ..sim.simulate import x\n",
        "pkg/control/smc.py": "from .base import register\n",
        "pkg/studies/report.py": "from ..control import base\nfrom pkg.sim import simulate\n",
        "pkg/firmware/export.py": "from ..control.smc import register\n",
        "pkg/cli/__init__.py": "from ..studies import report\nfrom ..firmware import export\n"
                               "from importlib import import_module\nimport_module('pkg.studies.report')\n",
    })
    files.update(extra or {})
    return _write(root, files)


def _floors(root: Path) -> list[str]:
    return broken_floors(root, "pkg", outside={"pkg": {"core", "model", "sim", "control"}, "pkg.__main__": {"cli"}},
                         skip=())



def test_a_house_that_keeps_the_rules_passes(tmp_path):
    _house(tmp_path)
    assert cycles(graph(tmp_path, "pkg")) == []
    assert _floors(tmp_path) == []
    assert len(subpackages(tmp_path, "pkg")) == len(RANKS)
    assert oversize(tmp_path, "pkg") == []
    assert unresolved(tmp_path, "pkg") == []


def test_from_package_import_submodule_is_an_edge_to_the_submodule(tmp_path):
    _house(tmp_path)
    edges = graph(tmp_path, "pkg")
    # `from . import smc` in control/__init__ is not a self-loop of the package
    assert edges["pkg.control"] == {"pkg.control.smc", "pkg.control.base"}
    assert edges["pkg.sim.simulate"] == {"pkg.model.plant", "pkg.core.errors"}
    assert edges["pkg"] == {"pkg.core.errors", "pkg.model.plant"}              # _LAZY counts
    assert "pkg.studies.report" in edges["pkg.cli"]                             # import_module too
    assert edges["pkg.control.base"] == {"pkg.sim.simulate"}                   # inside a function


def test_a_circle_is_found_and_printed(tmp_path):
    _house(tmp_path, {"pkg/model/a.py": "from . import b\n", "pkg/model/b.py": "def f():\n    from .a import g\n",
                      "pkg/model/c.py": "import pkg.model.c\n"})
    edges = graph(tmp_path, "pkg")
    assert cycles(edges) == [["pkg.model.a", "pkg.model.b", "pkg.model.a"], ["pkg.model.c", "pkg.model.c"]]
    assert describe_cycles("pkg", edges).splitlines()[1:] == ["pkg.model.a -> pkg.model.b -> pkg.model.a",
                                                              "pkg.model.c -> pkg.model.c"]


def test_a_circle_through_a_package_init_and_a_wider_tangle(tmp_path):
    _house(tmp_path, {"pkg/sim/__init__.py": "from .loop import run\n", "pkg/sim/loop.py": "from .. import sim\n",
                      "pkg/studies/a.py": "from . import b\n", "pkg/studies/b.py": "from . import a, c\n",
                      "pkg/studies/c.py": "from .a import x\n"})
    edges = graph(tmp_path, "pkg")
    assert cycles(edges) == [["pkg.sim", "pkg.sim.loop", "pkg.sim"],
                             ["pkg.studies.a", "pkg.studies.b", "pkg.studies.a"]]
    assert "pkg.studies.a -> pkg.studies.b -> pkg.studies.a  (in one tangle with pkg.studies.c)" \
        in describe_cycles("pkg", edges)


def test_an_upward_import_is_found(tmp_path):
    _house(tmp_path, {"pkg/core/files.py": "from ..model.plant import Oops\n"})
    problems = _floors(tmp_path)
    assert problems == ["pkg.core.files (core) imports pkg.model.plant (model: up), line 1"], problems


def test_an_upward_import_inside_a_function_is_found_but_not_under_type_checking(tmp_path):
    _house(tmp_path, {"pkg/model/robot.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                                            "    from ..sim import simulate\n"
                                            "def load():\n    from pkg.cli import main\n    return main\n"})
    problems = _floors(tmp_path)
    assert problems == ["pkg.model.robot (model) imports pkg.cli (cli: up), line 5, inside a function"], problems


def test_a_sibling_import_is_found(tmp_path):
    _house(tmp_path, {"pkg/studies/sensor_run.py": "from ..firmware import export\n",
                      "pkg/firmware/budget.py": "from pkg.studies.report import x\n"})
    assert sorted(_floors(tmp_path)) == [
        "pkg.firmware.budget (firmware) imports pkg.studies.report (studies: a sibling), line 1",
        "pkg.studies.sensor_run (studies) imports pkg.firmware.export (firmware: a sibling), line 1"]


def test_imports_to_and_from_the_outside_modules_are_checked(tmp_path):
    _house(tmp_path, {"pkg/__main__.py": "from .cli import main\nfrom .studies import report\n",
                      "pkg/model/version.py": "from .. import Oops\n",
                      "pkg/attic/__init__.py": ""})
    assert sorted(_floors(tmp_path)) == sorted([
        "pkg.__main__ (outside the rooms) imports pkg.studies.report (studies), line 2; it may import ['cli']",
        "pkg.model.version (model) imports pkg (outside the rooms, which imports control, sim), line 1",
        "pkg.attic: in no room (rooms: core, model, sim, control, studies, firmware, identify, cli)"])


def test_an_import_of_nothing_is_found(tmp_path):
    _house(tmp_path, {"pkg/__init__.py": "_LAZY = {**dict.fromkeys(('A', 'B'), 'model.gone'),\n"
                                         "         'Plant': 'model.plant'}\n",
                      "pkg/cli/run.py": "def f():\n    from ...core.errors import Oops\n"
                                        "from ..sim.gone import x\nimport pkg.core.gone\n"
                                        "from pkg.core import errors\n"})
    assert unresolved(tmp_path, "pkg") == [
        "pkg imports pkg.model.gone, line 1: no pkg.model.gone",
        "pkg.cli.run imports ...core.errors, line 2, inside a function: no package above the top one",
        "pkg.cli.run imports pkg.sim, line 3: no pkg.sim.gone",
        "pkg.cli.run imports pkg.core, line 4: no pkg.core.gone"]


def test_a_501_line_module_is_found(tmp_path):
    _house(tmp_path, {"pkg/sim/long.py": "x = 1\n" * 501, "pkg/sim/full.py": "x = 1\n" * 500,
                      "pkg/studies/longer.py": "x = 1\n" * 620})
    assert oversize(tmp_path, "pkg") == [("pkg/studies/longer.py", 620), ("pkg/sim/long.py", 501)]


def test_fewer_than_five_rooms_are_found(tmp_path):
    _write(tmp_path, {"pkg/__init__.py": "", "pkg/core/__init__.py": "", "pkg/model/__init__.py": "",
                      "pkg/templates/x.py": "", "pkg/sim.py": ""})
    assert subpackages(tmp_path, "pkg") == ["core", "model"]


def test_derive_importing_the_runtime_is_found(tmp_path):
    _write(tmp_path, {"drv/__init__.py": "", "drv/laws/__init__.py": "",
                      "drv/laws/smc.py": "def f():\n    from twip_codegen.model import robot\n",
                      "drv/render.py": "import twip_codegen\nimport sympy\n"})
    assert runtime_imports(tmp_path, "drv") == ["drv.laws.smc imports twip_codegen.model, line 2, inside a function",
                                                "drv.render imports twip_codegen, line 1"]


def test_derive_order_finds_a_later_module_a_function_import_and_an_init_import(tmp_path):
    order = ("d.a", "d.b")
    _write(tmp_path, {"d/__init__.py": "", "d/a.py": "", "d/b.py": "from . import a\n"})
    assert derive_order_problems(tmp_path, "d", order) == []
    _write(tmp_path, {"d/a.py": "from . import b\n"})
    assert [p for p in derive_order_problems(tmp_path, "d", order) if "not below it" in p], "an import up"
    _write(tmp_path, {"d/a.py": "", "d/b.py": "def f():\n    from . import a\n"})
    assert [p for p in derive_order_problems(tmp_path, "d", order) if "inside a function" in p]
    _write(tmp_path, {"d/b.py": "from . import a\n", "d/__init__.py": "from . import a\n"})
    assert [p for p in derive_order_problems(tmp_path, "d", order) if "__init__ imports" in p]
    _write(tmp_path, {"d/__init__.py": "", "d/c.py": ""})
    assert derive_order_problems(tmp_path, "d", order) == ["d.c: in no place of DERIVE_ORDER"]



# --- the same rules by another computation: import-linter (grimp's import graph) -----------------

def _lint_imports(cwd: Path, path: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` (import-linter, a dev dependency: never skipped) in ``cwd``, with ``path``
    first on the import path; its contracts are in ``cwd``'s pyproject.toml or .importlinter."""
    exe = Path(sys.executable).with_name("lint-imports")
    assert exe.is_file(), f"import-linter is not installed beside {sys.executable} (make setup installs it)"
    env = {**os.environ, "PYTHONPATH": str(path)}
    return subprocess.run([str(exe), "--no-cache"], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_import_linter_keeps_the_rooms_contract():
    # pyproject.toml's [tool.importlinter]: the rooms as layers (studies | firmware independent
    # siblings) and derive/ without the runtime; the AST walk above and grimp agree on this tree
    out = _lint_imports(ROOT, ROOT)
    assert out.returncode == 0 and "2 kept, 0 broken" in out.stdout, out.stdout + out.stderr


_CONTRACT = """[importlinter]
root_package = pkg

[importlinter:contract:rooms]
name = rooms
type = layers
containers =
    pkg
layers =
    cli
    studies | firmware
    control
    sim
    model
    core
"""


@pytest.mark.parametrize("extra", [
    {"pkg/sim/plant_up.py": "def f():\n    from ..control import base\n"},       # up, inside a function
    {"pkg/studies/cross.py": "from ..firmware import export\n"},                   # sibling
])
def test_import_linter_breaks_the_contract_where_the_ast_walk_finds_a_floor(tmp_path, extra):
    root = _house(tmp_path)
    (root / ".importlinter").write_text(_CONTRACT)
    assert _lint_imports(root, root).returncode == 0
    _write(root, extra)
    assert _floors(root), "the AST walk finds it"
    out = _lint_imports(root, root)
    assert out.returncode != 0 and "BROKEN" in out.stdout, out.stdout + out.stderr


if __name__ == "__main__":
    print_room_graph()
