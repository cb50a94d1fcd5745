"""Run a test plan on a loadsim console, wait for its verdict, download its report and data.

LOADSIM_SERVER=http://127.0.0.1:8000 LOADSIM_TOKEN=... python examples/run_plan.py plan.json
"""

import json
import os
import pathlib
import sys
import time
import urllib.error
import urllib.request

API = os.environ["LOADSIM_SERVER"].rstrip("/") + "/api/v1"
TOKEN = os.environ["LOADSIM_TOKEN"]  # an API token: POST /api/v1/auth/api-tokens


def call(method, path, body=None):
    data = None if body is None else json.dumps(body).encode()
    headers = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}
    with urllib.request.urlopen(urllib.request.Request(API + path, data, headers, method=method), timeout=60) as response:
        return response.read()


def save(path, filename):
    try:
        pathlib.Path(filename).write_bytes(call("GET", path))
        print("saved", filename)
    except urllib.error.HTTPError as error:
        print(f"not available ({error.code}): {path}")


plan = json.loads(call("POST", "/plans", json.loads(pathlib.Path(sys.argv[1]).read_text())))
execution = json.loads(call("POST", f"/plans/{plan['id']}/executions", {}))
while execution["state"] in ("running", "paused"):
    time.sleep(2)
    execution = json.loads(call("GET", f"/executions/{execution['id']}"))
print(f"execution {execution['id']}: {execution['state']}, verdict {execution['verdict']}")
for step in execution["steps"]:
    print(f"  {step['name']}: {step['state']}", *(m["text"] for m in step["measurements"]), sep="\n    ")
save(f"/executions/{execution['id']}/report", f"execution-{execution['id']}.html")
for step in execution["steps"]:
    if step["run_id"]:
        save(f"/runs/{step['run_id']}/export?format=h5", f"run-{step['run_id']}.h5")
sys.exit(0 if execution["verdict"] == "pass" else 1)
