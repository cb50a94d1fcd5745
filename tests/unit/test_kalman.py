"""The kinematic Kalman filter of the test-article speed (thesis 4.54-4.72)."""

import numpy as np
import pytest

from loadsim.controller.design import design_controller
from loadsim.controller.kalman import initial_covariance, kalman_update, process_covariance, transition_matrix
from loadsim.physics.bench import load_bench
from tests.conftest import BENCHES

PERIOD_S = 1e-3
ENCODER_MM = 0.005
#: Thesis eq. 4.72, as printed (three significant digits).
THESIS_Q = np.array([[5e-10, 1.25e-6, 1.67e-3], [1.25e-6, 3.33e-3, 5.0], [1.67e-3, 5.0, 1e4]])
THESIS_GAIN = np.array([0.419, 113.0, 1.52e4])  # [-, 1/s, 1/s^2]


def _three_digits(a: np.ndarray) -> np.ndarray:
    return np.array([float(f"{v:.3g}") for v in a.ravel()]).reshape(a.shape)


def test_q_from_intensity_reproduces_eq_4_72(bench):
    """Q from q~ = 1e7 mm^2/s^5 at T_s = 1 ms equals eq. 4.72 to 3 significant digits; the
    controller uses it, with R = encoder resolution^2 = 25e-6 mm^2."""
    q = process_covariance(PERIOD_S, 1e7)
    np.testing.assert_array_equal(_three_digits(q), THESIS_Q)
    np.testing.assert_allclose(q, q.T, rtol=0, atol=0)
    p = design_controller(bench)
    np.testing.assert_allclose(p.kalman_q, q, rtol=1e-15)
    assert p.kalman_r_mm2 == pytest.approx(25e-6, rel=1e-12)
    np.testing.assert_allclose(p.kalman_phi, transition_matrix(PERIOD_S))


def test_q_follows_the_control_period():
    """Another period recomputes Q from q~ (a 2 ms controller does not copy the 1 ms matrix)."""
    p = design_controller(load_bench(BENCHES / "metu-2014.yaml", ["controller.period_s=0.002"]))
    np.testing.assert_allclose(p.kalman_q, process_covariance(0.002, 1e7), rtol=1e-15)
    assert p.kalman_q[0, 0] == pytest.approx(32 * THESIS_Q[0, 0], rel=1e-12)  # T^5 / 20
    np.testing.assert_allclose(p.kalman_phi, [[1, 0.002, 2e-6], [0, 1, 0.002], [0, 0, 1]])


def _converged_covariance(ticks: int = 3000):
    phi, q, r = transition_matrix(PERIOD_S), process_covariance(PERIOD_S, 1e7), ENCODER_MM**2
    x, p = np.zeros(3), initial_covariance(r)
    for _ in range(ticks):
        kalman_update(x, p, 0.0, phi, q, r)
    return phi, q, r, p


def test_gain_converges_to_the_thesis_value():
    """The steady-state gain is about [0.419, 113 1/s, 1.52e4 1/s^2], both recomputed from the
    converged covariance and recovered from one compiled update with a unit innovation."""
    phi, q, r, p = _converged_covariance()
    p_before = p.copy()
    kalman_update(np.zeros(3), p, 0.0, phi, q, r)
    np.testing.assert_allclose(p, p_before, rtol=1e-9)  # converged
    predicted = phi @ p @ phi.T + q
    gain = predicted[:, 0] / (predicted[0, 0] + r)
    np.testing.assert_allclose(gain, THESIS_GAIN, rtol=0.02)
    x = np.zeros(3)
    kalman_update(x, p, 1.0, phi, q, r)  # prediction 0, innovation 1: x = K
    np.testing.assert_allclose(x, gain, rtol=1e-9)
    np.testing.assert_allclose(p, p.T, rtol=1e-9)
    assert np.all(np.linalg.eigvalsh(p) > 0)


def _speed_errors(position_mm: np.ndarray, speed_mm_s: np.ndarray, skip_s: float = 0.5) -> tuple[float, float]:
    """RMS speed error (mm/s) after ``skip_s`` of the Kalman estimate and of the first-order
    backward difference, both from the 5 um quantised encoder position."""
    z_mm = np.round(position_mm / ENCODER_MM) * ENCODER_MM
    phi, q, r = transition_matrix(PERIOD_S), process_covariance(PERIOD_S, 1e7), ENCODER_MM**2
    x, p = np.array([z_mm[0], 0.0, 0.0]), initial_covariance(r)
    kalman = np.zeros_like(z_mm)
    for k in range(1, z_mm.size):
        kalman_update(x, p, z_mm[k], phi, q, r)
        kalman[k] = x[1]
    backward = np.concatenate([[0.0], np.diff(z_mm) / PERIOD_S])
    keep = slice(int(skip_s / PERIOD_S), None)

    def rms(e):
        return float(np.sqrt(np.mean(e[keep] ** 2)))

    return rms(kalman - speed_mm_s), rms(backward - speed_mm_s)


T_S = np.arange(0.0, 4.0, PERIOD_S)


def _sine(amplitude_mm: float, freq_hz: float):
    w = 2 * np.pi * freq_hz
    return amplitude_mm * np.sin(w * T_S), amplitude_mm * w * np.cos(w * T_S)


def test_estimate_beats_backward_difference_at_low_speed():
    """On quantised encoder data at low speed the Kalman speed beats the backward difference:
    observed 8.2x for a 0.5 mm 0.5 Hz sine (1.57 mm/s peak), 2.7x for a 0.3 mm/s ramp."""
    kalman, backward = _speed_errors(*_sine(0.5, 0.5))
    assert backward / kalman >= 5.0, (kalman, backward)
    assert kalman < 0.3  # mm/s, against 1.57 mm/s peak
    kalman, backward = _speed_errors(0.3 * T_S + 0.0012, np.full_like(T_S, 0.3))
    # one count every 17 ms: the thesis tuning (113 1/s) follows each count, hence the smaller factor
    assert backward / kalman >= 2.5, (kalman, backward)
    assert kalman < 0.5


def test_estimate_not_worse_at_high_speed():
    """At 5 mm, 5 Hz (157 mm/s peak) the estimate's lag costs little: within 1.5x the backward
    difference (observed 1.03x)."""
    kalman, backward = _speed_errors(*_sine(5.0, 5.0))
    assert kalman <= 1.5 * backward, (kalman, backward)


def test_estimate_has_no_bias_on_a_ramp():
    """A constant speed is estimated without steady-state error (exact positions), and with
    noise only when the positions are quantised."""
    speed_mm_s = 37.0
    phi, q, r = transition_matrix(PERIOD_S), process_covariance(PERIOD_S, 1e7), ENCODER_MM**2
    x, p = np.zeros(3), initial_covariance(r)
    for k in range(1, 1000):
        kalman_update(x, p, speed_mm_s * k * PERIOD_S, phi, q, r)
    assert x[1] == pytest.approx(speed_mm_s, rel=1e-9)
    assert x[2] == pytest.approx(0.0, abs=1e-6)
    quantised, _ = _speed_errors(speed_mm_s * T_S, np.full_like(T_S, speed_mm_s), skip_s=3.0)
    assert quantised < 1.0


def test_configured_process_covariance_replaces_intensity():
    """A Q matrix in the bench config is used as given, whatever q~ says; R can be given too."""
    matrix = [[1e-9, 0.0, 0.0], [0.0, 1e-2, 0.0], [0.0, 0.0, 1e3]]
    bench = load_bench(
        BENCHES / "metu-2014.yaml",
        [
            f"controller.kalman.process_covariance={matrix}",
            "controller.kalman.process_intensity_mm2_per_s5=1e9",
            "controller.kalman.measurement_variance_mm2=4e-6",
        ],
    )
    p = design_controller(bench)
    np.testing.assert_array_equal(p.kalman_q, np.array(matrix))
    assert p.kalman_r_mm2 == 4e-6
    thesis = load_bench(BENCHES / "metu-2014.yaml", [f"controller.kalman.process_covariance={THESIS_Q.tolist()}"])
    np.testing.assert_array_equal(design_controller(thesis).kalman_q, THESIS_Q)
    intensity_only = load_bench(BENCHES / "metu-2014.yaml", ["controller.kalman.process_intensity_mm2_per_s5=1e9"])
    np.testing.assert_allclose(design_controller(intensity_only).kalman_q, process_covariance(PERIOD_S, 1e9))
