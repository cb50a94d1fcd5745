"""The gate's tables agree with the routes: the endpoints it lets through without a user are
exactly those that need none, and every body limit names a real endpoint."""

from __future__ import annotations

from fastapi.routing import APIRoute

from loadsim.api.deps import get_signed_in
from loadsim.api.gate import MAX_BODY_BYTES, PUBLIC
from loadsim.api.routes import MODULES


def _needs_user(dependant) -> bool:
    return any(d.call is get_signed_in or _needs_user(d) for d in dependant.dependencies)


def _endpoints() -> dict[tuple[str, str], APIRoute]:
    found = {}
    for module in MODULES:
        for route in module.router.routes:
            if isinstance(route, APIRoute):
                found |= {(method, route.path): route for method in route.methods}
    return found


def test_the_public_endpoints_are_exactly_those_without_a_user():
    endpoints = _endpoints()
    assert len(endpoints) > 40
    assert {key for key, route in endpoints.items() if not _needs_user(route.dependant)} == PUBLIC


def test_every_body_limit_names_an_endpoint():
    assert set(MAX_BODY_BYTES) <= set(_endpoints())
