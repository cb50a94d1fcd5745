"""Fuzzing the OpenAPI document: no request makes the server answer 5xx.

Every operation gets ``$LOADSIM_FUZZ_EXAMPLES`` (default 40) random requests from its schema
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

from tests.api.fuzz import Finding, Fuzzer, known_bug, operations
from tests.api.live import API, settle, short_profile, wait_bench_state, wait_run_final, wait_until

EXAMPLES = int(os.environ.get("LOADSIM_FUZZ_EXAMPLES", "40"))
SEED = int(os.environ.get("LOADSIM_FUZZ_SEED", "2014"))
#: Taking the lease would let the fuzzer start runs and change the controller; revoking
#: tokens would revoke its own.
EXCLUDED = {("POST", f"{API}/bench/lease"), ("DELETE", f"{API}/bench/lease"), ("DELETE", f"{API}/auth/tokens/{{token_id}}")}
TIME_BUDGET_S = 300.0


@pytest.fixture(scope="module")
def fuzz_token(fuzz_server) -> str:
    with fuzz_server.client(fuzz_server.admin_token) as admin:
        response = admin.post("/auth/api-tokens", json={"name": "fuzzer"})
    assert response.status_code == 201
    return response.json()["access_token"]


@pytest.fixture(scope="module")
def fuzz_runs(fuzz_server) -> list[str]:
    """Runs for the fuzzer's run ids: one done, one aborted early. The lease is released after."""
    with fuzz_server.client(fuzz_server.admin_token) as admin:
        assert admin.post("/bench/lease").status_code == 200
        try:
            done = admin.post("/runs", json={"profile": short_profile(1.5)}).json()["id"]
            wait_run_final(admin, done, 30)
            wait_bench_state(admin, "idle", 30)
            aborted = admin.post("/runs", json={"profile": short_profile(5.0)}).json()["id"]
            wait_until(lambda: admin.post(f"/runs/{aborted}/abort").status_code == 200, 10, interval_s=0.1, what="abort")
            wait_run_final(admin, aborted, 30)
        finally:
            admin.delete("/bench/lease")
        settle(admin)
    return [done, aborted]


def test_fuzzing_every_operation_finds_no_server_error(fuzz_server, fuzz_token, fuzz_runs):
    schema = httpx.get(f"{fuzz_server.base_url}/openapi.json", timeout=30).json()
    ops = [op for op in operations(schema) if (op[0], op[1]) not in EXCLUDED]
    assert len(ops) >= 30
    with fuzz_server.client(fuzz_server.admin_token) as admin:
        settle(admin)
        assert admin.get("/bench").json()["lease"] is None
        runs_before = {r["id"] for r in admin.get("/runs", params={"limit": 500}).json()}
    log_mark = len(fuzz_server.server.lines)
    fuzzer = Fuzzer(schema, random.Random(SEED))
    fuzzer.ids["run_id"].extend(fuzz_runs)
    findings: list[Finding] = []
    counts: dict[int, int] = {}
    started = time.monotonic()

    def connect() -> httpx.Client:
        return httpx.Client(base_url=fuzz_server.base_url, headers={"Authorization": f"Bearer {fuzz_token}"}, timeout=120)

    http = connect()
    try:
        for _ in range(EXAMPLES):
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
    print(
        f"\n[{fuzz_server.backend}] fuzz: {sum(counts.values())} requests in {elapsed:.1f} s (seed {SEED}, {EXAMPLES} rounds): {dict(sorted(counts.items()))}"
    )
    known = [f for f in findings if known_bug(f)]
    findings = [f for f in findings if not known_bug(f)]
    if known:
        print(f"[{fuzz_server.backend}] fuzz: {len(known)} instances of known bugs: {sorted({known_bug(f) for f in known})}")
    log = "".join(fuzz_server.server.lines[log_mark:])
    unexplained = log.count("Exception in ASGI application") - len(known)
    assert not findings, f"seed {SEED}: {len(findings)} server errors:\n" + "\n".join(str(f) for f in findings[:15])
    assert unexplained <= 0, log[-5000:]

    with fuzz_server.client(fuzz_server.admin_token) as admin:  # the bench was never moved, its worker lives
        bench = admin.get("/bench").json()
        assert bench["state"] == "idle" and bench["lease"] is None
        assert {r["id"] for r in admin.get("/runs", params={"limit": 500}).json()} == runs_before


OUT_OF_RANGE = [
    ("GET", "/profiles/9223372036854775808", {}),
    ("GET", "/profiles/2147483648", {}),  # PostgreSQL's INTEGER ends at 2**31 - 1
    ("GET", "/profiles/1", {"version": 2**31}),
    ("POST", "/profiles/9223372036854775808/check", {}),
    ("POST", "/profiles/2147483648/predict", {}),
    ("PUT", "/profiles/2147483648", {}),
    ("GET", "/runs", {"offset": 2**63}),
]


def test_out_of_range_integers_are_client_errors(fuzz_server, fuzz_token):
    """Ids, versions and offsets beyond the database's integers are refused (they were 500)."""
    codes = {}
    for method, path, params in OUT_OF_RANGE:
        body = short_profile() if method == "PUT" else None
        # One connection per request: uvicorn drops a connection after an unhandled error.
        response = httpx.request(
            method,
            f"{fuzz_server.base_url}{API}{path}",
            params=params,
            json=body,
            headers={"Authorization": f"Bearer {fuzz_token}"},
            timeout=30,
        )
        codes[(method, path, str(params))] = response.status_code
    assert all(code < 500 for code in codes.values()), codes


#: Requests whose strings PostgreSQL cannot take as they are (NUL characters; a VARCHAR(200)).
UNSTORABLE = [
    ("GET", "/runs", {"params": {"profile_name": "\x00"}}),
    ("GET", "/runs", {"params": {"state": "\x00"}}),
    ("POST", "/auth/api-tokens", {"json": {"name": "\x00"}}),
    ("POST", "/profiles", {"json": {"name": "\x00", "reference": [{"type": "hold", "duration_s": 1, "value": 0}]}}),
    ("POST", "/auth/token", {"data": {"username": "\x00", "password": "not-the-password"}}),
    ("POST", "/auth/token", {"data": {"username": "a" * 201, "password": "not-the-password"}}),
]


def test_strings_the_database_cannot_store_are_client_errors(fuzz_server, fuzz_token):
    """Strings PostgreSQL cannot take as sent are refused, not 500 (they were, on PostgreSQL)."""
    codes = {}
    for method, path, kwargs in UNSTORABLE:
        response = httpx.request(
            method, f"{fuzz_server.base_url}{API}{path}", headers={"Authorization": f"Bearer {fuzz_token}"}, timeout=30, **kwargs
        )
        codes[(method, path, repr(kwargs)[:60])] = response.status_code
    assert all(code < 500 for code in codes.values()), codes
