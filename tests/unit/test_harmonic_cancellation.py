"""Amplitude-phase control's cancellation of the 2nd and 3rd harmonics on the shipped thesis bench
with its sensor noise, judged on the noise-free force (force_true_n): where the loop's harmonics
stand clearly above the noise (a 3 kN 5 Hz sine about a 3 kN preload, the 1 Hz 5 kN cycle about
2 kN), they fall at least fivefold within 10 cycles; the correction stays within its bound;
switching it mid-run is bumpless; an abort and a feedforward switch clear what it learnt."""

import math

import numpy as np
import pytest

from loadsim.analysis.harmonics import first_harmonic
from loadsim.analysis.predict import predict
from loadsim.bench.simulated import SimulatedBench
from loadsim.controller import amplitude_phase as apc
from loadsim.controller import compensator
from loadsim.errors import ConfigError
from loadsim.physics.bench import load_bench
from loadsim.physics.saturation import check_profile
from loadsim.profiles import Profile, load_profile
from loadsim.runtime.journal import read_journal
from loadsim.runtime.worker import Worker
from tests.compensators import worker_run
from tests.conftest import BENCHES

PROFILES = BENCHES.parent

APC = ["controller.amplitude_phase_control.enabled=true"]
CANCEL = [*APC, "controller.amplitude_phase_control.cancel_harmonics=[2, 3]"]
PRELOADED_5HZ = Profile.model_validate(
    {
        "name": "3 kN 5 Hz about 3 kN",
        "mode": "force",
        "reference": [
            {"type": "ramp", "duration_s": 0.5, "start": 0.0, "to": 3000.0},
            {"type": "sine", "duration_s": 8.0, "amplitude": 3000.0, "freq_hz": 5.0, "offset": 3000.0},
        ],
    }
)


def _harmonics_n(record, freq_hz: float, start_s: float, first_cycle: int, cycles: int = 10) -> tuple[float, ...]:
    """|1st|, |2nd| and |3rd| harmonic of target - force_true_n over ``cycles`` whole cycles from
    ``first_cycle`` of the sine that starts at ``start_s``."""
    period_s = record.period_s
    lo, hi = (int(round((start_s + c / freq_hz) / period_s)) for c in (first_cycle, first_cycle + cycles))
    error = record.channel("force_ref_n")[lo:hi] - record.channel("force_true_n")[lo:hi]
    return tuple(abs(first_harmonic(error, period_s, k * freq_hz)) for k in (1, 2, 3))


@pytest.mark.parametrize(
    ("name", "freq_hz", "start_s", "floor_n"),
    [("preloaded 5 Hz", 5.0, 0.5, (12.0, 15.0)), ("cyclic 1 Hz", 1.0, 1.5, (7.0, 18.0))],
)
def test_the_2nd_and_3rd_harmonics_fall_fivefold_within_10_cycles(name, freq_hz, start_s, floor_n):
    """With APC alone the noise-free force carries 2nd and 3rd harmonic errors well above the
    noise (about 17 and 22 N at 5 Hz, 10 and 24 N at 1 Hz, over 10 cycles); with them cancelled
    both are at most a fifth of that over cycles 10-20, and the first harmonic still converges."""
    profile = PRELOADED_5HZ if freq_hz == 5.0 else load_profile(PROFILES / "cyclic" / "cyclic-5kn-1hz-preload-2kn.yaml")
    bench = load_bench(BENCHES / "metu-2014.yaml", CANCEL)
    assert bench.sensors.force_noise_std_n > 0
    assert check_profile(bench, profile).feasible
    alone = _harmonics_n(predict(load_bench(BENCHES / "metu-2014.yaml", APC), profile), freq_hz, start_s, 10)
    assert alone[1] > floor_n[0] and alone[2] > floor_n[1]
    record = predict(bench, profile)
    cancelled = _harmonics_n(record, freq_hz, start_s, 10)
    assert cancelled[1] <= alone[1] / 5.0 and cancelled[2] <= alone[2] / 5.0
    amplitude_n = 3000.0 if freq_hz == 5.0 else 5000.0
    assert cancelled[0] <= 0.01 * amplitude_n
    later = _harmonics_n(record, freq_hz, start_s, 5)  # after 5 cycles already well down
    assert later[1] <= alone[1] / 2.0 and later[2] <= alone[2] / 2.0


def test_the_correction_stays_within_its_bound():
    """max_harmonic_pct 0.1: each harmonic of the drive's correction stays within 0.1 % of the
    target's first harmonic (3 N of 3 kN; and what APC alone puts there), where unbounded it
    reaches several times that."""
    freq_hz, period_s = 5.0, 0.001
    lo, hi = (int(round((0.5 + c / freq_hz) / period_s)) for c in (10, 40))

    def drive_harmonics(overrides):
        record = predict(load_bench(BENCHES / "metu-2014.yaml", overrides), PRELOADED_5HZ)
        correction = record.channel("drive_n")[lo:hi] - record.channel("force_ref_n")[lo:hi]
        return [abs(first_harmonic(correction, period_s, k * freq_hz)) for k in (2, 3)]

    assert min(drive_harmonics(CANCEL)) > 10.0
    leak_n = max(drive_harmonics(APC))  # the first harmonic's correction has a little of them (its estimate's ripple)
    assert leak_n < 0.3
    bounded = drive_harmonics([*CANCEL, "controller.amplitude_phase_control.max_harmonic_pct=0.1"])
    assert max(bounded) <= 3.0 + leak_n
    assert min(bounded) > 2.5  # it pressed against the bound


def test_only_the_harmonics_asked_for_are_cancelled():
    """cancel_harmonics [3] leaves the 2nd harmonic as APC alone leaves it."""
    alone = _harmonics_n(predict(load_bench(BENCHES / "metu-2014.yaml", APC), PRELOADED_5HZ), 5.0, 0.5, 10)
    bench = load_bench(BENCHES / "metu-2014.yaml", [*APC, "controller.amplitude_phase_control.cancel_harmonics=[3]"])
    third = _harmonics_n(predict(bench, PRELOADED_5HZ), 5.0, 0.5, 10)
    assert third[1] == pytest.approx(alone[1], rel=0.3) and third[2] <= alone[2] / 5.0


@pytest.mark.parametrize(
    ("value", "reason"),
    [("[4]", "input should be 2 or 3"), ("[2, 2]", "each harmonic at most once"), ("[2, 3, 2]", "at most 2 items")],
)
def test_bad_harmonics_are_refused(value, reason):
    with pytest.raises(ConfigError, match="cancel_harmonics") as caught:
        load_bench(BENCHES / "metu-2014.yaml", [f"controller.amplitude_phase_control.cancel_harmonics={value}"])
    assert reason in str(caught.value).lower()


@pytest.mark.parametrize("switch", ["off", "on"])
def test_switching_the_cancellation_mid_run_is_bumpless(tmp_path, switch):
    """APC on throughout; the cancellation switched at 4.5 s (20 cycles in): the drive leaves the
    unswitched run no faster than the blend, 1 - (1 - blend)^n of the cancellation's amplitude
    after n ticks (about 2 % in the first tick); switched off it fades out, switched on it
    learns from nothing."""
    switch_tick = 4500
    on_first = switch == "off"
    before = {"amplitude_phase_control": {"enabled": True, "cancel_harmonics": [2, 3] if on_first else []}}
    after = {"amplitude_phase_control": {"enabled": True, "cancel_harmonics": [] if on_first else [2, 3]}}
    twin = predict(load_bench(BENCHES / "metu-2014.yaml", CANCEL if on_first else APC), PRELOADED_5HZ)
    record, _ = worker_run(tmp_path, PRELOADED_5HZ, before, switch_tick, after)
    np.testing.assert_array_equal(record.samples[:switch_tick], twin.samples[:switch_tick])
    cancelled = predict(load_bench(BENCHES / "metu-2014.yaml", CANCEL), PRELOADED_5HZ).channel("drive_n")
    alone = predict(load_bench(BENCHES / "metu-2014.yaml", APC), PRELOADED_5HZ).channel("drive_n")
    amplitude_n = np.max(np.abs(cancelled - alone)[switch_tick - 400 : switch_tick + 400])
    assert amplitude_n > 20.0
    bench = load_bench(BENCHES / "metu-2014.yaml")
    blend = 1.0 - math.exp(-bench.controller.period_s / bench.controller.blend_time_s)
    ticks = np.arange(1, 300)
    window = slice(switch_tick, switch_tick + ticks.size)
    deviation = np.abs(record.channel("drive_n")[window] - twin.channel("drive_n")[window])
    assert deviation[0] <= 0.02 * amplitude_n
    assert np.all(deviation <= (1.0 - (1.0 - blend) ** ticks) * amplitude_n * 1.1)
    left = _harmonics_n(record, 5.0, 0.5, 28)
    alone_left = _harmonics_n(predict(load_bench(BENCHES / "metu-2014.yaml", APC), PRELOADED_5HZ), 5.0, 0.5, 28)
    if switch == "on":  # its corrections start from 0 and are learnt over cycles: it did switch
        assert left[1] <= alone_left[1] / 3.0 and left[2] <= alone_left[2] / 3.0
    else:
        assert deviation[150:].max() > 0.3 * amplitude_n  # it did switch
        assert left[2] == pytest.approx(alone_left[2], rel=0.3)


def test_an_abort_and_a_feedforward_switch_clear_what_it_learnt(tmp_path):
    """An abort resets the harmonic corrections with the rest (the state and report as new); a
    feedforward switch mid-run puts them back to 0 while the cancellation stays on, and they
    are learnt again on the new loop."""
    settings = {"amplitude_phase_control": {"enabled": True, "cancel_harmonics": [2, 3]}}
    _, worker = worker_run(tmp_path / "abort", PRELOADED_5HZ, settings, abort_at=4000)
    assert worker.last_run["end_state"] == "aborted"
    np.testing.assert_array_equal(worker._compensator[: apc.REPORT_END], compensator.new(worker.bench)[: apc.REPORT_END])

    corrections = [apc.HARMONIC + i * apc.HARMONIC_SLOTS + apc.H_CORRECTION for i in range(2)]
    bench = load_bench(BENCHES / "metu-2014.yaml")
    worker = Worker(bench, SimulatedBench(bench), tmp_path / "switch")
    worker.connect()
    run = {"profile": PRELOADED_5HZ.model_dump(mode="json"), "controller": settings}
    run_id = worker.command("start", {"run": run})["run_id"]
    while worker.run is not None:
        if worker.run_rows == 4000:
            assert all(math.hypot(*worker._compensator[b : b + 2]) > 5.0 for b in corrections)
            worker.command("set_controller", {"controller": {"reference_ff": {"enabled": False}, **settings}})
            assert all(worker._compensator[b] == worker._compensator[b + 1] == 0.0 for b in corrections)
        worker.tick()
    record = read_journal(tmp_path / "switch" / f"{run_id}.journal").record(bench.controller.period_s)
    harmonics_n = _harmonics_n(record, 5.0, 0.5, 30)
    alone = _harmonics_n(predict(load_bench(BENCHES / "metu-2014.yaml", APC), PRELOADED_5HZ), 5.0, 0.5, 30)
    assert harmonics_n[2] <= alone[2] / 3.0
