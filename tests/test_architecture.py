"""The module map of docs/architecture.md holds: no import cycle, no core module imports a
module above it, and no file or function grows past the size the project allows."""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "warp_pcisph"

# Packages (and the few top-level modules), bottom to top: a module may import modules of its
# own package and of packages of a lower rank, never of a package of its rank or above. A new
# module in an existing package needs no edit here; a new package or top-level module does.
RANKS = {
    "errors": 0, "version": 0,
    "util": 1,
    "geometry": 2, "sph": 2,
    "boundary": 3, "surface": 3,
    "solvers": 4,
    "sim": 5,
    "motion": 6, "mesh_shapes": 6, "export": 6,
    "validation": 7, "render": 7,
    "cli": 8,
    "__main__": 9, "": 9,
    "scenes": 10, "data": 10,
}
MAX_TOP_LEVEL_MODULES = 8
MAX_FILE_LINES = 400
MAX_FUNCTION_LINES = 80


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PKG.rglob("*.py")}


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Every module of the package that ``name`` imports, at module level or inside functions.

    Names are relative to the package (``solvers.pcisph``; ``""`` is the package itself).
    """
    tree = ast.parse(path.read_text())
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    package = [p for p in package if p]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [a.name.split(".") for a in node.names if a.name.split(".")[0] == "warp_pcisph"]
            found = [f[1:] if f and f[0] == "warp_pcisph" else f for f in found]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)]
                mod = base + (node.module.split(".") if node.module else [])
            elif node.module and node.module.split(".")[0] == "warp_pcisph":
                mod = node.module.split(".")[1:]
            else:
                continue
            for a in node.names:  # `from . import inputs` imports a module; `from .x import y` imports x
                found.append(mod + [a.name] if ".".join(mod + [a.name]) in known else mod)
    out = set()
    for parts in found:
        dotted = ".".join(parts)
        if dotted in known and dotted != name:
            out.add(dotted)
    return out


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {name: _imports(name, path, known) for name, path in mods.items()}


def test_no_import_cycle():
    graph = _graph()
    state: dict[str, int] = {}

    def visit(node, stack):
        state[node] = 1
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycle = stack[stack.index(dep):] + [dep] if dep in stack else [node, dep]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, stack + [dep])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def _rank(module: str) -> int:
    return RANKS[module.split(".")[0]]


def test_packages_import_only_lower_ranks():
    for mod, deps in _graph().items():
        top = mod.split(".")[0]
        for dep in deps:
            if dep.split(".")[0] == top and top:
                continue  # inside one package
            assert _rank(dep) < _rank(mod), f"{mod} (rank {_rank(mod)}) imports {dep} (rank {_rank(dep)})"


def test_every_package_has_a_rank():
    missing = sorted({m.split(".")[0] for m in _modules()} - set(RANKS))
    assert not missing, f"packages or top-level modules without a rank in this test: {missing}"


def test_few_top_level_modules():
    top = sorted(p.name for p in PKG.glob("*.py"))
    assert len(top) <= MAX_TOP_LEVEL_MODULES, f"{len(top)} modules at the top of warp_pcisph/: {top}"


def test_file_and_function_sizes():
    too_long = []
    for name, path in _modules().items():
        lines = path.read_text().splitlines()
        if len(lines) > MAX_FILE_LINES:
            too_long.append(f"{path.relative_to(PKG)}: {len(lines)} lines")
        for node in ast.walk(ast.parse("\n".join(lines))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    too_long.append(f"{path.relative_to(PKG)}:{node.lineno} {node.name}(): {n} lines")
    assert not too_long, "over the size limits: " + "; ".join(too_long)


def test_every_package_is_installed():
    """pyproject's explicit package list must name every package folder (else an installed copy lacks it)."""
    import re

    text = (PKG.parent / "pyproject.toml").read_text()
    listed = set(re.findall(r'"(warp_pcisph[\w.]*)"', text.split("packages = [", 1)[1].split("]", 1)[0]))
    folders = {"warp_pcisph" + ("." + ".".join(p.parent.relative_to(PKG).parts) if p.parent != PKG else "")
               for p in PKG.rglob("__init__.py")}
    assert folders <= listed, f"missing from pyproject's packages: {sorted(folders - listed)}"
