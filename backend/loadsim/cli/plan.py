"""``loadsim plan run FILE``: run a test plan on a console server, print each step's verdict.

The plan is created on the server, or becomes a new version of the plan of the same name
(unless that plan's latest version is the same document);
an execution starts, and each run of a step is printed with its measurements as it ends.
Exit status 0 on pass, 1 on fail (or an execution that ended without a verdict), 2 on a
usage, connection or HTTP error. Talks to the API over HTTP only (standard library).
"""

from __future__ import annotations

import json
import os
import time
import urllib.error
import urllib.request
from pathlib import Path

from loadsim.errors import ConfigError
from loadsim.plans import load_plan

__all__ = ["TOKEN_ENV", "run_plan"]

TOKEN_ENV = "LOADSIM_TOKEN"
API_PREFIX = "/api/v1"
POLL_S = 1.0
REQUEST_TIMEOUT_S = 120.0
_ENDED = ("passed", "failed", "error", "skipped", "aborted")


class _Api:
    """JSON requests with a bearer token; every failure is one ConfigError line."""

    def __init__(self, server: str, token: str):
        self.base = server.rstrip("/").removesuffix(API_PREFIX) + API_PREFIX
        self.token = token

    def _open(self, method: str, path: str, body=None):
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.base + path, data=data, method=method, headers={"Authorization": f"Bearer {self.token}"})
        if data is not None:
            request.add_header("Content-Type", "application/json")
        try:
            return urllib.request.urlopen(request, timeout=REQUEST_TIMEOUT_S)
        except urllib.error.HTTPError as exc:
            raise ConfigError(f"{method} {path}: HTTP {exc.code}: {_detail(exc)}") from None
        except (urllib.error.URLError, OSError) as exc:
            raise ConfigError(f"cannot reach {self.base}: {getattr(exc, 'reason', exc)}") from None

    def call(self, method: str, path: str, body=None):
        with self._open(method, path, body) as response:
            try:
                return json.loads(response.read())
            except (ValueError, OSError) as exc:
                raise ConfigError(f"{method} {path}: not a JSON answer ({exc})") from None

    def download(self, path: str, target: Path) -> int:
        """Write what GET ``path`` answers to ``target``; its size in bytes."""
        with self._open("GET", path) as response:
            try:
                with open(target, "wb") as out:
                    size = 0
                    while chunk := response.read(1 << 16):
                        out.write(chunk)
                        size += len(chunk)
            except OSError as exc:
                raise ConfigError(f"cannot write {target}: {exc.strerror or exc}") from None
        return size


def _detail(exc: urllib.error.HTTPError) -> str:
    try:
        detail = json.loads(exc.read()).get("detail")
    except (ValueError, AttributeError, OSError):
        return exc.reason or "error"
    if isinstance(detail, list):
        return "; ".join(f"{'.'.join(str(p) for p in d.get('loc', []))}: {d.get('msg')}" if isinstance(d, dict) else str(d) for d in detail)
    return str(detail)


def _fmt(value: float | None) -> str:
    return "none" if value is None else f"{value:.4g}"


def step_lines(step: dict, total: int) -> list[str]:
    """A finished run of a step: its verdict, then one line per measurement."""
    run = f" (run {step['run_id']}, {step['run_state']})" if step["run_id"] else ""
    lines = [f"[{step['index'] + 1}/{total}] {step['name']} #{step['repeat_index'] + 1}: {step['state']}{run}"]
    lines += [f"      {m['text']}" for m in step["measurements"]]
    if step["message"]:
        lines.append(f"      {step['message']}")
    return lines


def run_plan(args) -> tuple[dict, str, int]:
    token = args.token or os.environ.get(TOKEN_ENV, "")
    if not token:
        raise ConfigError(f"--token (or ${TOKEN_ENV}): an API token is needed")
    if args.timeout_s is not None and not args.timeout_s > 0:
        raise ConfigError("--timeout-s: must be above 0")
    plan = load_plan(args.file)
    api = _Api(args.server, token)
    say = (lambda line: None) if args.json else (lambda line: print(line, flush=True))
    body = plan.model_dump(mode="json")
    same = [p for p in api.call("GET", "/plans") if p["name"] == plan.name]
    latest = max(same, key=lambda p: p["id"]) if same else None
    if latest is None:
        stored = api.call("POST", "/plans", body)
    elif latest["body"] != body:
        stored = api.call("PUT", f"/plans/{latest['id']}", body)
    else:
        stored = latest  # unchanged: run the version there is
    execution = api.call("POST", f"/plans/{stored['id']}/executions", {"version": stored["version"]})
    eid = execution["id"]
    say(f"execution {eid}: plan {plan.name!r} (id {stored['id']}, version {stored['version']}), {len(execution['steps'])} step runs")
    deadline = None if args.timeout_s is None else time.monotonic() + args.timeout_s
    printed: set[int] = set()
    paused_at = None
    try:
        while True:
            execution = api.call("GET", f"/executions/{eid}")
            for step in execution["steps"]:
                if step["state"] in _ENDED and step["index"] not in printed:
                    printed.add(step["index"])
                    for line in step_lines(step, len(execution["steps"])):
                        say(line)
            if execution["state"] == "paused" and execution["current"] != paused_at:
                paused_at = execution["current"]
                say(f"paused: {execution['message']} (continue it in the console, or POST /executions/{eid}/continue)")
            if execution["state"] not in ("running", "paused"):
                break
            if deadline is not None and time.monotonic() > deadline:
                api.call("POST", f"/executions/{eid}/abort")
                raise ConfigError(f"no verdict within {args.timeout_s:g} s: execution {eid} aborted")
            time.sleep(POLL_S)
    except KeyboardInterrupt:
        api.call("POST", f"/executions/{eid}/abort")
        raise ConfigError(f"interrupted: execution {eid} aborted") from None
    say(f"execution {eid} {execution['state']}: verdict {execution['verdict'] or 'none'} ({execution['message']})")
    text = ""
    if args.report is not None:
        path = f"/executions/{eid}/report"
        try:
            size = api.download(path, args.report)
        except ConfigError as exc:
            if "HTTP 404" in str(exc):
                raise ConfigError(f"the server has no report for execution {eid} (GET {API_PREFIX}{path} answered 404)") from None
            raise
        text = f"report: {args.report} ({size} bytes)"
    return execution, text, 0 if execution["verdict"] == "pass" else 1
