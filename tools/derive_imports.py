"""The import graph of ``derive/`` from its source (an AST walk, so imports inside functions count
too), checked against the package's layer order: prints every module with what it imports and
fails on an import circle, an import that runs up the order, an import inside a function, a
package ``__init__`` that imports, or a module over 500 lines.

Usage: ``python tools/derive_imports.py [CHECKOUT]`` (exit status 1 on a finding).  Not a test yet.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(sys.argv[1]).resolve() if len(sys.argv) > 1 else Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "derive"
MAX_LINES = 500

# Bottom to top: a module may import only modules before it in this list.
ORDER = (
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


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_package(name: str) -> bool:
    return (ROOT.joinpath(*name.split(".")) / "__init__.py").is_file()


def is_module(name: str) -> bool:
    base = ROOT.joinpath(*name.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def imports(path: Path) -> list[tuple[str, int, bool]]:
    """``(module, line, inside_a_function)`` for every ``derive`` module ``path`` imports."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), str(path))
    nested = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            nested |= {id(n) for n in ast.walk(node) if n is not node}
    out = []
    for node in ast.walk(tree):
        inner = id(node) in nested
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno, inner) for a in node.names if a.name.split(".")[0] == "derive"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "derive":
                continue
            subs = [f"{target}.{a.name}" for a in node.names if is_module(f"{target}.{a.name}")]
            out += [(s, node.lineno, inner) for s in subs] if subs else [(target, node.lineno, inner)]
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (or a self-import)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def main() -> int:
    files = sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)
    graph: dict[str, set[str]] = {}
    sizes: dict[str, int] = {}
    problems = []
    for path in files:
        name = module_name(path)
        found = imports(path)
        graph[name] = {target for target, _, _ in found}
        lines = sizes[name] = len(path.read_text().splitlines())
        if lines > MAX_LINES:
            problems.append(f"{name}: {lines} lines (more than {MAX_LINES})")
        if path.name == "__init__.py":
            problems += [f"{name}:{line}: a package __init__ imports {target}" for target, line, _ in found]
            continue
        if name not in ORDER:
            problems.append(f"{name}: not in ORDER (give it its place in the layer order)")
            continue
        for target, line, inner in found:
            if inner:
                problems.append(f"{name}:{line}: imports {target} inside a function")
            if is_package(target):          # its __init__ imports nothing (checked above)
                continue
            if target not in ORDER:
                problems.append(f"{name}:{line}: imports {target}, which is not in ORDER")
            elif ORDER.index(target) >= ORDER.index(name):
                problems.append(f"{name}:{line}: imports {target}, which is not below it (an upward import)")
    for name in ORDER:
        if name not in graph:
            problems.append(f"{name}: in ORDER but no such module")
    def place(n):
        return (ORDER.index(n) if n in ORDER else -1, n)

    width = max(map(len, graph))
    for name in sorted(graph, key=place):
        print(f"{name:<{width}} {sizes[name]:4d}  -> {', '.join(sorted(graph[name], key=place)) or '-'}")
    circles = cycles(graph)
    problems += [f"import circle: {' <-> '.join(c)}" for c in circles]
    print(f"\n{len(graph)} modules, {sum(map(len, graph.values()))} imports between them, "
          f"{len(circles)} circles, {len(problems)} problems")
    for p in problems:
        print("  " + p)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
