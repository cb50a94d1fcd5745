"""Layers (architecture.md): each package imports only the packages of the rows before its own,
and the API's routers are adapters over the services, never over each other."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import loadsim

PACKAGE = Path(loadsim.__file__).parent
#: architecture.md's layer table, lowest first; a row's packages may import each other. Row 0
#: holds the package's shared modules (errors, units of the record channels, lifecycles, logs).
LAYERS: tuple[tuple[str, ...], ...] = (
    ("__init__", "errors", "jsonsafe", "channels", "lifecycle", "logs", "compiled"),
    ("profiles",),
    ("physics",),
    ("controller",),
    ("analysis",),
    ("bench",),
    ("runtime",),
    ("storage",),
    ("plans", "campaigns"),
    ("reports", "exports"),
    ("server",),
    ("api",),
    ("cli",),
)
RANK = {name: row for row, names in enumerate(LAYERS) for name in names}
BELOW_API = ("storage", "reports", "exports")


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every import in a source file; relative imports resolved against the package."""
    package = ".".join(("loadsim", *path.relative_to(PACKAGE).parent.parts))
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(part for part in (base, node.module) if part)
            found += [(node.lineno, module)] + [(node.lineno, f"{module}.{alias.name}") for alias in node.names]
    return found


def _is_api(module: str) -> bool:
    return module == "loadsim.api" or module.startswith("loadsim.api.")


@pytest.mark.parametrize("layer", BELOW_API)
def test_no_api_import_below_the_api(layer):
    files = sorted((PACKAGE / layer).rglob("*.py"))
    assert files, f"no sources under {layer}/"
    wrong = [
        f"{path.relative_to(PACKAGE)}:{line}: {module}" for path in files for line, module in imported_modules(path) if _is_api(module)
    ]
    assert wrong == [], "imports of loadsim.api below the API layer:\n" + "\n".join(wrong)


def _top(path: Path) -> str:
    """The layer a source file belongs to: its package under loadsim, or its module's name."""
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else path.stem


def _target(module: str) -> str | None:
    """The layer an imported module belongs to, or None outside loadsim."""
    if module != "loadsim" and not module.startswith("loadsim."):
        return None
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def test_every_source_file_is_in_a_layer():
    assert {_top(path) for path in PACKAGE.rglob("*.py")} <= set(RANK)


def test_no_package_imports_a_higher_layer():
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        own = RANK[_top(path)]
        for line, module in imported_modules(path):
            target = _target(module)
            if target is not None and target in RANK and RANK[target] > own:
                wrong.append(f"{path.relative_to(PACKAGE)}:{line}: {module} ({target} is above {_top(path)})")
    assert wrong == [], "imports of a higher layer:\n" + "\n".join(wrong)


def test_routers_use_services_not_other_routers():
    routes = PACKAGE / "api" / "routes"
    wrong = [
        f"{path.relative_to(PACKAGE)}:{line}: {module}"
        for path in sorted(routes.glob("*.py"))
        if path.name != "__init__.py"
        for line, module in imported_modules(path)
        if module.startswith("loadsim.api.routes") or module.startswith(("loadsim.runtime.worker", "loadsim.bench"))
    ]
    assert wrong == [], "routers importing other routers or the machine directly:\n" + "\n".join(wrong)


def test_the_walk_sees_every_kind_of_import(tmp_path, monkeypatch):
    """The check itself: plain, from, relative and nested (function-level) imports are all found."""
    layer = tmp_path / "loadsim" / "reports"
    layer.mkdir(parents=True)
    source = layer / "probe.py"
    source.write_text(
        "import loadsim.api.app\nfrom loadsim import api\nfrom ..api.schemas import unprocessable\n"
        "def late():\n    from loadsim.api.deps import audit\n"
    )
    monkeypatch.setattr(f"{__name__}.PACKAGE", tmp_path / "loadsim")
    assert sorted({line for line, module in imported_modules(source) if _is_api(module)}) == [1, 2, 3, 5]


def test_numba_is_imported_only_through_the_compiled_module():
    """loadsim.compiled sets numba's cache directory before numba loads; no module goes round it."""
    wrong = [
        f"{path.relative_to(PACKAGE)}:{line}"
        for path in sorted(PACKAGE.rglob("*.py"))
        if path.name != "compiled.py"
        for line, module in imported_modules(path)
        if module == "numba" or module.startswith("numba.")
    ]
    assert wrong == [], "numba imported directly: " + ", ".join(wrong)
