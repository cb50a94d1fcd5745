"""A mid-run PUT /bench/controller changes the run's settings in force, not the bench's: a change
that names only a feedforward path leaves the run's amplitude-phase control on (its state restarts
from the new seed, as a feedforward change asks), and the run records APC with its final state."""

from __future__ import annotations

import numpy as np

from loadsim.analysis.harmonics import harmonic_error_pct
from tests.api.live import wait_run_final, wait_until
from tests.api.test_amplitude_phase_run import FREQ_HZ, SINE_10HZ


def test_a_feedforward_change_mid_run_leaves_the_runs_apc_on(lease_holder):
    started = lease_holder.post("/runs", json={"profile": SINE_10HZ, "controller": {"amplitude_phase_control": {"enabled": True}}})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    wait_until(lambda: ((lease_holder.get("/bench").json()["run"] or {}).get("rows") or 0) >= 1000, 15, what="a second of the run")
    change = {"disturbance_ff": {"enabled": False}}
    changed = lease_holder.put("/bench/controller", json={"controller": change})
    assert changed.status_code == 200, changed.text
    in_force = changed.json()["controller"]
    assert in_force["amplitude_phase_control"]["enabled"] is True and in_force["disturbance_ff"]["enabled"] is False
    assert lease_holder.get("/bench").json()["controller"]["amplitude_phase_control"]["enabled"] is True

    run = wait_run_final(lease_holder, run_id, 60)
    assert run["state"] == "done"
    (entry,) = run["settings_history"]
    assert entry["change"] == change
    record = run["compensator"]
    assert record["method"] == "apc" and record["settings"]["enabled"] is True and record["drive_id"] is None
    final = record["final"]
    assert final["status"] in ("adapting", "converged") and final["held"] is False and final["cycles"] > 0
    max_gain, max_phase_deg = record["settings"]["max_gain"], record["settings"]["max_phase_deg"]
    assert 1 / max_gain <= final["gain"] <= max_gain and 1.0 < abs(final["phase_deg"]) <= max_phase_deg, final  # 10 Hz: a lead
    data = lease_holder.get(f"/runs/{run_id}/data", params={"channels": "force_ref_n,force_n,drive_n", "max_points": 200_000}).json()
    ref, force, drive = (np.asarray(data["channels"][name])[:4001] for name in ("force_ref_n", "force_n", "drive_n"))
    last = slice(3700, 4000)  # still compensating at the end: the drive differs from the target, the error is small
    assert np.max(np.abs(drive[last] - ref[last])) > 150.0
    assert harmonic_error_pct(ref[last], force[last], 0.001, FREQ_HZ) <= 2.0
