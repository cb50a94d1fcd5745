"""Layers (architecture.md): each package imports only the packages of the rows before its own,
and the API's routers are adapters over the services, never over each other nor storage."""

from __future__ import annotations

import ast
import importlib
import inspect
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
#: The pure layers (no I/O, no database, no clocks): those listed before the bench's I/O
#: boundary, and the plans' schema and criteria. A router may take their types, schemas and
#: constants to describe a request or a response; what it computes or stores goes through a service.
PURE = (*(name for row in LAYERS[: RANK["bench"]] for name in row), "plans")
IMPURE = ("bench", "runtime", "storage")


def imports(path: Path) -> list[tuple[int, str, str | None]]:
    """``(line, module, name)`` of every import in a source file, ``name`` what a from-import takes
    of ``module`` (None for a plain import); relative imports resolved against the package."""
    package = ".".join(("loadsim", *path.relative_to(PACKAGE).parent.parts))
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name, None) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = package.rsplit(".", node.level - 1)[0] if node.level else ""
            module = ".".join(part for part in (base, node.module) if part)
            found += [(node.lineno, module, alias.name) for alias in node.names]
    return found


def imported_modules(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every import, a from-import's names also as ``module.name`` (it may be a submodule)."""
    found = []
    for line, module, name in imports(path):
        found += [(line, module)] if name is None else [(line, module), (line, f"{module}.{name}")]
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


def router_problem(module: str, name: str | None) -> str | None:
    """Why a router may not import ``name`` of ``module`` (None: it may).

    A router imports the API's own modules (deps, schemas, downloads; never another router),
    the services (loadsim.server) and, by name, the types, schemas and constants of the pure
    layers; never storage, the runtime, the bench, reports or exports, nor a pure function.
    """
    target = _target(module)
    if target is None or target == "server" or (target == "api" and not module.startswith("loadsim.api.routes")):
        return None
    if target == "api":
        return "another router"
    if target not in PURE:
        return f"{target} is not for routers: call a service (loadsim.server)"
    if name is None:
        return "a whole module of a pure layer: import the types it needs by name"
    taken = getattr(importlib.import_module(module), name)
    if inspect.ismodule(taken) or inspect.isroutine(taken):
        return f"{name} computes, it is no type or constant: call a service (loadsim.server)"
    return None


def router_problems(routes: Path) -> list[str]:
    """Every import of the routers under ``routes`` that :func:`router_problem` refuses, as ``file:line: import: why``."""
    wrong = []
    for path in sorted(routes.glob("*.py")):
        if path.name == "__init__.py":
            continue
        for line, module, name in imports(path):
            problem = router_problem(module, name)
            if problem is not None:
                shown = module if name is None else f"{module}.{name}"
                wrong.append(f"{path.relative_to(routes.parent.parent)}:{line}: {shown}: {problem}")
    return wrong


def test_routers_call_services_only():
    wrong = router_problems(PACKAGE / "api" / "routes")
    assert wrong == [], "routers importing what is not theirs:\n" + "\n".join(wrong)


def test_the_router_rule_names_the_router_and_the_import(tmp_path, monkeypatch):
    """The rule itself: storage, the runtime, reports, another router, a pure function and a whole
    pure module are refused, each named; the services, the API's modules and pure types pass."""
    routes = tmp_path / "loadsim" / "api" / "routes"
    routes.mkdir(parents=True)
    (routes / "probe.py").write_text(
        "from loadsim.storage.models import Run\nfrom loadsim.runtime.states import BenchState\n"
        "from loadsim.reports import render_page\nfrom loadsim.api.routes import runs\n"
        "from loadsim.physics.saturation import check_profile\nimport loadsim.physics.bench\n"
        "from loadsim.server import runs\nfrom loadsim.api.deps import CurrentUser\n"
        "from loadsim.physics.bench import BenchConfig\nfrom loadsim.analysis.metric_registry import METRICS\n"
        "from loadsim.plans import PlanBody\nimport numpy\n"
        "def late():\n    from loadsim.storage.traces import load_samples\n"
    )
    monkeypatch.setattr(f"{__name__}.PACKAGE", tmp_path / "loadsim")
    wrong = router_problems(routes)
    assert [entry.split(": ")[0:2] for entry in wrong] == [
        ["api/routes/probe.py:1", "loadsim.storage.models.Run"],
        ["api/routes/probe.py:2", "loadsim.runtime.states.BenchState"],
        ["api/routes/probe.py:3", "loadsim.reports.render_page"],
        ["api/routes/probe.py:4", "loadsim.api.routes.runs"],
        ["api/routes/probe.py:5", "loadsim.physics.saturation.check_profile"],
        ["api/routes/probe.py:6", "loadsim.physics.bench"],
        ["api/routes/probe.py:14", "loadsim.storage.traces.load_samples"],
    ], "\n".join(wrong)


def test_the_pure_layers_are_pure():
    """What routers may take types of imports nothing of the bench, the runtime or storage."""
    wrong = [
        f"{path.relative_to(PACKAGE)}:{line}: {module}"
        for layer in PURE
        for path in sorted(PACKAGE.glob(f"{layer}/**/*.py")) + sorted(PACKAGE.glob(f"{layer}.py"))
        for line, module in imported_modules(path)
        if _target(module) in IMPURE
    ]
    assert wrong == [], "imports of the bench, the runtime or storage in a pure layer:\n" + "\n".join(wrong)


def test_the_walk_sees_every_kind_of_import(tmp_path, monkeypatch):
    """The check itself: plain, from, relative and nested (function-level) imports are all found."""
    layer = tmp_path / "loadsim" / "reports"
    layer.mkdir(parents=True)
    source = layer / "probe.py"
    source.write_text(
        "import loadsim.api.app\nfrom loadsim import api\nfrom ..api.schemas import unprocessable\n"
        "def late():\n    from loadsim.api.deps import client_address\n"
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
