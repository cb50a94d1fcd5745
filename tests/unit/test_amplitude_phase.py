"""Amplitude-phase control on the shipped thesis bench with its sensor noise: a 1.5 kN sine at 5,
10 and 15 Hz converges to a first-harmonic error of at most 1 % within 20 cycles; switching it
on or off mid-run is bumpless; its bounds hold; a gain that cannot converge is held (an event);
an abort resets it and the unload is not compensated."""

import json
import math

import numpy as np
import pytest

from loadsim.analysis.harmonics import first_harmonic, harmonic_error_pct
from loadsim.analysis.predict import predict
from loadsim.bench.simulated import SimulatedBench
from loadsim.cli.main import main
from loadsim.controller import amplitude_phase as apc
from loadsim.controller import compensator
from loadsim.physics.bench import load_bench
from loadsim.physics.saturation import check_profile
from loadsim.profiles import Profile, sample_profile
from loadsim.runtime.journal import read_journal
from loadsim.runtime.worker import Worker
from tests.compensators import worker_run
from tests.conftest import BENCHES

ON = ["controller.amplitude_phase_control.enabled=true"]
AMPLITUDE_N = 1500.0


def _sine(freq_hz: float, cycles: int = 30, **extra) -> Profile:
    segment = {"type": "sine", "duration_s": cycles / freq_hz, "amplitude": AMPLITUDE_N, "freq_hz": freq_hz}
    return Profile.model_validate({"name": f"sine {freq_hz:g} Hz", "mode": "force", "reference": [segment], **extra})


def _error_pct(record, freq_hz: float, first_cycle: int, cycles: int = 3) -> float:
    """First-harmonic error over ``cycles`` whole cycles from ``first_cycle`` (of the sine that starts at 0 s)."""
    period_s = record.period_s
    lo, hi = (int(round(c / freq_hz / period_s)) for c in (first_cycle, first_cycle + cycles))
    return harmonic_error_pct(record.channel("force_ref_n")[lo:hi], record.channel("force_n")[lo:hi], period_s, freq_hz)


@pytest.mark.parametrize(("freq_hz", "uncompensated_pct"), [(5.0, 7.2), (10.0, 17.2), (15.0, 30.0)])
def test_a_sine_converges_to_1_percent_within_20_cycles(freq_hz, uncompensated_pct):
    bench = load_bench(BENCHES / "metu-2014.yaml")
    assert bench.sensors.force_noise_std_n > 0
    profile = _sine(freq_hz)
    assert check_profile(bench, profile).feasible
    plain = predict(bench, profile)
    assert _error_pct(plain, freq_hz, 17) == pytest.approx(uncompensated_pct, abs=1.0)
    record = predict(load_bench(BENCHES / "metu-2014.yaml", ON), profile)
    for first_cycle in (17, 20, 24):
        assert _error_pct(record, freq_hz, first_cycle) <= 1.0
    correction = record.channel("drive_n") - record.channel("force_ref_n")
    assert np.max(np.abs(correction)) > 0.05 * AMPLITUDE_N  # the drive is not the target


def test_the_bounds_hold_and_a_gain_that_cannot_converge_is_held(tmp_path):
    """max_gain 1.02 and max_phase 2 deg cannot reach the 10 Hz sine (about +2 % and 9 deg are
    needed): the drive's first harmonic stays within them, and after max_cycles the worker
    records the compensator's warning once."""
    freq_hz = 10.0
    overrides = {"amplitude_phase_control": {"enabled": True, "max_gain": 1.02, "max_phase_deg": 2.0, "max_cycles": 8}}
    record, worker = worker_run(tmp_path, _sine(freq_hz, cycles=20), overrides)
    lo = int(round(4 / freq_hz / record.period_s))
    ratio = _harmonic(record.channel("drive_n")[lo:], freq_hz, record.period_s) / _harmonic(
        record.channel("force_ref_n")[lo:], freq_hz, record.period_s
    )
    assert 1 / 1.02 - 1e-3 <= abs(ratio) <= 1.02 + 1e-3
    assert abs(math.degrees(np.angle(ratio))) <= 2.0 + 0.1
    assert abs(math.degrees(np.angle(ratio))) > 1.5  # the phase bound is what it pressed against
    assert _error_pct(record, freq_hz, 16) > 5.0
    held = [e for e in worker.last_run["events"] if e["kind"] == "compensator"]
    assert len(held) == 1 and "did not converge within 8 cycles" in held[0]["message"]
    assert held[0]["run_tick"] == pytest.approx(8 / freq_hz / record.period_s, abs=2)


def test_a_held_gain_is_reported_by_the_prediction_and_the_cli(tmp_path, capsys):
    """The same bounds in the prediction: its record's meta says the gain was held, at the cycle
    past max_cycles, with the gain pressed against the phase bound; `loadsim compensate --method
    apc --json` reports it in "final", and a gain that converges is reported as not held."""
    held_settings = ["max_gain=1.02", "max_phase_deg=2", "max_cycles=8"]
    overrides = [*ON, *(f"controller.amplitude_phase_control.{s}" for s in held_settings)]
    report = predict(load_bench(BENCHES / "metu-2014.yaml", overrides), _sine(10.0, cycles=20)).meta["compensator"]
    assert report["method"] == "apc" and report["held"] is True
    assert 8.0 < report["held_at_cycle"] <= 8.0 + 10.0 * 0.001 + 1e-9  # the first tick past 8 cycles
    assert 1 / 1.02 - 1e-9 <= report["gain"] <= 1.02 + 1e-9 and report["phase_deg"] == pytest.approx(2.0, abs=1e-6)  # the drive leads
    path = tmp_path / "sine.json"
    path.write_text(_sine(10.0, cycles=20).model_dump_json())
    sets = [a for s in held_settings for a in ("--set", f"controller.amplitude_phase_control.{s}")]
    assert main(["compensate", str(path), "--method", "apc", "--json", *sets]) == 0
    final = json.loads(capsys.readouterr().out)["final"]
    assert final["held"] is True and final["held_at_cycle"] == report["held_at_cycle"] and final["gain"] == report["gain"]
    assert main(["compensate", str(path), "--method", "apc", *sets]) == 0
    assert "held at cycle 8.0 (not converged within its cycles): gain" in capsys.readouterr().out
    converged = predict(load_bench(BENCHES / "metu-2014.yaml", ON), _sine(10.0, cycles=20)).meta["compensator"]
    assert converged["held"] is False and converged["held_at_cycle"] is None
    assert 0.93 < converged["gain"] < 0.99 and 6.0 < converged["phase_deg"] < 12.0  # the loop's +0.4 dB and -9 deg undone


def _harmonic(values, freq_hz, period_s):
    n = int(round(math.floor(values.size * freq_hz * period_s) / (freq_hz * period_s)))
    return first_harmonic(values[:n], period_s, freq_hz)


@pytest.mark.parametrize("switch", ["off", "on"])
def test_switching_mid_run_is_bumpless(tmp_path, switch):
    """Switched at 1.5 s of a 10 Hz sine, the drive leaves the unswitched run (the prediction,
    which the worker equals sample for sample before the switch) no faster than the blend:
    after n ticks by at most 1 - (1 - blend)^n of the contribution's amplitude (about 2 % in
    the first tick), where a switch in one tick would jump by up to all of it."""
    freq_hz, switch_tick = 10.0, 1500
    profile = _sine(freq_hz, cycles=35)
    bench_on = load_bench(BENCHES / "metu-2014.yaml", ON)
    on_first = switch == "off"
    twin = predict(bench_on if on_first else load_bench(BENCHES / "metu-2014.yaml"), profile)
    settings = {"amplitude_phase_control": {"enabled": on_first}}
    record, _ = worker_run(tmp_path, profile, settings, switch_tick, {"amplitude_phase_control": {"enabled": not on_first}})
    np.testing.assert_array_equal(record.samples[:switch_tick], twin.samples[:switch_tick])
    reference = twin.channel("force_ref_n")
    contribution = predict(bench_on, profile).channel("drive_n") - reference
    amplitude_n = np.max(np.abs(contribution[switch_tick - 300 : switch_tick + 300]))
    assert amplitude_n > 0.1 * AMPLITUDE_N
    blend = 1.0 - math.exp(-bench_on.controller.period_s / bench_on.controller.blend_time_s)
    assert blend < 0.02
    ticks = np.arange(1, 400)
    deviation = np.abs(
        record.channel("drive_n")[switch_tick : switch_tick + ticks.size] - twin.channel("drive_n")[switch_tick : switch_tick + ticks.size]
    )
    allowed = (1.0 - (1.0 - blend) ** ticks) * amplitude_n * 1.02
    assert np.all(deviation <= allowed)
    assert deviation[0] <= 0.02 * amplitude_n
    assert deviation[100:].max() > 0.5 * amplitude_n  # it did switch
    if switch == "off":
        late = slice(switch_tick + 1000, len(twin))
        np.testing.assert_allclose(record.channel("drive_n")[late], reference[late], atol=1e-3 * amplitude_n)
    else:
        assert _error_pct(record, freq_hz, 30) <= 1.0


def test_an_abort_resets_it_and_the_unload_is_not_compensated(tmp_path):
    record, worker = worker_run(tmp_path, _sine(10.0), {"amplitude_phase_control": {"enabled": True}}, abort_at=1500)
    assert worker.last_run["end_state"] == "aborted"
    np.testing.assert_array_equal(worker._compensator[: apc.STATE_SIZE], compensator.new(worker.bench)[: apc.STATE_SIZE])
    drive, reference = record.channel("drive_n"), record.channel("force_ref_n")
    assert np.max(np.abs(drive[1000:1500] - reference[1000:1500])) > 100.0
    np.testing.assert_array_equal(drive[1501:], reference[1501:])  # the ramp is the loop's reference
    assert abs(reference[1501] - drive[1499]) < 0.05 * AMPLITUDE_N  # it ramps from the drive last followed


def test_a_sweep_is_followed_and_other_segments_pass_through():
    """The commanded frequency follows a chirp's instantaneous one and is 0 in a hold and for a
    profile with a virtual load; there the drive is the target."""
    profile = Profile.model_validate(
        {
            "name": "hold, sweep",
            "mode": "force",
            "reference": [
                {"type": "hold", "duration_s": 0.5, "value": 0.0},
                {"type": "chirp", "duration_s": 4.0, "amplitude": AMPLITUDE_N, "start_hz": 4.0, "end_hz": 12.0},
            ],
        }
    )
    samples = sample_profile(profile, 0.001)
    freq_hz = apc.commanded_hz(profile, samples)
    assert np.all(freq_hz[:500] == 0.0)
    np.testing.assert_allclose(freq_hz[500:4499], 4.0 + 2.0 * (samples.time_s[500:4499] - 0.5), atol=1e-9)
    record = predict(load_bench(BENCHES / "metu-2014.yaml", ON), profile)
    np.testing.assert_array_equal(record.channel("drive_n")[:500], record.channel("force_ref_n")[:500])
    error = record.channel("force_ref_n") - record.channel("force_n")
    plain = predict(load_bench(BENCHES / "metu-2014.yaml"), profile)
    plain_error = plain.channel("force_ref_n") - plain.channel("force_n")
    late = slice(3000, 4400)  # 9 to 12 Hz
    assert np.sqrt(np.mean(error[late] ** 2)) < 0.3 * np.sqrt(np.mean(plain_error[late] ** 2))


def test_the_cli_prints_the_error_per_cycle(tmp_path, capsys):
    """`loadsim compensate PROFILE --method apc --json`: the issue's JSON, an iteration per cycle
    (66.7 samples at 15 Hz and 1 kHz: to the nearest sample); a profile without one sine
    frequency is a one-line error."""
    path = tmp_path / "sine.json"
    path.write_text(_sine(15.0, cycles=30).model_dump_json())
    assert main(["compensate", str(path), "--method", "apc", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["method"] == "apc" and out["cycles_per_iteration"] == 1 and out["saturated"] is False
    rows = out["iterations"]
    assert [r["index"] for r in rows] == list(range(30)) and rows[-1]["cycles"] == 30
    assert rows[0]["harmonic_error_pct"] > 10.0 and out["final"]["harmonic_error_pct"] <= 1.0
    assert out["final"]["noise_floor_n"] == 33.0 and rows[-1]["rms_error_n"] < rows[0]["rms_error_n"]
    path.write_text(
        Profile.model_validate({"name": "hold", "reference": [{"type": "hold", "duration_s": 1.0, "value": 0.0}]}).model_dump_json()
    )
    assert main(["compensate", str(path), "--method", "apc"]) == 2
    assert "not a force profile of sines of one frequency" in capsys.readouterr().err


def test_the_cli_judges_on_the_noise_free_force(tmp_path, capsys):
    """The CLI's rms and first-harmonic errors are those of force_true_n in the same prediction,
    not of the noisy force_n: converged, the rms error is a few N where the noisy one sits on
    the 33 N noise floor (reported beside it), and the noisy first-harmonic error differs."""
    freq_hz = 10.0
    profile = _sine(freq_hz, cycles=30)
    path = tmp_path / "sine.json"
    path.write_text(profile.model_dump_json())
    assert main(["compensate", str(path), "--method", "apc", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["judged_on"] == "force_true_n" and out["final"]["noise_floor_n"] == 33.0
    record = predict(load_bench(BENCHES / "metu-2014.yaml", ON), profile)
    target = record.channel("force_ref_n")
    per_block = int(round(out["cycles_per_iteration"] / freq_hz / record.period_s))
    for row in out["iterations"]:
        window = slice(row["index"] * per_block, (row["index"] + 1) * per_block)
        figures = {}
        for name in ("force_true_n", "force_n"):
            error = target[window] - record.channel(name)[window]
            figures[name] = (
                float(np.sqrt(np.mean(error**2))),
                harmonic_error_pct(target[window], record.channel(name)[window], 0.001, freq_hz),
            )
        assert (row["rms_error_n"], row["harmonic_error_pct"]) == pytest.approx(figures["force_true_n"], rel=1e-9)
        assert abs(row["harmonic_error_pct"] - figures["force_n"][1]) > 1e-4
    late = out["iterations"][-1]
    noisy_rms_n = figures["force_n"][0]
    assert late["rms_error_n"] < 15.0 and 30.0 < noisy_rms_n < 40.0
    assert main(["compensate", str(path), "--method", "apc"]) == 0
    text = capsys.readouterr().out
    assert "judged on force_true_n" in text and f"-> {late['rms_error_n']:.2f} N (noise floor 33 N rms)" in text


def test_switching_a_feedforward_path_restarts_what_it_learnt(tmp_path):
    """A feedforward switch mid-run puts the gain back to the seed of the new paths and restarts
    its convergence count; it converges again on the new loop (reference feedforward off: a
    larger correction)."""
    freq_hz = 10.0
    seen = {}

    def change_and_look(worker):
        worker.command("set_controller", {"controller": {"reference_ff": {"enabled": False}, "amplitude_phase_control": {"enabled": True}}})
        seen["correction"] = worker._compensator[apc.CORRECTION : apc.CORRECTION + 2].copy()
        seen["cycles"] = worker._compensator[apc.CYCLES]

    bench = load_bench(BENCHES / "metu-2014.yaml")
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    profile = _sine(freq_hz, cycles=40)
    run_id = worker.command(
        "start", {"run": {"profile": profile.model_dump(mode="json"), "controller": {"amplitude_phase_control": {"enabled": True}}}}
    )["run_id"]
    while worker.run is not None:
        if worker.run_rows == 1500:
            assert worker._compensator[apc.CYCLES] > 10 and worker._compensator[apc.CORRECTION] != 1.0
            change_and_look(worker)
        worker.tick()
    np.testing.assert_array_equal(seen["correction"], [1.0, 0.0])
    assert seen["cycles"] == 0.0
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    assert _error_pct(record, freq_hz, 36) <= 1.0


def test_the_tracking_interlock_compares_the_force_with_the_drive(tmp_path):
    """A 15 Hz sine faded in over 1 s: APC converges while the amplitude is small, so the force
    follows the target within a few tens of N while the drive leads it by more and more (about
    430 N at full amplitude); a run's tracking limit of 250 N for 5 ms trips on the drive's
    error during the fade-in, and the trip resets the compensator."""
    freq_hz = 15.0
    profile = _sine(freq_hz, cycles=45, fade_in_s=1.0)
    bench = load_bench(BENCHES / "metu-2014.yaml")
    worker = Worker(bench, SimulatedBench(bench), tmp_path)
    worker.connect()
    run = {
        "profile": profile.model_dump(mode="json"),
        "controller": {"amplitude_phase_control": {"enabled": True}},
        "limits": {"tracking_error_n": 250.0, "tracking_time_s": 0.005},
    }
    run_id = worker.command("start", {"run": run})["run_id"]
    while worker.run is not None:
        worker.tick()
    assert worker.last_run["end_state"] == "tripped" and worker.last_run["cause"]["cause"] == "tracking_error"
    np.testing.assert_array_equal(worker._compensator[: apc.STATE_SIZE], compensator.new(bench)[: apc.STATE_SIZE])
    record = read_journal(tmp_path / f"{run_id}.journal").record(bench.controller.period_s)
    tick = worker.last_run["cause"]["tick"] - worker.last_run["first_tick"]
    assert tick > 300  # the compensator at work
    window = slice(tick - bench.ticks_in(0.005) + 1, tick + 1)  # the ticks the interlock counted
    force = record.channel("force_n")[window]
    assert np.all(np.abs(record.channel("drive_n")[window] - force) > 250.0)
    assert np.max(np.abs(record.channel("force_ref_n")[window] - force)) < 150.0


def test_the_cli_refuses_a_compensator_it_cannot_apply(capsys):
    """`loadsim simulate` with a compensator switched on for an open-loop or a virtual-load
    profile says so in one line (exit 2), naming the setting."""
    cases = [
        (BENCHES.parent / "thesis" / "open-loop-validation.yaml", "amplitude_phase_control", "an open-loop profile"),
        (BENCHES.parent / "hil" / "spring-300n-per-mm-2hz.yaml", "peak_valley_control", "a virtual load's reference"),
    ]
    for path, key, reason in cases:
        assert main(["simulate", str(path), "--set", f"controller.{key}.enabled=true"]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"controller.{key}.enabled:" in err and reason in err, err
