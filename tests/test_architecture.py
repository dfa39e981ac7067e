"""The module map of docs/architecture.md holds: no import cycle, no core module imports a
module above it, and no file or function grows past the size the project allows."""

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "warp_pcisph"

# The core, bottom to top: a module may import only modules of its own or a lower layer.
LAYERS = [
    {"errors", "version", "quiet", "inputs", "frame", "sph_kernels", "parallel", "filelock", "meshes", "mesh_shapes", "motion", "sizes"},
    {"neighbors", "boundary", "mesh_boundary", "mesh_escape", "moving_boundary", "sources", "stats", "timestep", "settle", "checkpoint",
     "surface", "surface.mesh", "surface.field", "surface.extract", "surface.smoothing", "surface.reconstructor"},
    {"model", "solvers.kernels"},
    {"solvers.base"},
    {"solvers.pcisph", "solvers.wcsph"},
    {"solvers"},
    {"simulation"},
    {"scene"},
    {"scene_scripts"},
]
# Above the core: export, validation, bench, cli and the package's __init__ may import any core module.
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


def test_core_modules_import_only_lower_layers():
    graph = _graph()
    layer_of = {m: k for k, layer in enumerate(LAYERS) for m in layer}
    for mod, deps in graph.items():
        if mod not in layer_of:
            continue
        for dep in deps:
            assert dep in layer_of, f"core module {mod} imports {dep}, which is above the core"
            assert layer_of[dep] <= layer_of[mod], f"{mod} (layer {layer_of[mod]}) imports {dep} (layer {layer_of[dep]})"


def test_every_core_module_has_a_layer():
    core_prefixes = ("solvers",)
    mods = set(_modules())
    layered = set().union(*LAYERS)
    above = {m for m in mods if m.split(".")[0] in ("export", "validation", "scenes", "data") or m in ("", "cli", "bench", "__main__")}
    missing = sorted(m for m in mods - layered - above if m.startswith(core_prefixes) or "." not in m)
    assert not missing, f"modules without a layer in this test (add them to LAYERS or to the layers above): {missing}"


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
