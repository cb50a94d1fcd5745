"""Background jobs on a real server: identification from a stored run, followed, cancelled, refused."""

from __future__ import annotations

import httpx

from loadsim.physics.bench import load_bench
from tests.api.live import CHIRP_5S, wait_run_final, wait_until


def _finished_job(http: httpx.Client, job_id: str, timeout_s: float = 60.0) -> dict:
    return wait_until(
        lambda: (job := http.get(f"/jobs/{job_id}").json())["state"] in ("done", "failed", "cancelled") and job,
        timeout_s,
        what=f"job {job_id} to end",
    )


def test_friction_is_identified_from_a_stored_run_as_a_job(idle_bench, make_user, server):
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    started = http.post("/runs", json={"profile": CHIRP_5S})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]

    busy = http.post(f"/runs/{run_id}/identify/friction")
    assert busy.status_code == 409 and "has ended" in busy.json()["detail"]  # its samples are not complete yet
    run = wait_run_final(http, run_id, 60)
    assert run["state"] == "done"
    http.delete("/bench/lease")

    submitted = http.post(f"/runs/{run_id}/identify/friction")
    assert submitted.status_code == 202, submitted.text
    assert submitted.json()["kind"] == "identify_friction" and submitted.json()["state"] in ("queued", "running", "done")
    job = _finished_job(http, submitted.json()["id"])
    assert job["state"] == "done", job
    result = job["result"]
    configured = load_bench().cylinder.viscous_friction_n_s_per_mm  # the server's default bench
    assert result["run_id"] == run_id and result["samples"] > 1000
    print(f"\nfriction identified {result['viscous_friction_n_s_per_mm']:.3f} N s/mm (bench {configured:g}), R^2 {result['r_squared']:.3f}")
    assert abs(result["viscous_friction_n_s_per_mm"] - configured) < 0.25 * configured, result
    assert http.get("/jobs").json()[0]["id"] == job["id"]

    _, _, viewer = make_user("viewer")
    assert viewer.get(f"/jobs/{job['id']}").status_code == 200
    assert viewer.post(f"/runs/{run_id}/identify/friction").status_code == 403
    assert http.post(f"/jobs/{job['id']}/cancel").json()["detail"].startswith("job: cannot cancel while done")
    assert http.post("/runs/nope/identify/friction").status_code == 404
    assert http.get("/jobs/nope").status_code == 404
    assert server.client().get("/jobs").status_code == 401
