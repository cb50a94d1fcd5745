"""Kinematic Kalman filter: a Wiener-process-acceleration model of the test article's motion.

State (position mm, speed mm/s, acceleration mm/s^2), measured through the quantised
encoder position (thesis 4.54-4.72). The filter is one compiled update per tick.
"""

from __future__ import annotations

import numpy as np

from loadsim.compiled import njit

__all__ = ["transition_matrix", "process_covariance", "initial_covariance", "kalman_update"]


def transition_matrix(period_s: float) -> np.ndarray:
    """Phi = exp(A T) of the triple integrator (eq. 4.60)."""
    t = period_s
    return np.array([[1.0, t, t * t / 2], [0.0, 1.0, t], [0.0, 0.0, 1.0]])


def process_covariance(period_s: float, intensity_mm2_per_s5: float) -> np.ndarray:
    """Q of white jerk with spectral density q~ over one period (eq. 4.61)."""
    t = period_s
    return intensity_mm2_per_s5 * np.array(
        [
            [t**5 / 20, t**4 / 8, t**3 / 6],
            [t**4 / 8, t**3 / 3, t**2 / 2],
            [t**3 / 6, t**2 / 2, t],
        ]
    )


def initial_covariance(measurement_variance_mm2: float) -> np.ndarray:
    """P_0: the position is known to the encoder's accuracy, speed and acceleration are not."""
    return np.diag([measurement_variance_mm2, 100.0**2, 1e4**2])


@njit(cache=True)
def kalman_update(x, p, z_mm, phi, q, r_mm2):
    """One predict-correct cycle in place: state ``x`` (3), covariance ``p`` (3, 3), measurement z.

    ``phi`` is the unit upper-triangular transition of :func:`transition_matrix`; the update
    is written out so that it allocates nothing.
    """
    a, b, c = phi[0, 1], phi[0, 2], phi[1, 2]
    # Predict: x- = Phi x, P- = Phi P Phi^T + Q, with M = Phi P.
    xp0 = x[0] + a * x[1] + b * x[2]
    xp1 = x[1] + c * x[2]
    xp2 = x[2]
    m00 = p[0, 0] + a * p[1, 0] + b * p[2, 0]
    m01 = p[0, 1] + a * p[1, 1] + b * p[2, 1]
    m02 = p[0, 2] + a * p[1, 2] + b * p[2, 2]
    m10 = p[1, 0] + c * p[2, 0]
    m11 = p[1, 1] + c * p[2, 1]
    m12 = p[1, 2] + c * p[2, 2]
    m20, m21, m22 = p[2, 0], p[2, 1], p[2, 2]
    p00 = m00 + a * m01 + b * m02 + q[0, 0]
    p01 = m01 + c * m02 + q[0, 1]
    p02 = m02 + q[0, 2]
    p11 = m11 + c * m12 + q[1, 1]
    p12 = m12 + q[1, 2]
    p22 = m22 + q[2, 2]
    p10 = m10 + a * m11 + b * m12 + q[1, 0]
    p20 = m20 + a * m21 + b * m22 + q[2, 0]
    p21 = m21 + c * m22 + q[2, 1]
    # Correct with the position measurement, H = [1 0 0].
    s = p00 + r_mm2
    k0, k1, k2 = p00 / s, p10 / s, p20 / s
    innovation = z_mm - xp0
    x[0] = xp0 + k0 * innovation
    x[1] = xp1 + k1 * innovation
    x[2] = xp2 + k2 * innovation
    p[0, 0], p[0, 1], p[0, 2] = p00 - k0 * p00, p01 - k0 * p01, p02 - k0 * p02
    p[1, 0], p[1, 1], p[1, 2] = p10 - k1 * p00, p11 - k1 * p01, p12 - k1 * p02
    p[2, 0], p[2, 1], p[2, 2] = p20 - k2 * p00, p21 - k2 * p01, p22 - k2 * p02
