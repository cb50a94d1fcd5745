"""Schemathesis against the live server: no generated request gets a 5xx answer.

Runs only where schemathesis is installed (it is not a dependency of the project yet; the
suite's own fuzzer in test_openapi_fuzz.py always runs). Authenticated with an admin API
token, without the bench's lease: taking and releasing it are left out, so arming, starting
runs and changing the controller are all refused with 409.
"""

from __future__ import annotations

import pytest

schemathesis = pytest.importorskip("schemathesis")
hypothesis = pytest.importorskip("hypothesis")

from hypothesis import HealthCheck, settings

from tests.api.fuzz import Finding, known_bug
from tests.api.live import API

MAX_EXAMPLES = 20


@pytest.fixture(scope="module")
def st_token(fuzz_server) -> str:
    with fuzz_server.client(fuzz_server.admin_token) as admin:
        response = admin.post("/auth/api-tokens", json={"name": "schemathesis"})
    assert response.status_code == 201
    return response.json()["access_token"]


def test_no_generated_request_is_a_server_error(fuzz_server, st_token):
    """Each operation's positive and negative strategies, ``MAX_EXAMPLES`` cases each.

    The strategies are driven with ``@given`` here rather than by ``@schema.parametrize()``:
    schemathesis' pytest plugin renames test nodes in a way pytest 9 no longer allows.
    """
    from hypothesis import given
    from schemathesis import GenerationMode

    loaded = schemathesis.openapi.from_url(f"{fuzz_server.base_url}/openapi.json").exclude(path=f"{API}/bench/lease")
    findings: list[str] = []
    calls = {"n": 0}

    def check_for(operation, mode):
        @given(case=operation.as_strategy(generation_mode=mode))
        @settings(max_examples=MAX_EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True, database=None)
        def check(case):
            response = case.call(base_url=fuzz_server.base_url, headers={"Authorization": f"Bearer {st_token}"}, timeout=120)
            calls["n"] += 1
            url = str(response.request.url).removeprefix(fuzz_server.base_url)
            finding = Finding(case.method, url, getattr(case, "body", None), response.status_code, response.text)
            if response.status_code >= 500 and not known_bug(finding):
                findings.append(f"{mode.value}: {finding}")

        return check

    for result in loaded.get_all_operations():
        operation = result.ok()
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            try:
                check_for(operation, mode)()
            except hypothesis.errors.Unsatisfiable:  # nothing to break: no parameters, no body
                assert mode == GenerationMode.NEGATIVE, operation.label
    print(f"\n[{fuzz_server.backend}] schemathesis: {calls['n']} requests")
    assert not findings, "\n".join(findings[:15])
