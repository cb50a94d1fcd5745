"""Layers (docs/architecture.md): storage, reports and exports never import the API."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import loadsim

PACKAGE = Path(loadsim.__file__).parent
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
