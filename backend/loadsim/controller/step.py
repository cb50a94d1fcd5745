"""The one control step: ``step(state, params, reference, sensors) -> command``, in two halves
(:func:`observe`, :func:`command`) for a reference that needs this tick's estimates.

    u = K_p (F_ref - F) + K* g_u s/(T_LP s + 1) F_ref + g_d v_d_est,   |u| <= u_max

(with a part of F_ref whose rate is known, a load-aware virtual load's, the filter
differentiates the rest and that rate is added in its place).

The feedforward gains switch with the sign of the measured spool position (extension at or
above null), as in the thesis; K_p does not. Every gain acts through an effective value
that approaches its target with the blend time constant, so a switched path or a changed
gain never makes the command jump. Pure and compiled: the offline simulator and the
real-time worker call the very same function.
"""

from __future__ import annotations

import numpy as np

from loadsim.compiled import njit
from loadsim.controller.kalman import kalman_update

__all__ = ["STATE_SIZE", "new_state", "observe", "command", "step", "TEST_SPEED_EST", "TEST_ACCEL_EST", "STARTED"]

# Controller state layout.
REF_PREVIOUS = 0
REF_FILTERED = 1
KF_X = 2  # 3 values: test-article position, speed, acceleration estimates
TEST_SPEED_EST = KF_X + 1
TEST_ACCEL_EST = KF_X + 2
KF_P = 5  # 9 values: covariance, row-major
GAIN_KP = 14
GAIN_REF_EXT = 15
GAIN_REF_RET = 16
GAIN_DIST_EXT = 17
GAIN_DIST_RET = 18
STARTED = 19
STATE_SIZE = 20


def new_state() -> np.ndarray:
    """A controller that has not run yet: its first step initialises itself from its inputs."""
    return np.zeros(STATE_SIZE)


@njit(cache=True)
def _targets(p):
    return (
        p.kp_v_per_n,
        p.reference_gain_extension_v_s_per_n,
        p.reference_gain_retraction_v_s_per_n,
        p.disturbance_gain_extension_v_per_mm_s,
        p.disturbance_gain_retraction_v_per_mm_s,
    )


@njit(cache=True)
def observe(s, p, test_position_mm):
    """The first half of :func:`step`: the Kalman update from the encoder position and the gain
    blend; True on the controller's first tick (which initialises them instead)."""
    x = s[KF_X : KF_X + 3]
    cov = s[KF_P : KF_P + 9].reshape((3, 3))
    targets = _targets(p)
    if s[STARTED] == 0.0:
        x[0] = test_position_mm
        x[1] = 0.0
        x[2] = 0.0
        cov[:, :] = p.kalman_p0
        for i in range(5):
            s[GAIN_KP + i] = targets[i]
        s[STARTED] = 1.0
        return True
    kalman_update(x, cov, test_position_mm, p.kalman_phi, p.kalman_q, p.kalman_r_mm2)
    for i in range(5):
        s[GAIN_KP + i] += p.blend * (targets[i] - s[GAIN_KP + i])
    return False


@njit(cache=True)
def command(s, p, force_ref, force_n, spool_v, first, known_n, known_rate_n_s):
    """The second half of :func:`step`: the reference filter and the valve command in V
    (``first``: what :func:`observe` returned in this tick).

    ``known_n`` is a part of ``force_ref`` whose rate ``known_rate_n_s`` is known (a load-aware
    virtual load's, :func:`loadsim.controller.virtual_load.force_and_rate`): the reference
    filter differentiates the rest and the feedforward adds that rate; 0.0 and 0.0 for none."""
    differentiated = force_ref - known_n
    if first:
        s[REF_PREVIOUS] = differentiated
        s[REF_FILTERED] = 0.0
    s[REF_FILTERED] = p.reference_filter_pole * s[REF_FILTERED] + p.reference_filter_gain_1_s * (differentiated - s[REF_PREVIOUS])
    s[REF_PREVIOUS] = differentiated

    if p.open_loop > 0.0:
        u = force_ref
    else:
        extending = spool_v >= 0.0
        ref_gain = s[GAIN_REF_EXT] if extending else s[GAIN_REF_RET]
        dist_gain = s[GAIN_DIST_EXT] if extending else s[GAIN_DIST_RET]
        u = s[GAIN_KP] * (force_ref - force_n) + ref_gain * (s[REF_FILTERED] + known_rate_n_s) + dist_gain * s[TEST_SPEED_EST]
    return min(max(u, -p.max_command_v), p.max_command_v)


@njit(cache=True)
def step(s, p, force_ref, force_n, spool_v, test_position_mm):
    """Advance controller state ``s`` by one tick and return the valve command in V:
    :func:`observe`, then :func:`command` (a reference that depends on this tick's estimates,
    as a virtual load's does, goes between the two).

    ``force_ref`` is the force reference in N, or the valve command in V when
    ``p.open_loop``; the sensors are the measured force, spool position and encoder position.
    """
    first = observe(s, p, test_position_mm)
    return command(s, p, force_ref, force_n, spool_v, first, 0.0, 0.0)
