"""Background jobs on a real server: identification from a stored run, followed, cancelled, refused."""

from __future__ import annotations

import httpx
import pytest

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


def _run_done(http: httpx.Client) -> str:
    started = http.post("/runs", json={"profile": CHIRP_5S})
    assert started.status_code == 201, started.text
    assert wait_run_final(http, started.json()["id"], 60)["state"] == "done"
    return started.json()["id"]


def test_bench_parameters_are_fitted_to_stored_runs_as_a_heavy_job(idle_bench, make_user, server, admin):
    """POST /identify fits chosen keys to ended runs in a heavy job: refused while the bench runs,
    progress per iteration, the issue's JSON as result, cancel honoured, bad input a 422 naming the field;
    the fit validated on a run it did not use, and accepted (admin) as the bench's next version with its provenance."""
    _, _, http = make_user("operator")
    assert http.post("/bench/lease").status_code == 200
    first = _run_done(http)
    keys = ["valve.bandwidth_hz", "spring.stiffness_n_per_mm"]
    started = http.post("/runs", json={"profile": CHIRP_5S})
    assert started.status_code == 201, started.text
    refused = http.post("/identify", json={"run_ids": [first], "fit": keys})
    assert refused.status_code == 409 and "needs both cores" in refused.json()["detail"], refused.text
    assert wait_run_final(http, started.json()["id"], 60)["state"] == "done"
    second = started.json()["id"]
    unused = _run_done(http)
    http.delete("/bench/lease")

    submitted = http.post("/identify", json={"run_ids": [first, second], "fit": keys})
    assert submitted.status_code == 202, submitted.text
    assert submitted.json()["kind"] == "identify" and submitted.json()["heavy"] is True
    messages = set()

    def ended() -> dict | bool:
        job = http.get(f"/jobs/{submitted.json()['id']}").json()
        messages.add(job["message"])
        return job["state"] in ("done", "failed", "cancelled") and job

    job = wait_until(ended, 180, what="the fit to end")
    assert job["state"] == "done", job
    assert any(message.startswith("iteration ") for message in messages), messages
    result = job["result"]
    assert set(result) == {"parameters", "correlations", "residual_rms", "warnings", "start", "run_ids", "rest_run_id"}
    assert result["run_ids"] == [first, second] and result["rest_run_id"] is None
    bench = load_bench()  # the server's bench, which simulated the runs: the fit finds its own values
    for key, value in (("valve.bandwidth_hz", bench.valve.bandwidth_hz), ("spring.stiffness_n_per_mm", bench.spring.stiffness_n_per_mm)):
        estimate = result["parameters"][key]
        print(f"\n{key}: {estimate['value']:.4g} [{estimate['ci95'][0]:.4g}, {estimate['ci95'][1]:.4g}] (bench {value:g})")
        assert estimate["initial"] == value
        assert estimate["value"] == pytest.approx(value, rel=0.03)
        lo, hi = estimate["ci95"]
        assert abs(estimate["value"] - value) <= hi - lo  # within twice the half-width (one seed, see test_estimate)
    assert result["warnings"] == [], result["warnings"]

    validated = http.get(f"/jobs/{job['id']}/validation", params={"run_id": unused})
    assert validated.status_code == 200 and validated.headers["content-type"].startswith("text/html"), validated.text
    assert validated.headers["x-validation-passed"] == "true" and "Model validation" in validated.text
    used = http.get(f"/jobs/{job['id']}/validation", params={"run_id": first})
    assert used.status_code == 422 and used.json()["detail"][0]["loc"] == ["query", "run_id"], used.text

    before = http.get("/bench/config/versions").json()[-1]
    assert http.post(f"/jobs/{job['id']}/accept", json={}).status_code == 403  # an admin's decision
    accepted = admin.post(f"/jobs/{job['id']}/accept", json={"comment": "fitted to two chirps"})
    assert accepted.status_code == 201, accepted.text
    body = accepted.json()
    assert body["version"] == before["version"] + 1
    provenance = body["provenance"]
    assert (
        provenance["job_id"] == job["id"] and provenance["run_ids"] == [first, second] and provenance["from_version"] == before["version"]
    )
    for key in keys:
        section, name = key.split(".")
        assert provenance["diff"][key]["before"] == before["config"][section][name]
        assert provenance["diff"][key]["after"] == result["parameters"][key]["value"]
    assert body["figures_before"].keys() == body["figures_after"].keys() and body["figures_after"] != body["figures_before"]
    stored = http.get("/bench/config/versions").json()[-1]
    assert stored["version"] == body["version"] and stored["provenance"] == provenance and stored["comment"] == "fitted to two chirps"
    assert stored["config"]["valve"]["bandwidth_hz"] == result["parameters"]["valve.bandwidth_hz"]["value"]

    cancelled = http.post("/identify", json={"run_ids": [first], "fit": keys, "max_iterations": 200})
    assert cancelled.status_code == 202, cancelled.text
    assert http.post(f"/jobs/{cancelled.json()['id']}/cancel").status_code == 200
    assert _finished_job(http, cancelled.json()["id"])["state"] == "cancelled"
    refused = admin.post(f"/jobs/{cancelled.json()['id']}/accept", json={})
    assert refused.status_code == 409 and "only a finished fit" in refused.json()["detail"], refused.text

    for body, loc, fragment in (
        ({"run_ids": [first], "fit": ["valve.bandwith_hz"]}, ["body", "fit"], "'valve.bandwith_hz' is not a bench parameter"),
        ({"run_ids": [first, first], "fit": keys}, ["body", "run_ids"], "a run is given twice"),
        ({"run_ids": [], "fit": keys}, ["body", "run_ids"], "at least 1 item"),
        ({"run_ids": [first], "fit": keys, "max_iterations": 0}, ["body", "max_iterations"], "greater than or equal to 1"),
    ):
        response = http.post("/identify", json=body)
        assert response.status_code == 422, response.text
        detail = response.json()["detail"][0]
        assert detail["loc"] == loc and fragment in detail["msg"], detail
    assert http.post("/identify", json={"run_ids": ["nope"], "fit": keys}).status_code == 404
    _, _, viewer = make_user("viewer")
    assert viewer.post("/identify", json={"run_ids": [first], "fit": keys}).status_code == 403
