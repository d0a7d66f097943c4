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
    file, relative imports resolved; ``from X import y`` counts as X and X.y."""
    names = []
    package = package.split(".")
    for node in ast.walk(ast.parse(source)):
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
