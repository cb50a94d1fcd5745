"""A worker run's compensator: a stored drive played (the loop follows it, the target stays the
profile's reference; no online compensator beside it), and the record of what ran with its final
state, kept before the reset of an abort."""

import numpy as np
import pytest

from loadsim.bench.simulated import SimulatedBench
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile, load_profile, sample_profile
from loadsim.runtime.journal import read_journal
from loadsim.runtime.runspec import encode_drive
from loadsim.runtime.worker import CommandError, Worker
from tests.compensators import worker_run
from tests.conftest import BENCHES, REPO

CHIRP = Profile.model_validate({
    "name": "played chirp", "fade_in_s": 0.2, "fade_out_s": 0.2,
    "reference": [{"type": "chirp", "duration_s": 1.5, "amplitude": 1500.0, "start_hz": 1, "end_hz": 8, "sweep": "linear"}],
})  # fmt: skip
SINE = Profile.model_validate({"name": "sine", "reference": [{"type": "sine", "duration_s": 3.0, "amplitude": 1500.0, "freq_hz": 10.0}]})


@pytest.fixture
def worker(tmp_path):
    bench = load_bench(BENCHES / "metu-2014.yaml")
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    return worker


def _start(worker, drive, controller=None):
    run = {"profile": CHIRP.model_dump(mode="json"), "drive_id": 5, "drive": encode_drive(drive), "controller": controller or {}}
    return worker.command("start", {"run": run})["run_id"]


def test_the_loop_follows_the_drive_and_the_target_stays_the_reference(worker, tmp_path):
    reference = sample_profile(CHIRP, worker.period_s).reference
    drive = 1.2 * reference
    run_id = _start(worker, drive)
    while worker.run is not None:
        if worker.run_rows == reference.size - 20:  # a feedforward change is fine (so late it leaves the force alone); a compensator is not
            worker.command("set_controller", {"controller": {"disturbance_ff": {"enabled": False}}})
            with pytest.raises(CommandError, match="plays a stored drive"):
                worker.command("set_controller", {"controller": {"peak_valley_control": {"enabled": True}}})
        worker.tick()
    journal = read_journal(tmp_path / f"{run_id}.journal")
    record = journal.record(worker.period_s)
    n = reference.size
    np.testing.assert_array_equal(record.channel("force_ref_n")[:n], reference.astype(np.float32))
    np.testing.assert_array_equal(record.channel("drive_n")[:n], drive.astype(np.float32))
    plain, _ = worker_run(tmp_path / "plain", CHIRP, {})
    rms = [np.sqrt(np.mean(r.channel("force_true_n")[:n] ** 2)) for r in (record, plain)]
    assert rms[0] / rms[1] == pytest.approx(1.2, rel=0.02)  # the force followed the drive, 1.2 x the target
    assert journal.trailer["end_state"] == "done"
    assert journal.trailer["compensator"] == {"method": "drive", "settings": None, "final": {}}
    assert journal.header["spec"]["drive_id"] == 5


@pytest.mark.parametrize(
    ("size", "controller", "reason"),
    [
        (-1, {}, "the drive has"),
        (0, {"amplitude_phase_control": {"enabled": True}}, "no online compensator"),
    ],
)
def test_a_drive_that_does_not_fit_the_run_is_refused_before_anything_starts(worker, tmp_path, size, controller, reason):
    reference = sample_profile(CHIRP, worker.period_s).reference
    with pytest.raises(CommandError, match=reason):
        _start(worker, reference[: reference.size + size], controller)
    assert worker.run is None and worker.state == "idle" and not list(tmp_path.glob("*.journal"))


def test_peak_valley_control_records_its_final_corrections(tmp_path):
    profile = load_profile(REPO / "profiles" / "cyclic" / "cyclic-5kn-1hz-preload-2kn.yaml")
    _, worker = worker_run(tmp_path, profile, {"peak_valley_control": {"enabled": True}})
    record = worker.last_run["compensator"]
    assert record["method"] == "pvc" and record["settings"]["enabled"] is True
    final = record["final"]
    assert final["status"] == "converged" and final["held"] is False and final["cycles"] >= 19
    assert final["amplitude_correction"] != 0.0 and final["mean_correction_n"] != 0.0
    assert abs(final["peak_error_n"]) < 0.01 * 5000 and abs(final["valley_error_n"]) < 0.01 * 5000


def test_an_aborted_run_records_the_state_apc_had_before_its_reset(tmp_path):
    _, worker = worker_run(tmp_path, SINE, {}, at_tick=200, change={"amplitude_phase_control": {"enabled": True}}, abort_at=2000)
    record = worker.last_run["compensator"]
    assert worker.last_run["end_state"] == "aborted"
    assert record["method"] == "apc" and record["settings"]["enabled"] is True  # switched on mid-run
    final = record["final"]
    assert final["cycles"] > 10 and final["status"] in ("adapting", "converged") and final["held"] is False
    assert final["gain"] != 1.0 and final["phase_deg"] != 0.0


def test_a_run_without_a_compensator_records_none(tmp_path):
    _, worker = worker_run(tmp_path, SINE, {})
    assert worker.last_run["compensator"] == {"method": "none", "settings": None, "final": {}}
