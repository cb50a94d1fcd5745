"""Run a test plan on a loadsim console and download its report and data (standard library only).

    python examples/run_plan.py --server http://127.0.0.1:8000 --token $LOADSIM_TOKEN plan.json --out results/
"""

import argparse
import json
import pathlib
import time
import urllib.error
import urllib.request

parser = argparse.ArgumentParser()
parser.add_argument("plan", type=pathlib.Path, help="the plan as JSON")
parser.add_argument("--server", required=True)
parser.add_argument("--token", required=True, help="an API token (POST /api/v1/auth/api-tokens)")
parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("."))
args = parser.parse_args()
api = args.server.rstrip("/") + "/api/v1"


def call(method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(api + path, data, method=method, headers={"Authorization": f"Bearer {args.token}", "Content-Type": "application/json"})
    with urllib.request.urlopen(request, timeout=60) as response:
        return response.read()


def download(path, name):
    try:
        (args.out / name).write_bytes(call("GET", path))
        print(f"saved {args.out / name}")
    except urllib.error.HTTPError as error:
        print(f"not available on this server ({error.code}): {path}")


plan = json.loads(call("POST", "/plans", json.loads(args.plan.read_text())))
execution = json.loads(call("POST", f"/plans/{plan['id']}/executions", {}))
while execution["state"] in ("running", "paused"):
    time.sleep(2)
    execution = json.loads(call("GET", f"/executions/{execution['id']}"))
print(f"execution {execution['id']}: {execution['state']}, verdict {execution['verdict']}")
for step in execution["steps"]:
    print(f"  {step['name']}: {step['state']}", *(m["text"] for m in step["measurements"]), sep="\n    ")
args.out.mkdir(parents=True, exist_ok=True)
download(f"/executions/{execution['id']}/report", f"execution-{execution['id']}.html")
for step in execution["steps"]:
    if step["run_id"]:
        download(f"/runs/{step['run_id']}/export?format=h5", f"run-{step['run_id']}.h5")
raise SystemExit(0 if execution["verdict"] == "pass" else 1)
