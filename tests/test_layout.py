"""The package's layout rules, read from the source: the simulator core never imports the tools."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# The core: airmesh_warp/*.py, the geometry core, the kernels and the scenes. __main__.py is the
# ``python -m airmesh_warp`` entry point of the command line, not part of the core.
CORE = [p for p in (ROOT / "airmesh_warp").glob("*.py") if p.name != "__main__.py"]
CORE += [*(ROOT / "airmesh_warp" / "geometry").glob("*.py"), *(ROOT / "kernels").glob("*.py"), *(ROOT / "scenes").glob("*.py")]


def _package_of(path: Path) -> str:
    """The dotted package a core file belongs to once installed (kernels/ and scenes/ map into airmesh_warp)."""
    rel = path.relative_to(ROOT).parent.parts
    return ".".join(("airmesh_warp",) + rel[1:] if rel[:1] == ("airmesh_warp",) else ("airmesh_warp",) + rel)


def imported_modules(source: str, package: str) -> list[str]:
    """Absolute names of every module that ``source`` (a module of ``package``) imports, anywhere in the
    file but under ``if TYPE_CHECKING``, relative imports resolved; ``from X import y`` counts as X and X.y."""
    names = []
    package = package.split(".")
    tree = ast.parse(source)
    # imports for annotations only (``if TYPE_CHECKING:``) never run, so they make no cycle
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If) and getattr(block.test, "id", "") == "TYPE_CHECKING"
                   for stmt in block.body for n in ast.walk(stmt)}
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            names += [base] + [f"{base}.{a.name}" for a in node.names]
    return names


def _is_tools(name: str) -> bool:
    return name == "airmesh_warp.tools" or name.startswith("airmesh_warp.tools.")


def test_core_never_imports_the_tools():
    assert len(CORE) > 30, "the core's files were not found"
    offenders = {
        str(p.relative_to(ROOT)): [n for n in imported_modules(p.read_text(encoding="utf-8"), _package_of(p)) if _is_tools(n)]
        for p in CORE
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_scan_sees_every_form_of_import():
    source = "from ..tools import cli\nfrom ..tools.common import resolve_device\nimport airmesh_warp.tools.sweep\nfrom . import measures\n"
    names = imported_modules(source, _package_of(ROOT / "airmesh_warp" / "geometry" / "x.py"))
    assert [n for n in names if _is_tools(n)] == [
        "airmesh_warp.tools", "airmesh_warp.tools.cli", "airmesh_warp.tools.common", "airmesh_warp.tools.common.resolve_device",
        "airmesh_warp.tools.sweep",
    ]
    assert "airmesh_warp.geometry.measures" in names


def _module_name(path: Path) -> str:
    return _package_of(path) if path.name == "__init__.py" else f"{_package_of(path)}.{path.stem}"


def import_cycles() -> list[list[str]]:
    """The package's import cycles (every import, inside functions too): strongly connected components."""
    files = [*(ROOT / "airmesh_warp").rglob("*.py"), *(ROOT / "kernels").glob("*.py"), *(ROOT / "scenes").glob("*.py")]
    modules = {_module_name(p): p for p in files}
    graph = {}
    for name, path in modules.items():
        deps = set()
        for n in imported_modules(path.read_text(encoding="utf-8"), _package_of(path)):
            while n and n not in modules:
                n = n.rpartition(".")[0]
            if n and n not in (name, "airmesh_warp"):  # the package's own __init__ (its version, its API) is no cycle
                deps.add(n)
        graph[name] = deps
    index, low, stack, cycles = {}, {}, [], []

    def visit(v):  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycle():
    assert import_cycles() == []


def test_no_module_over_600_lines():
    files = [*(ROOT / "airmesh_warp").rglob("*.py"), *(ROOT / "kernels").glob("*.py"), *(ROOT / "scenes").glob("*.py")]
    sizes = {str(p.relative_to(ROOT)): len(p.read_text(encoding="utf-8").splitlines()) for p in files}
    assert len(sizes) > 40
    assert {k: n for k, n in sizes.items() if n > 600} == {}
