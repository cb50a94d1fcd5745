"""Simulated sensors: encoder quantisation, transducer noise, ADC clipping and seeded reproducibility."""

import math

import numpy as np
import pytest

from loadsim.analysis.predict import predict
from loadsim.channels import SIGNALS
from loadsim.compiled import njit
from loadsim.physics import plant, sensors
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile
from tests.conftest import BENCHES

SHIPPED = BENCHES / "metu-2014.yaml"


def _state(bench, force_n: float = 0.0, test_position_mm: float = 0.0) -> np.ndarray:
    """A plant state with the spring force ``force_n`` and the test article at ``test_position_mm``."""
    x = plant.initial_state(bench)
    x[plant.X_D] = test_position_mm
    x[plant.X_P] = test_position_mm + force_n / bench.spring_stiffness_n_per_mm
    return x


def _readings(x: np.ndarray, sp, n: int, seed_value: int = 1) -> np.ndarray:
    sensors.seed(seed_value)
    out = np.empty((n, sensors.READINGS))
    for i in range(n):
        sensors.measure(x, sp, out[i])
    return out


@pytest.mark.parametrize("resolution_mm", [0.005, 0.01])
def test_test_encoder_quantises_to_its_resolution(bench, resolution_mm):
    """The test-article position reads as the nearest multiple of the encoder resolution."""
    b = load_bench(SHIPPED, [f"sensors.test_encoder_resolution_mm={resolution_mm}"])
    sp = sensors.sensor_params(b)
    out = np.empty(sensors.READINGS)
    for position_mm in np.random.default_rng(3).uniform(-20.0, 20.0, 500):
        sensors.measure(_state(b, 0.0, position_mm), sp, out)
        counts = out[sensors.TEST_POSITION] / resolution_mm
        assert counts == pytest.approx(round(counts), abs=1e-9)
        assert abs(out[sensors.TEST_POSITION] - position_mm) <= resolution_mm / 2 + 1e-12
    assert bench.sensors.test_encoder_resolution_mm == 0.005


def test_load_encoder_quantises_and_velocity_is_exact(bench):
    """The load piston position reads in 1 um counts; its velocity channel is the plant's."""
    sp = sensors.sensor_params(bench)
    x = _state(bench, 0.0, 1.23456)
    x[plant.V_P] = 12.345678
    out = np.empty(sensors.READINGS)
    sensors.measure(x, sp, out)
    assert out[sensors.LOAD_POSITION] == pytest.approx(1.235, abs=1e-12)
    assert out[sensors.LOAD_VELOCITY] == 12.345678


def test_force_noise_has_configured_std_and_zero_mean(bench):
    """20000 readings of a constant 1 kN: standard deviation 33 N within 2 %, mean within 1 N,
    every reading a multiple of the ADC step (2 x 20 kN / 2^16)."""
    sp = sensors.sensor_params(bench)
    force = _readings(_state(bench, 1000.0), sp, 20_000)[:, sensors.FORCE]
    assert bench.sensors.force_noise_std_n == 33.0
    assert np.std(force) == pytest.approx(33.0, rel=0.02)
    assert abs(np.mean(force) - 1000.0) < 1.0
    lsb_n = 2 * 20_000 / 2**16
    assert sp.force_lsb_n == pytest.approx(lsb_n)
    np.testing.assert_allclose(force / lsb_n, np.round(force / lsb_n), atol=1e-6)
    silent = sensors.sensor_params(load_bench(SHIPPED, ["sensors.force_noise_std_n=0"]))
    quiet = _readings(_state(bench, 1000.0), silent, 10)[:, sensors.FORCE]
    assert np.ptp(quiet) == 0.0 and abs(quiet[0] - 1000.0) <= lsb_n / 2


def test_adc_clips_at_range(bench):
    """Force, pressures and spool read no more than their ranges (+-20 kN, +-25 MPa, +-1.1 x 10 V)."""
    sp = sensors.sensor_params(bench)
    for sign in (1.0, -1.0):
        x = _state(bench, sign * 30_000.0)
        x[plant.P_A] = x[plant.P_B] = sign * 40.0
        x[plant.X_V] = sign * 13.0
        out = _readings(x, sp, 200)
        np.testing.assert_array_equal(out[:, sensors.FORCE], sign * 20_000.0)
        np.testing.assert_array_equal(out[:, sensors.PRESSURE_A], sign * 25.0)
        np.testing.assert_array_equal(out[:, sensors.PRESSURE_B], sign * 25.0)
        np.testing.assert_allclose(out[:, sensors.SPOOL], sign * 11.0)
    inside = _readings(_state(bench, 19_000.0), sp, 2000)[:, sensors.FORCE]
    assert inside.max() < 20_000.0 and np.std(inside) > 25.0  # not clipped below the range


def test_same_seed_same_readings(bench):
    """Seeding the compiled generator makes readings reproducible; another seed changes them."""
    sp = sensors.sensor_params(bench)
    x = _state(bench, 500.0, 2.0)
    first, again, other = _readings(x, sp, 300, 7), _readings(x, sp, 300, 7), _readings(x, sp, 300, 8)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first[:, sensors.FORCE], other[:, sensors.FORCE])
    np.testing.assert_array_equal(first[:, sensors.TEST_POSITION], other[:, sensors.TEST_POSITION])  # noiseless


def _short_profile() -> Profile:
    return Profile.model_validate(
        {
            "name": "short",
            "reference": [{"type": "sine", "duration_s": 2.0, "amplitude": 1000.0, "freq_hz": 3.0}],
            "test_article": [{"type": "sine", "duration_s": 2.0, "amplitude": 1.0, "freq_hz": 1.0}],
        }
    )


def test_predict_is_reproducible_and_seeded(bench):
    """predict twice on the same bench and profile gives identical records; simulation.seed=2 differs."""
    profile = _short_profile()
    first, again = predict(bench, profile), predict(bench, profile)
    assert first.samples.shape == (2001, len(SIGNALS))
    np.testing.assert_array_equal(first.samples, again.samples)
    assert first.meta["seed"] == 1
    reseeded = predict(load_bench(SHIPPED, ["simulation.seed=2"]), profile)
    assert reseeded.meta["seed"] == 2
    assert not np.array_equal(first.samples, reseeded.samples)
    # the same noise statistics, only another draw: the tracking stays comparable
    rms = [np.sqrt(np.mean((r.channel("force_ref_n") - r.channel("force_n")) ** 2)) for r in (first, reseeded)]
    assert rms[1] == pytest.approx(rms[0], rel=0.2)


@njit
def _draw(out):
    for k in range(out.shape[0]):
        out[k] = sensors.standard_normal()


def test_noise_generator_is_standard_normal():
    """The ziggurat's samples: mean 0, variance 1, the normal's mass in every band out to the tail."""
    sensors.seed(11)
    samples = np.empty(400_000)
    _draw(samples)
    assert abs(samples.mean()) < 0.005
    assert samples.std() == pytest.approx(1.0, abs=0.005)
    edges = np.array([0.0, 0.5, 1.0, 2.0, 3.0, 3.442619855899, np.inf])  # the last band is the tail
    counts = np.histogram(np.abs(samples), bins=edges)[0] / samples.size
    expected = np.diff([math.erf(e / math.sqrt(2)) if np.isfinite(e) else 1.0 for e in edges])
    np.testing.assert_allclose(counts, expected, rtol=0.1)
    assert (samples > 3.5).any() and (samples < -3.5).any()
