"""Peak-valley control (PVC): the online compensator of cyclic force profiles, compiled and
allocation-free, between the target and the controller in the one control path.

The commanded frequency f (per sample, 0 where the profile is no sine or sweep) is integrated
into cycles. Over each whole cycle the peak and the valley of the target and of the measured
force are taken after the same short low-pass (two one-poles of :data:`FILTER_CYCLES` each),
so the filter's lag and attenuation cancel in the comparison and the noise's bias on a raw peak
(about +2 sigma) shrinks below the tolerance. At the end of a cycle the drive's amplitude
correction and mean shift move toward what makes the force's peak and valley the target's, by
at most ``rate_per_cycle`` of the amplitude per cycle and within their bounds:

    drive = mean_target + d_mean + (1 + d_amp) (target - mean_target),

the mean that of the last cycle's target. The effective corrections follow the set ones through
the controller's blend, so switching it (or a segment that is no sine) is bumpless. Corrections
not converged within ``max_cycles`` are held (:func:`drive` says so once, for the worker's event).

Its state and parameters occupy one slice of the compensator's float64 array from :data:`BASE`
on (:mod:`loadsim.controller.compensator`), after the amplitude-phase control's.
"""

from __future__ import annotations

import math

import numpy as np

from loadsim.compiled import njit
from loadsim.controller import amplitude_phase as apc
from loadsim.physics.bench import ControllerDefaults

__all__ = ["BASE", "SIZE", "configure", "reset", "restart", "drive", "report", "ADAPTING", "CONVERGED", "HELD"]

BASE = apc.SIZE
# State layout.
PHASE = BASE  # the cycle's fraction elapsed, in [0, 1)
TARGET_1, TARGET = BASE + 1, BASE + 2  # the target after the two low-pass stages
FORCE_1, FORCE = BASE + 3, BASE + 4  # the force after the two low-pass stages
TARGET_MAX, TARGET_MIN = BASE + 5, BASE + 6  # this cycle's extremes of the filtered target
FORCE_MAX, FORCE_MIN = BASE + 7, BASE + 8  # ... of the filtered force
RAW_MAX, RAW_MIN = BASE + 9, BASE + 10  # ... of the target itself (its mean)
TARGET_MEAN = BASE + 11  # the last whole cycle's target mean, N
AMP, SHIFT = BASE + 12, BASE + 13  # the set corrections: d_amp (a fraction), d_mean (N)
AMP_E, SHIFT_E, MEAN_E = BASE + 14, BASE + 15, BASE + 16  # the effective (blended) ones and mean
PEAK_ERROR, VALLEY_ERROR = BASE + 17, BASE + 18  # the last whole cycle's target - force, filtered, N
CYCLES = BASE + 19  # whole cycles since the last (re)start
STATUS = BASE + 20  # ADAPTING, CONVERGED or HELD
STARTED = BASE + 21  # 1.0 once the filters have their first sample
STATE_END = BASE + 22
# Parameter layout (after the state).
ON = BASE + 22  # 1.0: switched on
MAX_AMP = BASE + 23  # bound of |d_amp|
MAX_SHIFT = BASE + 24  # bound of |d_mean|, N
RATE = BASE + 25  # bound of each correction's step per cycle, a fraction of the amplitude
TOLERANCE = BASE + 26  # a fraction of the target's amplitude
MAX_CYCLES = BASE + 27
BLEND = BASE + 28  # per-tick fraction of the blend (the controller's)
SIZE = BASE + 29
ADAPTING, CONVERGED, HELD = 0.0, 1.0, 2.0
#: Each stage of the low-pass has this time constant, in cycles (0.02: at 1 Hz 20 ms, its noise
#: about 0.16 sigma; the same filter on target and force, so its lag cancels).
FILTER_CYCLES = 0.02
#: The first whole cycle after a (re)start holds the filters' start: it corrects nothing.
SETTLING_CYCLES = 1.0
#: Each cycle moves the corrections by this fraction of the error (within the rate), so the
#: noise of one cycle's extremes is halved in the drive.
CORRECTION_GAIN = 0.5
#: Below this (a fraction; N) both corrections of a compensator switched off have faded out: its state resets.
FADED = 1e-6
#: A cycle whose target amplitude is below this (N) is no cycle to correct.
MIN_AMPLITUDE_N = 1.0


def configure(a: np.ndarray, settings: ControllerDefaults, open_loop: bool = False) -> None:
    """Write the parameters of ``settings.peak_valley_control`` into ``a`` in place; its state is kept."""
    pvc = settings.peak_valley_control
    a[ON] = 1.0 if pvc.enabled and not open_loop else 0.0
    a[MAX_AMP] = pvc.max_amplitude_gain
    a[MAX_SHIFT] = pvc.max_mean_shift_n
    a[RATE] = pvc.rate_per_cycle
    a[TOLERANCE] = pvc.tolerance_pct / 100.0
    a[MAX_CYCLES] = pvc.max_cycles
    a[BLEND] = 1.0 - math.exp(-settings.period_s / settings.blend_time_s)


@njit(cache=True)
def _new_cycle(s):
    s[TARGET_MAX] = s[FORCE_MAX] = s[RAW_MAX] = -math.inf
    s[TARGET_MIN] = s[FORCE_MIN] = s[RAW_MIN] = math.inf


@njit(cache=True)
def reset(s):
    """Forget everything (a trip, an abort, a new run): no contribution; the parameters are kept."""
    s[BASE:STATE_END] = 0.0
    _new_cycle(s)


@njit(cache=True)
def restart(s):
    """Forget what was learnt (a feedforward path switched): the set corrections back to 0 (the
    effective ones follow through the blend), the convergence count cleared."""
    s[AMP] = s[SHIFT] = 0.0
    s[CYCLES] = 0.0
    s[STATUS] = ADAPTING


@njit(cache=True)
def _clamp(x, bound):
    return min(max(x, -bound), bound)


@njit(cache=True)
def _end_cycle(s):
    """The whole cycle's peak and valley compared; one bounded step of the corrections; True when held now."""
    amplitude_n = 0.5 * (s[TARGET_MAX] - s[TARGET_MIN])
    s[PEAK_ERROR] = s[TARGET_MAX] - s[FORCE_MAX]
    s[VALLEY_ERROR] = s[TARGET_MIN] - s[FORCE_MIN]
    s[TARGET_MEAN] = 0.5 * (s[RAW_MAX] + s[RAW_MIN])
    s[CYCLES] += 1.0
    force_amplitude_n = 0.5 * (s[FORCE_MAX] - s[FORCE_MIN])
    if s[CYCLES] <= SETTLING_CYCLES or s[STATUS] == HELD or amplitude_n < MIN_AMPLITUDE_N or force_amplitude_n <= 0.0:
        return False
    rate = s[RATE]
    wanted_amp = (1.0 + s[AMP]) * amplitude_n / force_amplitude_n - 1.0
    s[AMP] = _clamp(s[AMP] + _clamp(CORRECTION_GAIN * (wanted_amp - s[AMP]), rate), s[MAX_AMP])
    mean_error_n = 0.5 * (s[PEAK_ERROR] + s[VALLEY_ERROR])
    s[SHIFT] = _clamp(s[SHIFT] + _clamp(CORRECTION_GAIN * mean_error_n, rate * amplitude_n), s[MAX_SHIFT])
    tolerance_n = s[TOLERANCE] * amplitude_n
    if abs(s[PEAK_ERROR]) <= tolerance_n and abs(s[VALLEY_ERROR]) <= tolerance_n:
        s[STATUS] = CONVERGED
    elif s[STATUS] == ADAPTING and s[CYCLES] > s[MAX_CYCLES]:
        s[STATUS] = HELD
        return True
    return False


@njit(cache=True)
def drive(s, target_n, force_n, freq_hz, period_s):
    """(drive_n, held): as :func:`loadsim.controller.amplitude_phase.drive`, for peak-valley
    control: the reference the loop follows for this tick's ``target_n`` (after any other
    compensator), measured ``force_n`` and commanded ``freq_hz`` (0: no cycle; the contribution
    fades out), and True in the tick its corrections are held for not converging."""
    on = s[ON] > 0.0 and freq_hz > 0.0
    if not on and s[AMP_E] == 0.0 and s[SHIFT_E] == 0.0:
        if s[STARTED] != 0.0:  # off between cycles with nothing learnt: start afresh next time
            reset(s)
        return target_n, False
    held = False
    if on:
        alpha = min(period_s / (FILTER_CYCLES / freq_hz), 0.5)
        if s[STARTED] == 0.0:  # the filters start at the first sample: no transient from 0
            s[TARGET_1] = s[TARGET] = target_n
            s[FORCE_1] = s[FORCE] = force_n
            if s[AMP_E] == 0.0:  # no contribution yet: the mean can start here without a bump
                s[MEAN_E] = target_n
            s[STARTED] = 1.0
        s[TARGET_1] += alpha * (target_n - s[TARGET_1])
        s[TARGET] += alpha * (s[TARGET_1] - s[TARGET])
        s[FORCE_1] += alpha * (force_n - s[FORCE_1])
        s[FORCE] += alpha * (s[FORCE_1] - s[FORCE])
        s[TARGET_MAX] = max(s[TARGET_MAX], s[TARGET])
        s[TARGET_MIN] = min(s[TARGET_MIN], s[TARGET])
        s[FORCE_MAX] = max(s[FORCE_MAX], s[FORCE])
        s[FORCE_MIN] = min(s[FORCE_MIN], s[FORCE])
        s[RAW_MAX] = max(s[RAW_MAX], target_n)
        s[RAW_MIN] = min(s[RAW_MIN], target_n)
        s[PHASE] += freq_hz * period_s
        if s[PHASE] >= 1.0:
            s[PHASE] -= 1.0
            held = _end_cycle(s)
            _new_cycle(s)
        w = s[BLEND]
        s[AMP_E] += w * (s[AMP] - s[AMP_E])
        s[SHIFT_E] += w * (s[SHIFT] - s[SHIFT_E])
        if s[CYCLES] >= 1.0:
            s[MEAN_E] += w * (s[TARGET_MEAN] - s[MEAN_E])
    else:  # fading out; a cycle that follows starts afresh (its filters and window)
        s[STARTED] = s[PHASE] = 0.0
        _new_cycle(s)
        w = s[BLEND]
        s[AMP_E] -= w * s[AMP_E]
        s[SHIFT_E] -= w * s[SHIFT_E]
        if abs(s[AMP_E]) < FADED and abs(s[SHIFT_E]) < FADED:
            reset(s)
            return target_n, held
    return target_n + s[SHIFT_E] + s[AMP_E] * (target_n - s[MEAN_E]), held


def report(s: np.ndarray) -> dict:
    """What peak-valley control did in ``s`` so far: ``held`` (its corrections held for not
    converging), the set amplitude correction (a fraction) and mean correction, and the last whole
    cycle's peak and valley errors, target - force after the low-pass, in N."""
    return {
        "held": bool(s[STATUS] == HELD),
        "amplitude_correction": float(s[AMP]),
        "mean_correction_n": float(s[SHIFT]),
        "peak_error_n": float(s[PEAK_ERROR]),
        "valley_error_n": float(s[VALLEY_ERROR]),
    }
