"""Every endpoint says what it answers: a response model, a 204, or a declared non-JSON media type."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.routing import APIRoute

from loadsim.api.routes import MODULES, router


def _declares_what_it_answers(route: APIRoute) -> bool:
    if route.response_model is not None or route.status_code == 204:
        return True
    declared = route.responses.get(200, {})
    if "model" in declared:  # a fast raw Response with its model declared
        return True
    media_type = getattr(route.response_class, "media_type", "application/json")  # a DefaultPlaceholder: JSON
    media_types = set(declared.get("content", {})) | ({media_type} if isinstance(media_type, str) else set())
    return bool(media_types) and "application/json" not in media_types


def _openapi() -> dict:
    app = FastAPI()
    app.include_router(router, prefix="/api/v1")
    return app.openapi()


def test_every_endpoint_declares_its_response():
    routes = [r for m in MODULES for r in m.router.routes if isinstance(r, APIRoute)]
    operations = sum(len(ops) for ops in _openapi()["paths"].values())
    assert sum(len(r.methods) for r in routes) == operations  # the walk sees the whole API
    missing = [f"{sorted(r.methods)} {r.path}" for r in routes if not _declares_what_it_answers(r)]
    assert missing == []


def test_the_walk_catches_an_endpoint_without_a_model():
    probe = FastAPI()

    @probe.get("/bare")
    def bare():
        return {"anything": 1}

    route = next(r for r in probe.routes if isinstance(r, APIRoute))
    assert not _declares_what_it_answers(route)


def test_the_schema_gives_every_json_answer_a_schema():
    """In the OpenAPI document, no 200/201 JSON answer is an empty schema (what a missing model gives)."""
    empty = []
    for path, operations in _openapi()["paths"].items():
        for method, operation in operations.items():
            for code in ("200", "201"):
                schema = operation["responses"].get(code, {}).get("content", {}).get("application/json", {}).get("schema")
                if schema == {}:
                    empty.append(f"{method.upper()} {path} {code}")
    assert empty == []
