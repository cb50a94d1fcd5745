"""Peak-valley control on the shipped thesis bench with its sensor noise: the 1 Hz cyclic
profile of 5 kN about a 2 kN preload reaches peaks and valleys within 1 % of the amplitude on
the noise-free force, where uncompensated the asymmetric cylinder leaves them apart (a peak
error above 1 %, a valley error of the other sign: an amplitude and a mean to correct); its
bounds hold and corrections that cannot converge are held (an event); switching it off mid-run
is bumpless; a feedforward switch restarts it; an abort resets it and the unload is not compensated; APC and PVC are exclusive."""

import json
import math

import numpy as np
import pytest

from loadsim.analysis.predict import predict
from loadsim.bench.simulated import SimulatedBench
from loadsim.cli.main import main
from loadsim.controller import compensator
from loadsim.controller import peak_valley as pvc
from loadsim.errors import ConfigError
from loadsim.physics.bench import load_bench
from loadsim.physics.saturation import check_profile
from loadsim.profiles import Profile, load_profile
from loadsim.runtime.journal import read_journal
from loadsim.runtime.runspec import controller_settings
from loadsim.runtime.worker import Worker
from tests.compensators import worker_run
from tests.conftest import BENCHES, REPO

CYCLIC = REPO / "profiles" / "cyclic" / "cyclic-5kn-1hz-preload-2kn.yaml"
ON = ["controller.peak_valley_control.enabled=true"]
AMPLITUDE_N, PRELOAD_N = 5000.0, 2000.0
SINE_START = 1500  # ticks: the ramp to the preload and the hold before the cycles
CYCLE = 1000  # ticks of one 1 Hz cycle at 1 kHz


def _cycle_errors_pct(record, cycle: int) -> tuple[float, float]:
    """(peak, valley) errors of the noise-free force in cycle ``cycle`` of the sine, target - force, % of the amplitude."""
    lo = SINE_START + cycle * CYCLE
    target, force = record.channel("force_ref_n")[lo : lo + CYCLE], record.channel("force_true_n")[lo : lo + CYCLE]
    return 100.0 * (target.max() - force.max()) / AMPLITUDE_N, 100.0 * (target.min() - force.min()) / AMPLITUDE_N


def test_peaks_and_valleys_reach_1_percent_where_uncompensated_they_do_not():
    bench = load_bench(BENCHES / "metu-2014.yaml")
    assert bench.sensors.force_noise_std_n > 0 and bench.cylinder.rod_diameter_mm > 0  # noisy, asymmetric
    profile = load_profile(CYCLIC)
    target = predict(bench, profile).channel("force_ref_n")[SINE_START : SINE_START + CYCLE]
    assert target.max() == pytest.approx(PRELOAD_N + AMPLITUDE_N) and target.min() == pytest.approx(PRELOAD_N - AMPLITUDE_N)
    assert check_profile(bench, profile).feasible
    plain = np.array([_cycle_errors_pct(predict(bench, profile), c) for c in range(10, 20)])
    peak_pct, valley_pct = plain.mean(axis=0)
    assert peak_pct > 1.0  # the force falls short of the peak by more than the tolerance
    assert valley_pct < -0.5  # and of the valley too: the amplitude is short
    assert abs(peak_pct + valley_pct) > 0.3  # but not alike: the mean is off as well (the asymmetric cylinder)
    record = predict(load_bench(BENCHES / "metu-2014.yaml", ON), profile)
    for cycle in range(6, 20):
        peak, valley = _cycle_errors_pct(record, cycle)
        assert abs(peak) <= 1.0 and abs(valley) <= 1.0, (cycle, peak, valley)
    late = np.array([_cycle_errors_pct(record, c) for c in range(10, 20)])
    assert np.abs(late).mean() < 0.3 * np.abs(plain).mean()
    correction = record.channel("drive_n") - record.channel("force_ref_n")
    assert np.max(np.abs(correction)) > 0.01 * AMPLITUDE_N  # the drive is not the target
    np.testing.assert_array_equal(correction[:SINE_START], 0.0)  # the ramp and the hold are no cycles


def test_the_bounds_hold_and_corrections_that_cannot_converge_are_held(tmp_path):
    """|d_amp| <= 0.001 and |d_mean| <= 5 N cannot make up the peak's 1.3 %: the drive stays
    within target + 5 N + 0.001 (target - mean), and after max_cycles the worker records the
    compensator's warning once."""
    settings = {"peak_valley_control": {"enabled": True, "max_amplitude_gain": 0.001, "max_mean_shift_n": 5.0, "max_cycles": 5}}
    record, worker = worker_run(tmp_path, load_profile(CYCLIC), settings)
    correction = record.channel("drive_n") - record.channel("force_ref_n")
    swing = np.abs(record.channel("force_ref_n") - PRELOAD_N)
    assert np.all(np.abs(correction) <= 5.0 + 0.001 * swing + 0.01)  # the record is float32
    assert np.max(np.abs(correction)) > 4.0  # the bounds are what it pressed against
    assert _cycle_errors_pct(record, 15)[0] > 0.9
    held = [e for e in worker.last_run["events"] if e["kind"] == "compensator"]
    assert len(held) == 1 and held[0]["compensator"] == "peak_valley"
    assert "peak-valley control did not converge within 5 cycles" in held[0]["message"]
    assert held[0]["run_tick"] == pytest.approx(SINE_START + 6 * CYCLE, abs=2)  # the end of the 6th cycle
    final = worker.last_run["compensator"]["final"]  # pvc.report, read by the one rule APC's is
    assert final["held"] is True and final["status"] == "held" and final["cycles"] >= 6
    assert (final["amplitude_correction"], final["mean_correction_n"]) == (0.001, 5.0)  # held at its bounds


def test_switching_it_off_mid_run_is_bumpless(tmp_path):
    """Switched off at cycle 10, the drive leaves the run left on (the prediction, which the
    worker equals sample for sample before the switch) no faster than the blend, then is the target."""
    switch_tick = SINE_START + 10 * CYCLE + 250  # near a peak: the largest contribution
    profile = load_profile(CYCLIC)
    bench_on = load_bench(BENCHES / "metu-2014.yaml", ON)
    twin = predict(bench_on, profile)
    record, _ = worker_run(
        tmp_path, profile, {"peak_valley_control": {"enabled": True}}, switch_tick, {"peak_valley_control": {"enabled": False}}
    )
    np.testing.assert_array_equal(record.samples[:switch_tick], twin.samples[:switch_tick])
    reference = twin.channel("force_ref_n")
    contribution_n = np.max(np.abs((twin.channel("drive_n") - reference)[switch_tick - 300 : switch_tick + 300]))
    assert contribution_n > 30.0
    blend = 1.0 - math.exp(-bench_on.controller.period_s / bench_on.controller.blend_time_s)
    ticks = np.arange(1, 400)
    window = slice(switch_tick, switch_tick + ticks.size)
    deviation = np.abs(record.channel("drive_n")[window] - twin.channel("drive_n")[window])
    assert np.all(deviation <= (1.0 - (1.0 - blend) ** ticks) * contribution_n * 1.05)
    assert deviation[0] <= 0.02 * contribution_n
    late = slice(switch_tick + 1000, len(twin))
    np.testing.assert_allclose(record.channel("drive_n")[late], reference[late], atol=1e-6)


def test_an_abort_resets_it_and_the_unload_is_not_compensated(tmp_path):
    abort_at = SINE_START + 8 * CYCLE + 250
    record, worker = worker_run(tmp_path, load_profile(CYCLIC), {"peak_valley_control": {"enabled": True}}, abort_at=abort_at)
    assert worker.last_run["end_state"] == "aborted"
    fresh = compensator.new(worker.bench)
    np.testing.assert_array_equal(worker._compensator[pvc.BASE : pvc.STATE_END], fresh[pvc.BASE : pvc.STATE_END])
    drive, reference = record.channel("drive_n"), record.channel("force_ref_n")
    assert np.max(np.abs(drive[abort_at - 500 : abort_at] - reference[abort_at - 500 : abort_at])) > 30.0
    np.testing.assert_array_equal(drive[abort_at + 1 :], reference[abort_at + 1 :])  # the ramp is the loop's reference


def test_apc_and_pvc_are_exclusive():
    both = {"amplitude_phase_control": {"enabled": True}, "peak_valley_control": {"enabled": True}}
    bench = load_bench(BENCHES / "metu-2014.yaml")
    with pytest.raises(ConfigError, match=r"^controller\.peak_valley_control: peak-valley and amplitude-phase control are exclusive"):
        controller_settings(bench, both)
    with pytest.raises(ConfigError, match="max_amplitude_gain"):
        controller_settings(bench, {"peak_valley_control": {"max_amplitude_gain": 2.0}})


def test_the_cli_prints_peak_and_valley_errors_per_cycle(capsys):
    """`loadsim compensate PROFILE --method pvc --json`: the issue's JSON with the peak and
    valley errors (noise-free force, % of the amplitude) per cycle of the sine only."""
    assert main(["compensate", str(CYCLIC), "--method", "pvc", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "pvc" and out["cycles_per_iteration"] == 1 and out["saturated"] is False
    rows = out["iterations"]
    assert [r["index"] for r in rows] == list(range(20))
    assert rows[1]["peak_error_pct"] > 1.0
    assert abs(out["final"]["peak_error_pct"]) <= 1.0 and abs(out["final"]["valley_error_pct"]) <= 1.0
    assert out["final"]["noise_floor_n"] == 33.0 and "rms_error_n" in rows[0] and "harmonic_error_pct" in rows[0]


def test_a_feedforward_switch_restarts_what_it_learnt(tmp_path):
    """A feedforward switch mid-run sets the corrections back to 0 (the effective ones follow
    through the blend: no bump) and restarts the convergence count; it converges again."""
    bench = load_bench(BENCHES / "metu-2014.yaml")
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    settings = {"peak_valley_control": {"enabled": True, "rate_per_cycle": 0.1}}  # without it the amplitude falls 13 % short
    run = {"profile": load_profile(CYCLIC).model_dump(mode="json"), "controller": settings}
    run_id = worker.command("start", {"run": run})["run_id"]
    learnt = None
    while worker.run is not None:
        if worker.run_rows == SINE_START + 8 * CYCLE:
            learnt = worker._compensator[[pvc.AMP, pvc.SHIFT, pvc.CYCLES]].copy()
            worker.command("set_controller", {"controller": {"disturbance_ff": {"enabled": False}, **settings}})
            assert worker._compensator[pvc.AMP] == worker._compensator[pvc.SHIFT] == worker._compensator[pvc.CYCLES] == 0.0
            assert worker._compensator[pvc.AMP_E] != 0.0  # the effective correction fades: no bump
        worker.tick()
    assert learnt is not None and learnt[2] == 8.0 and (learnt[0] != 0.0 or learnt[1] != 0.0)
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    assert _cycle_errors_pct(record, 9)[0] > 5.0  # the loop without the disturbance feedforward
    for cycle in range(15, 20):
        peak, valley = _cycle_errors_pct(record, cycle)
        assert abs(peak) <= 1.0 and abs(valley) <= 1.0, (cycle, peak, valley)


def test_a_hold_between_cycles_fades_it_and_the_next_cycles_start_afresh():
    """Two cyclic segments with a hold between: the contribution changes smoothly (no step of
    more than the blend's share per tick), fades in the hold, and the next cycles start from a
    fresh window and filters and stay within 1 %."""
    sine = {"type": "sine", "amplitude": AMPLITUDE_N, "freq_hz": 1.0, "offset": PRELOAD_N}
    profile = Profile.model_validate(
        {
            "name": "cycles, hold, cycles",
            "mode": "force",
            "reference": [
                {"type": "ramp", "duration_s": 1.0, "to": PRELOAD_N},
                dict(sine, duration_s=10.0),
                {"type": "hold", "duration_s": 0.5},
                dict(sine, duration_s=6.0),
            ],
        }
    )
    record = predict(load_bench(BENCHES / "metu-2014.yaml", ON), profile)
    correction = record.channel("drive_n") - record.channel("force_ref_n")
    assert np.max(np.abs(np.diff(correction))) < 2.0  # N per tick, against a correction of about 70 N
    assert np.max(np.abs(correction[11_400:11_500])) < 0.01 * np.max(np.abs(correction[10_000:11_000]))  # faded in the hold
    target, force = record.channel("force_ref_n"), record.channel("force_true_n")
    for cycle in range(2, 6):
        lo = 11_500 + cycle * CYCLE
        assert abs(target[lo : lo + CYCLE].max() - force[lo : lo + CYCLE].max()) <= 0.01 * AMPLITUDE_N
        assert abs(target[lo : lo + CYCLE].min() - force[lo : lo + CYCLE].min()) <= 0.01 * AMPLITUDE_N
