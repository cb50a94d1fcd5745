"""The one-loop rule: the worker and the offline simulator run the very same step."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from loadsim.analysis.predict import predict
from loadsim.bench.simulated import SimulatedBench
from loadsim.channels import SIGNALS
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile, load_profile
from loadsim.runtime.external_load import open_external
from loadsim.runtime.journal import read_journal
from loadsim.runtime.ring import TraceRing
from loadsim.runtime.worker import Worker
from tests.conftest import BENCHES, REPO
from tests.virtual_loads import fmu_profile

THESIS = REPO / "profiles" / "thesis"


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "loadsim.cli.main", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize(
    ("name", "overrides", "load_aware_ff"),
    [
        ("thesis/loading-3kn-5hz", [], None),
        ("thesis/disturbance-rejection", [], None),
        ("thesis/loading-3kn-5hz", ["io.command_delay_ticks=2", "io.measurement_delay_ticks=3"], None),
        ("thesis/loading-3kn-5hz", ["controller.period_s=0.0005"], None),
        ("thesis/disturbance-rejection", ["controller.period_s=0.00025", "io.command_delay_ticks=4"], None),
        ("hil/spring-300n-per-mm-2hz", [], None),
        ("hil/hinge-table-manoeuvre", ["io.command_delay_ticks=1", "io.measurement_delay_ticks=2"], None),
        ("hil/spring-300n-per-mm-2hz", [], True),
        ("hil/hinge-table-manoeuvre", ["io.command_delay_ticks=1", "io.measurement_delay_ticks=2"], True),
        (
            "thesis/disturbance-rejection",
            ["test_article.model=active", "test_article.rate_limit_mm_s=180", "io.measurement_delay_ticks=2"],
            None,
        ),
        ("cyclic/cyclic-5kn-1hz-preload-2kn", ["controller.peak_valley_control.enabled=true"], None),
    ],
)
def test_worker_record_equals_the_prediction(tmp_path, name, overrides, load_aware_ff):
    """Ticked by the worker, the simulated bench gives the offline record sample for sample (its
    truth channels included), with the I/O delays too, at 2 and 4 kHz, on the active test article
    at its rate limit, and with a virtual load (whose force is recorded),
    also with the load-aware reference feedforward (``load_aware_ff``: set on the profile's load)
    and with peak-valley control."""
    bench = load_bench(BENCHES / "metu-2014.yaml", overrides)
    profile = load_profile(REPO / "profiles" / f"{name}.yaml")
    if load_aware_ff is not None:
        profile = profile.model_copy(update={"virtual_load": profile.virtual_load.model_copy(update={"load_aware_ff": load_aware_ff})})
    expected = predict(bench, profile)
    _assert_worker_record_equals(expected, bench, profile, tmp_path)


def _assert_worker_record_equals(expected, bench, profile, journal_dir, ring=None, rehearse=False):
    """The worker's record of ``profile`` on the simulated bench starts with ``expected``, sample
    for sample; with ``rehearse``, the worker rehearses every tick before it (as the paced loop does)."""
    worker = Worker(bench, SimulatedBench(bench), journal_dir, ring=ring)
    worker.connect()
    run_id = worker.command("start", {"run": {"profile": profile.model_dump(mode="json")}})["run_id"]
    for _ in range(len(expected) + 20_000):
        if worker.run is None:
            break
        if rehearse:
            worker.rehearse()
        worker.tick()
    assert worker.last_run["end_state"] == "done"
    record = read_journal(journal_dir / f"{run_id}.journal").record(bench.controller.period_s)
    assert len(record) > len(expected)  # the unload is recorded too
    np.testing.assert_array_equal(record.samples[: len(expected)], expected.samples)
    assert expected.channel("virtual_load_n").any() == (profile.virtual_load is not None)
    assert np.isfinite(expected.channel("force_true_n")).all()
    controller = bench.controller  # without a compensator the drive is the target
    compensated = controller.peak_valley_control.enabled or controller.amplitude_phase_control.enabled
    assert (expected.channel("drive_n") != expected.channel("force_ref_n")).any() == compensated


@pytest.mark.parametrize("overrides", [[], ["io.command_delay_ticks=1", "io.measurement_delay_ticks=2"]])
def test_worker_record_equals_the_prediction_with_an_fmu_load(tmp_path, spring_fmu, overrides):
    """An FMU load, evaluated in Python between the tick's compiled halves by the worker and by
    prediction's loop alike, keeps the one-loop equality."""
    bench = load_bench(BENCHES / "metu-2014.yaml", overrides)
    profile = Profile.model_validate(fmu_profile(spring_fmu, duration_s=2.0))
    external = open_external(profile.virtual_load, bench.controller.period_s)
    try:
        expected = predict(bench, profile, external)
    finally:
        external.close()
    assert np.abs(expected.channel("virtual_load_n")).max() > 500
    _assert_worker_record_equals(expected, bench, profile, tmp_path)


def test_rehearsals_change_nothing_the_worker_records_or_holds(tmp_path):
    """A rehearsal before every tick (noisy sensors, a trace ring) leaves the record equal to the
    prediction, and leaves every array the tick works on (its state, the plant's, the controller's,
    the interlocks', the compensators', the ring's counter) byte for byte as it was."""
    bench = load_bench(BENCHES / "metu-2014.yaml", ["controller.amplitude_phase_control.enabled=true"])
    assert bench.sensors.force_noise_std_n > 0
    profile = load_profile(THESIS / "loading-3kn-5hz.yaml")
    ring = TraceRing.create(None, 4096, len(SIGNALS))
    try:
        _assert_worker_record_equals(predict(bench, profile), bench, profile, tmp_path, ring=ring, rehearse=True)
        worker = Worker(bench, SimulatedBench(bench), tmp_path, ring=ring)
        worker.connect()
        worker.command("start", {"run": {"profile": profile.model_dump(mode="json"), "run_id": "held"}})
        for _ in range(500):
            worker.tick()
        held = [worker._k, worker.io.state, worker._reading, worker._cstate, worker._monitor.state, worker._compensator, worker._row]
        held += [*ring.arrays, *worker.run.journal.buffer]
        before = [a.copy() for a in held]
        worker.rehearse()
        for a, b in zip(held, before, strict=True):
            np.testing.assert_array_equal(a, b)
    finally:
        ring.close()
        ring.unlink()


def test_real_time_run_gives_the_metrics_of_simulate(tmp_path):
    """`loadsim run` (paced at 1 kHz) and `loadsim simulate` agree on the tracking chirp."""
    profile = str(THESIS / "force-tracking-chirp.yaml")
    simulated = _cli("simulate", profile, "--at-hz", "5,10", "--json")
    assert simulated.returncode == 0, simulated.stderr
    run = _cli("run", profile, "--at-hz", "5,10", "--json", "--journal-dir", str(tmp_path))
    assert run.returncode == 0, run.stderr
    expected, got = json.loads(simulated.stdout), json.loads(run.stdout)
    for key, value in expected.items():
        assert got[key] == value, key
    assert got["end_state"] == "done"
    timing = got["timing"]
    assert timing["ticks"] >= got["samples"]
    assert set(timing["period_jitter_us"]) == {"p50", "p99", "max"}
    assert set(timing["tick_cost_us"]) == {"p50", "p99"}


def test_sigkill_mid_run_leaves_a_contiguous_journal(tmp_path):
    """Every sample from tick 0 to at least 100 ms before a SIGKILL is read back, contiguous."""
    process = subprocess.Popen(
        [sys.executable, "-m", "loadsim.cli.main", "run", str(THESIS / "loading-3kn-5hz.yaml"), "--journal-dir", str(tmp_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 120
        journal = None
        while time.monotonic() < deadline and journal is None:
            found = list(tmp_path.glob("*.journal"))
            journal = found[0] if found else None
            time.sleep(0.05)
        assert journal is not None, "the run never started"
        time.sleep(1.5)
        contents = read_journal(journal)
        rows_before = len(contents.record(0.001))
        time.sleep(0.5)
        process.send_signal(signal.SIGKILL)
        process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    contents = read_journal(journal)
    record = contents.record(0.001)
    assert contents.trailer is None  # killed: never closed
    assert contents.contiguous and record.first_tick == 0
    # The kill came about 0.5 s after `rows_before` rows were on disk: at least those, plus
    # everything up to 100 ms before the kill.
    assert len(record) >= rows_before + 400 - 100
    assert np.isfinite(record.samples).all()
