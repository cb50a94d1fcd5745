"""Offline prediction of the thesis's experiments (chapter 5) through the one control loop."""

import numpy as np
import pytest

from loadsim.analysis.frf import estimate_frf
from loadsim.analysis.metrics import excitation_band_hz, run_metrics
from loadsim.analysis.predict import predict, replay
from loadsim.analysis.records import read_record
from loadsim.channels import CHANNELS
from loadsim.physics.bench import load_bench
from loadsim.physics.saturation import check_locus
from loadsim.profiles import load_profile
from tests.conftest import BENCHES, REPO

THESIS = REPO / "profiles" / "thesis"


def _thesis(name: str):
    return load_profile(THESIS / f"{name}.yaml")


def _bench(*overrides: str):
    return load_bench(BENCHES / "metu-2014.yaml", list(overrides))


@pytest.fixture(scope="module")
def disturbance_error_n():
    """First-harmonic force error for the 5 mm test-article chirp, F_d on and off, from the FRF."""
    profile = _thesis("disturbance-rejection")
    errors = {}
    for label, overrides in (("on", ()), ("off", ("controller.disturbance_ff.enabled=false",))):
        bench = _bench(*overrides)
        record = predict(bench, profile)
        response = estimate_frf(
            bench.spring_stiffness_n_per_mm * record.channel("test_position_mm"),
            record.channel("force_n"),
            record.period_s,
            band_hz=(0.1, 7.0),
        )
        gain_db, _ = response.at(np.array([1.7, 4.0, 6.0]))
        errors[label] = dict(zip((1.7, 4.0, 6.0), 10 ** (gain_db / 20) * bench.spring_stiffness_n_per_mm * 5.0))
    return errors


def test_disturbance_feedforward_rejects_the_test_article_motion(disturbance_error_n):
    """Around 4 Hz the error with F_d is at most a fifth of that without (thesis 5.1)."""
    assert disturbance_error_n["on"][4.0] <= disturbance_error_n["off"][4.0] / 5


def test_disturbance_errors_sit_in_the_model_range(disturbance_error_n):
    """Without F_d: of the order of 400 N at 1.7 Hz and 900 N at 4 Hz; with F_d a few hundred N at most."""
    off, on = disturbance_error_n["off"], disturbance_error_n["on"]
    assert off[1.7] == pytest.approx(400, rel=0.25)
    assert off[4.0] == pytest.approx(900, rel=0.25)
    assert max(on.values()) < 300


@pytest.fixture(scope="module")
def tracking():
    profile = _thesis("force-tracking-chirp")
    band = excitation_band_hz(profile)
    out = {}
    for label, overrides in (("on", ()), ("off", ("controller.reference_ff.enabled=false",))):
        bench = _bench(*overrides)
        out[label] = run_metrics(predict(bench, profile), bench.valve.max_command_v, band_hz=band, at_hz=(10.0,))
    return out


def test_tracking_without_reference_feedforward_loses_phase_near_4_to_5_hz(tracking):
    assert 3.5 <= tracking["off"]["dual_ten_phase_hz"] <= 5.5


def test_tracking_with_reference_feedforward_meets_dual_ten_at_10_hz(tracking):
    """Thesis 5.2: with F_u the gain stays within 1 dB and the phase within 10 degrees at 10 Hz."""
    on = tracking["on"]
    assert abs(on["gain_db_at_hz"]["10"]) <= 1.0
    assert abs(on["phase_deg_at_hz"]["10"]) <= 10.0
    assert on["dual_ten_bandwidth_hz"] >= 10.0
    assert on["rms_error_n"] < tracking["off"]["rms_error_n"]


@pytest.mark.parametrize("name", ["loading-7p5kn-1hz", "loading-10kn-1hz"])
def test_loading_limits_saturate_where_the_feasibility_check_says(bench, name):
    """Thesis 5.3: the valve saturates, and the check fed the predicted test-article speed
    flags the same instants: every flagged instant saturates, most saturated ones are flagged."""
    record = predict(bench, _thesis(name))
    saturated = np.abs(record.channel("command_v")) >= bench.valve.max_command_v * (1 - 1e-6)
    check = check_locus(bench, record.time_s, record.channel("force_ref_n"), record.channel("test_velocity_est_mm_s"))
    flagged = check.margin < 0
    assert saturated.mean() > 0.1 and flagged.any()
    near = np.ones(41, dtype=int)  # +-20 ms

    def dilate(mask):
        return np.convolve(mask.astype(int), near, mode="same") > 0

    assert (flagged & dilate(saturated)).sum() / flagged.sum() > 0.95
    assert (saturated & dilate(flagged)).sum() / saturated.sum() > 0.7


def test_3_kn_at_5_hz_moves_the_compliant_article_at_about_100_mm_s(bench):
    record = predict(bench, _thesis("loading-3kn-5hz"))
    speed = np.abs(record.channel("test_velocity_est_mm_s")[2000:8000])
    assert speed.max() == pytest.approx(100, rel=0.15)
    assert not (np.abs(record.channel("command_v")) >= bench.valve.max_command_v).any()


def test_open_loop_validation_drifts_toward_extension(free_piston):
    """Thesis 3.2 on the free-piston bench: the differential cylinder creeps out every cycle."""
    record = predict(free_piston, _thesis("open-loop-validation"))
    position = record.channel("load_position_mm")
    cycle_starts = position[::1000]
    assert np.all(np.diff(cycle_starts[1:-1]) > 1.0)
    assert record.channel("command_v").max() == pytest.approx(3.0, abs=0.01)


def test_record_files_round_trip(tmp_path, bench):
    record = predict(bench, _thesis("loading-3kn-5hz"))
    for suffix in (".csv", ".npz"):
        path = tmp_path / f"record{suffix}"
        record.write(path)
        again = read_record(path)
        assert len(again) == len(record)
        assert again.period_s == pytest.approx(record.period_s)
        np.testing.assert_allclose(again.samples, record.samples, rtol=1e-6, atol=1e-6)
    assert (tmp_path / "record.csv").read_text().splitlines()[0] == ",".join(CHANNELS)


def test_closed_loop_replay_of_its_own_record_has_small_residuals(rigid_bench):
    """Replaying a record's reference and measured motion reproduces it up to sensor noise."""
    record = predict(rigid_bench, _thesis("loading-3kn-5hz"))
    _, residuals = replay(rigid_bench, record)
    assert residuals["force_n"]["rms"] < 2 * rigid_bench.sensors.force_noise_std_n
    assert residuals["pressure_a_mpa"]["rms"] < 0.1
