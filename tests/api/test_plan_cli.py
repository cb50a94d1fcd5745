"""``loadsim plan run`` and examples/run_plan.py (the README's automation example) as
subprocesses against the live server, with an API token."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import pytest
import yaml

from tests.api.live import short_profile, unique

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "examples" / "run_plan.py"
README = REPO / "README.md"


@pytest.fixture
def api_token(make_user) -> str:
    _, _, http = make_user("operator")
    made = http.post("/auth/api-tokens", json={"name": "plan cli"})
    assert made.status_code == 201, made.text
    return made.json()["access_token"]


def plan_document(name: str, rms_upper_n: float) -> dict:
    criteria = [{"metric": "rms_error_n", "upper": rms_upper_n}, {"metric": "saturated_fraction", "equals": 0}]
    return {"name": name, "steps": [{"name": "short sine", "profile": short_profile(1.0), "criteria": criteria}]}


def loadsim(*args: str, timeout_s: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "loadsim.cli.main", *args], capture_output=True, text=True, timeout=timeout_s)


def test_plan_run_prints_verdicts_and_exits_by_them(server, api_token, idle_bench, tmp_path):
    name = unique("cli plan")
    path = tmp_path / "plan.yaml"
    path.write_text(yaml.safe_dump(plan_document(name, rms_upper_n=500)))
    report = tmp_path / "report.html"
    passed = loadsim(
        "plan", "run", str(path), "--server", server.base_url, "--token", api_token, "--report", str(report), "--timeout-s", "90"
    )
    lines = passed.stdout.splitlines()
    assert lines[0].startswith("execution ") and f"plan {name!r} (id " in lines[0] and "version 1), 1 step runs" in lines[0], passed.stdout
    assert lines[1].startswith("[1/1] short sine #1: passed (run ") and lines[1].endswith(", done)")
    assert lines[2].strip().startswith("rms_error_n = ") and lines[2].endswith("limit <= 500 N: PASS")
    assert lines[3].strip() == "saturated_fraction = 0; limit == 0: PASS"
    assert " passed: verdict pass (1 of 1 step runs passed)" in lines[4]
    assert passed.returncode == 0, passed.stderr
    assert lines[5] == f"report: {report} ({report.stat().st_size} bytes)"
    page = report.read_text()
    assert f"Test plan {name}: passed" in page and "short sine (repeat 1): passed" in page and "rms_error_n" in page

    # The same name again: a new version of that plan; a failing criterion exits 1.
    path.write_text(yaml.safe_dump(plan_document(name, rms_upper_n=1)))
    failed = loadsim("plan", "run", str(path), "--server", server.base_url, "--token", api_token, "--json")
    assert failed.returncode == 1, failed.stderr
    body = json.loads(failed.stdout)
    assert (body["state"], body["verdict"], body["plan_version"]) == ("failed", "fail", 2)
    assert body["steps"][0]["measurements"][0]["text"].endswith("limit <= 1 N: FAIL")
    again = loadsim("plan", "run", str(path), "--server", server.base_url, "--token", api_token, "--json")
    assert again.returncode == 1 and json.loads(again.stdout)["plan_version"] == 2  # the same document: no new version


def test_plan_run_aborts_an_execution_without_a_verdict_in_time(server, api_token, idle_bench, make_user, tmp_path):
    path = tmp_path / "long.yaml"
    document = plan_document(unique("cli timeout"), 500)
    document["steps"][0]["profile"] = short_profile(30.0)
    path.write_text(yaml.safe_dump(document))
    result = loadsim("plan", "run", str(path), "--server", server.base_url, "--token", api_token, "--timeout-s", "3")
    execution_id = result.stdout.split()[1].rstrip(":")
    assert (result.returncode, result.stderr) == (2, f"loadsim plan: no verdict within 3 s: execution {execution_id} aborted\n")
    _, _, viewer = make_user("viewer")
    execution = viewer.get(f"/executions/{execution_id}").json()
    assert (execution["state"], [s["state"] for s in execution["steps"]]) == ("aborted", ["aborted"])
    assert viewer.get(f"/runs/{execution['steps'][0]['run_id']}").json()["state"] == "aborted"


def test_plan_run_errors_are_one_line_and_exit_2(server, api_token, tmp_path):
    good = tmp_path / "plan.json"
    good.write_text(json.dumps(plan_document(unique("cli errors"), 500)))
    cases = [
        (["--token", "not-a-token"], "loadsim plan: GET /plans: HTTP 401: not authenticated"),
        (["--token", api_token, "--timeout-s", "0"], "loadsim plan: --timeout-s: must be above 0"),
    ]
    for extra, message in cases:
        result = loadsim("plan", "run", str(good), "--server", server.base_url, *extra)
        assert (result.returncode, result.stderr.strip(), result.stdout) == (2, message, "")
    bad = tmp_path / "bad.json"
    bad.write_text(
        json.dumps({"name": "x", "steps": [{"name": "s", "profile_key": "thesis/x", "criteria": [{"metric": "nope", "upper": 1}]}]})
    )
    result = loadsim("plan", "run", str(bad), "--server", server.base_url, "--token", api_token)
    assert result.returncode == 2 and result.stderr.startswith("loadsim plan: bad.json: steps.0.criteria.0.metric: unknown metric 'nope'")
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"name": "x", "steps": [{"name": "s", "profile_key": "thesis/no-such"}]}))
    result = loadsim("plan", "run", str(unknown), "--server", server.base_url, "--token", api_token)
    assert (result.returncode, result.stderr) == (
        2,
        "loadsim plan: POST /plans: HTTP 422: body.steps.0.profile_key: no library profile 'thesis/no-such'\n",
    )
    result = loadsim("plan", "run", str(good), "--server", "http://127.0.0.1:9", "--token", api_token)
    assert result.returncode == 2 and result.stderr.startswith("loadsim plan: cannot reach http://127.0.0.1:9/api/v1: ")
    assert "Traceback" not in result.stderr


def test_the_readme_shows_the_example_script_as_it_is():
    readme = README.read_text()
    section = readme[readme.index("## Test plans and automation") :]
    shown = section[section.index("```python\n") + len("```python\n") :]
    assert shown[: shown.index("```\n")] == EXAMPLE.read_text()


def test_the_readme_automation_example_runs_a_plan_and_downloads(server, api_token, idle_bench, tmp_path):
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(plan_document(unique("example"), 500)))
    environment = {**os.environ, "LOADSIM_SERVER": server.base_url, "LOADSIM_TOKEN": api_token}
    result = subprocess.run(
        [sys.executable, str(EXAMPLE), str(plan)], capture_output=True, text=True, timeout=120, cwd=tmp_path, env=environment
    )
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].startswith("execution ") and lines[0].endswith(": passed, verdict pass")
    assert lines[1] == "  short sine: passed" and lines[2].startswith("    rms_error_n = ")
    execution_id = lines[0].split()[1].rstrip(":")
    report = tmp_path / f"execution-{execution_id}.html"
    assert f"saved {report.name}" in lines and "<h1>Test plan " in report.read_text()
    (data,) = tmp_path.glob("run-*.h5")
    with h5py.File(data, "r") as h5:
        assert h5.attrs["samples"] == len(h5["force_n"]) > 0
