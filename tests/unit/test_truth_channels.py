"""Issue 14 item 8: a simulated record carries the plant's noise-free force and test-article motion
(``force_true_n``, ``test_position_true_mm``, ``test_velocity_true_mm_s``), aligned with the readings
beside them, and the tracking error judged on it (``rms_error_true_n``). A real bench's record has
them as NaN (tests/unit/test_udp_run.py)."""

import numpy as np
import pytest

from loadsim.analysis.metrics import run_metrics
from loadsim.analysis.predict import predict
from loadsim.analysis.records import Record
from loadsim.channels import SIGNALS
from loadsim.physics.bench import load_bench
from loadsim.profiles import load_profile
from tests.conftest import BENCHES, REPO

LOADING = load_profile(REPO / "profiles" / "thesis" / "loading-3kn-5hz.yaml")
DISTURBANCE = load_profile(REPO / "profiles" / "thesis" / "disturbance-rejection.yaml")


def _bench(*overrides: str):
    return load_bench(BENCHES / "metu-2014.yaml", list(overrides))


def test_truth_channels_follow_the_virtual_load_in_the_registry():
    start = SIGNALS.index("virtual_load_n") + 1  # appended after it: older records keep their columns
    assert SIGNALS[start : start + 3] == ("force_true_n", "test_position_true_mm", "test_velocity_true_mm_s")


@pytest.mark.parametrize("delay_ticks", [0, 3])
def test_the_measured_force_is_the_truth_plus_the_sensor_noise(delay_ticks):
    """force_n - force_true_n is the transducer's 33 N noise, whatever the measurement delay: the
    truth is that of the instant the reading was taken, not of the tick that records it."""
    bench = _bench(f"io.measurement_delay_ticks={delay_ticks}")
    record = predict(bench, LOADING)
    noise = record.channel("force_n") - record.channel("force_true_n")
    assert np.std(noise) == pytest.approx(bench.sensors.force_noise_std_n, rel=0.05)
    assert abs(np.mean(noise)) < 2.0
    # the 3 kN, 5 Hz force moves up to 94 N per tick: a tick of misalignment would correlate the
    # difference with the force's rate
    rate = np.diff(record.channel("force_true_n"))
    assert abs(np.corrcoef(noise[1:], rate)[0, 1]) < 0.05


def test_the_encoder_quantises_the_true_position_and_the_true_speed_is_the_articles():
    record = predict(_bench(), DISTURBANCE)
    true_mm = record.channel("test_position_true_mm")
    resolution = _bench().sensors.test_encoder_resolution_mm
    assert np.max(np.abs(record.channel("test_position_mm") - true_mm)) <= resolution / 2 + 1e-4
    speed = record.channel("test_velocity_true_mm_s")
    assert np.allclose(np.diff(true_mm) / record.period_s, 0.5 * (speed[1:] + speed[:-1]), atol=2.0)
    assert 200 < np.abs(speed).max() < 240  # 5 mm at up to 7 Hz


def test_rms_error_true_n_leaves_the_noise_out():
    """With the 33 N transducer noise the measured RMS error carries it (in quadrature); the
    noise-free one does not, and without noise the two agree to the ADC's resolution."""
    noisy = run_metrics(predict(_bench(), LOADING), 10.0)
    quiet = run_metrics(predict(_bench().without_sensor_noise(), LOADING), 10.0)
    assert noisy["rms_error_n"] ** 2 - noisy["rms_error_true_n"] ** 2 == pytest.approx(33.0**2, rel=0.2)
    assert quiet["rms_error_true_n"] == pytest.approx(quiet["rms_error_n"], abs=0.5)
    assert noisy["rms_error_true_n"] == pytest.approx(quiet["rms_error_true_n"], rel=0.05)


def test_a_record_without_truth_has_no_true_error():
    record = predict(_bench(), LOADING)
    samples = record.samples.copy()
    samples[:, SIGNALS.index("force_true_n")] = np.nan
    metrics = run_metrics(Record(record.period_s, samples), 10.0)
    assert metrics["rms_error_true_n"] is None and metrics["rms_error_n"] is not None
    assert run_metrics(record, 10.0, open_loop=True)["rms_error_true_n"] is None
