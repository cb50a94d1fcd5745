"""Fuzzing the OpenAPI document: no request makes the server answer 5xx.

Every operation gets ``$LOADSIM_FUZZ_EXAMPLES`` (default 25) random requests from its schema
(see tests/api/fuzz.py), sent with an admin API token. The fuzzer never holds the bench's
lease (taking and releasing it are left out), so whatever would move the bench (arm, start,
controller changes) is refused with 409 rather than run. ``$LOADSIM_FUZZ_SEED`` changes the
draw; a failure lists seed and requests to replay.
"""

from __future__ import annotations

import os
import random
import time

import httpx
import pytest

from tests.api.fuzz import Fuzzer, Finding, operations
from tests.api.live import API, settle

EXAMPLES = int(os.environ.get("LOADSIM_FUZZ_EXAMPLES", "25"))
SEED = int(os.environ.get("LOADSIM_FUZZ_SEED", "2014"))
#: Taking the lease would let the fuzzer start runs and change the controller.
EXCLUDED = {("POST", f"{API}/bench/lease"), ("DELETE", f"{API}/bench/lease")}
TIME_BUDGET_S = 300.0


@pytest.fixture(scope="module")
def fuzz_token(server) -> str:
    with server.client(server.admin_token) as admin:
        response = admin.post("/auth/api-tokens", json={"name": "fuzzer"})
    assert response.status_code == 201
    return response.json()["access_token"]


def test_fuzzing_every_operation_finds_no_server_error(server, fuzz_token):
    schema = httpx.get(f"{server.base_url}/openapi.json", timeout=30).json()
    ops = [op for op in operations(schema) if (op[0], op[1]) not in EXCLUDED]
    assert len(ops) >= 30
    with server.client(server.admin_token) as admin:
        settle(admin)
        assert admin.get("/bench").json()["lease"] is None
        runs_before = {r["id"] for r in admin.get("/runs", params={"limit": 500}).json()}
    log_mark = len(server.server.lines)
    fuzzer = Fuzzer(schema, random.Random(SEED))
    findings: list[Finding] = []
    counts: dict[int, int] = {}
    started = time.monotonic()

    def connect() -> httpx.Client:
        return httpx.Client(base_url=server.base_url, headers={"Authorization": f"Bearer {fuzz_token}"}, timeout=120)

    http = connect()
    try:
        for round_ in range(EXAMPLES):
            for method, path, op in ops:
                spec = fuzzer.request(method, path, op)
                body = spec.get("json", spec.get("content", spec.get("data")))
                url = f"{spec['url']}?{httpx.QueryParams(spec['params'])}"
                try:
                    response = http.request(**spec)
                except httpx.HTTPError as exc:  # a dropped connection is as bad as a 500
                    findings.append(Finding(method, url, body, None, repr(exc)))
                    response = None
                if response is None or response.status_code >= 500:
                    if response is not None:
                        findings.append(Finding(method, url, body, response.status_code, response.text))
                    http.close()  # uvicorn drops the connection after an unhandled error: start afresh
                    http = connect()
                    continue
                http.cookies.clear()
                counts[response.status_code] = counts.get(response.status_code, 0) + 1
                fuzzer.remember(response)
            if time.monotonic() - started > TIME_BUDGET_S:
                break
    finally:
        http.close()
    elapsed = time.monotonic() - started
    print(f"\n[{server.backend}] fuzz: {sum(counts.values())} requests in {elapsed:.1f} s (seed {SEED}, {round_ + 1} rounds): {dict(sorted(counts.items()))}")
    tracebacks = [line for line in server.server.lines[log_mark:] if "Traceback" in line or "Exception in ASGI" in line]
    assert not findings, f"seed {SEED}: {len(findings)} server errors:\n" + "\n".join(str(f) for f in findings[:15])
    assert not tracebacks, "".join(server.server.lines[log_mark:])[-5000:]

    with server.client(server.admin_token) as admin:  # the bench was never moved
        bench = admin.get("/bench").json()
        assert bench["state"] == "idle" and bench["lease"] is None
        assert {r["id"] for r in admin.get("/runs", params={"limit": 500}).json()} == runs_before
