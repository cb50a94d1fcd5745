"""Amplitude-phase control (APC): the online compensator of sines and sine sweeps, compiled and
allocation-free, between the target and the controller in the one control path.

At the commanded frequency f (per sample, 0 where the profile is no sine or sweep) a recursive
quadrature demodulation (two cascaded one-poles of one cycle each, after removing the target's
mean) estimates every tick the first harmonic R of the target and E of the tracking error
(target - force). A complex gain G = G0(f) C, seeded with G0 = 1/T(j 2 pi f) of the linear loop
(:func:`loadsim.controller.design.closed_loop_response`), adapts C with a bounded rate until E
is 0; the drive is the target plus the quadrature correction

    drive = target + w Re{(G - 1) R e^{j theta}},    theta = the phase of f integrated,

whose weight w blends in and out with the controller's blend, so switching it (or a segment
that is no sine) is bumpless. |G| stays within [1/max_gain, max_gain] and |arg G| within the
maximum phase; a gain that has not converged within the set cycles is held (:func:`drive`
says so once, for the worker's event; :func:`report` gives the cycle and the gain held).

Harmonic cancellation (``cancel_harmonics``: 2, 3 or both) estimates the error's k-th harmonic
E_k the same way at k theta (two one-poles of one cycle each) and integrates a correction
D_k += mu G0(k f) E_k, |D_k| within ``max_harmonic_pct`` of |R|, so the force's k-th harmonic
goes to the target's; each D_k is added as w w_k Re{D_k e^{jk theta}}, its own weight w_k
blending in and out with its switch.

One float64 array holds its state, its parameters and the seed table from index 0 (the online
compensators' array, :func:`loadsim.controller.compensator.new`; :func:`configure`), so the tick
passes one array and the controller's parameters are untouched.
"""

from __future__ import annotations

import math

import numpy as np

from loadsim.compiled import njit
from loadsim.controller.design import closed_loop_response
from loadsim.physics.bench import BenchConfig, ControllerDefaults
from loadsim.profiles import Profile
from loadsim.profiles.sampling import ProfileSamples

__all__ = ["SIZE", "configure", "reset", "restart", "drive", "report", "commanded_hz", "ADAPTING", "CONVERGED", "HELD"]

# State layout.
MEAN_1, MEAN = 0, 1  # the target's mean, two one-pole stages
TARGET_1, TARGET = 2, 4  # (Re, Im) of the target's first harmonic R, two stages
ERROR_1, ERROR = 6, 8  # (Re, Im) of the error's first harmonic E, two stages
PHASE = 10  # theta in rad, in [0, 2 pi)
FREQ = 11  # the frequency last commanded, Hz
CORRECTION = 12  # (Re, Im) of C, the learnt correction of the seed
GAIN = 14  # (Re, Im) of G
WEIGHT = 16  # w, the contribution's blend
CYCLES = 17  # cycles adapted since the last (re)start
STATUS = 18  # ADAPTING, CONVERGED or HELD
HARMONIC = 19  # per cancelled harmonic k = 2, 3 (HARMONIC_SLOTS each from HARMONIC + (k - 2) HARMONIC_SLOTS):
H_ERROR_1, H_ERROR, H_CORRECTION, H_WEIGHT = 0, 2, 4, 6  # (Re, Im) of E_k in two stages, (Re, Im) of D_k (N), w_k
HARMONIC_SLOTS = 7
HARMONICS = (2, 3)
STATE_SIZE = HARMONIC + HARMONIC_SLOTS * len(HARMONICS)
# The report of the run so far (cleared by :func:`reset`, kept when a contribution fades out).
HELD_AT = STATE_SIZE  # the cycle the gain was last held at; 0: not held
HELD_GAIN = STATE_SIZE + 1  # (Re, Im) of the gain held
REPORT_END = STATE_SIZE + 3
# Parameter layout (after the state and the report).
ON = REPORT_END  # 1.0: switched on (its contribution blends in)
MAX_GAIN = ON + 1
MAX_PHASE = ON + 2  # rad
RATE = ON + 3  # the gain's adaptation per cycle: 1 / its time constant in cycles
TOLERANCE = ON + 4  # a fraction of the target's first harmonic
MAX_CYCLES = ON + 5
BLEND = ON + 6  # per-tick fraction of the blend (the controller's)
CANCEL = ON + 7  # per harmonic of HARMONICS: 1.0 when it is cancelled
MAX_HARMONIC = CANCEL + len(HARMONICS)  # bound of |D_k| over |R|
SEED_COUNT = MAX_HARMONIC + 1  # points of the seed table: 1/T at 0, SEED_STEP, 2 SEED_STEP, ... Hz
SEED_STEP = SEED_COUNT + 1
SEED_RE = SEED_COUNT + 2
#: The seed table spans 0 Hz to this fraction of the loop rate.
SEED_TOP_FRACTION = 0.125
SEED_POINTS = 501
SEED_IM = SEED_RE + SEED_POINTS
SIZE = SEED_IM + SEED_POINTS
ADAPTING, CONVERGED, HELD = 0.0, 1.0, 2.0
#: Below this weight a compensator switched off has faded out: its state resets.
WEIGHT_FLOOR = 1e-6
#: Each stage of the harmonics' low-pass has this time constant, in cycles.
HARMONIC_STAGE_CYCLES = 0.5
#: Each stage of the cancelled harmonics' low-pass has this time constant, in cycles of the
#: commanded frequency (longer than the first harmonic's: it also removes the first harmonic's error).
CANCEL_STAGE_CYCLES = 1.0
#: The estimates settle over this many cycles (two one-cycle poles) before the gain adapts.
SETTLING_CYCLES = 2.0
#: The error-over-target ratio is regularised by this target amplitude squared (N^2).
_FLOOR_N2 = 1.0


def configure(a: np.ndarray, bench: BenchConfig, settings: ControllerDefaults | None = None, open_loop: bool = False) -> None:
    """Write the parameters and the seed table (1/T of the linear loop with these settings of
    ``bench``'s, or its own; 1 without a force loop or switched off) into ``a`` in place; its
    state is kept."""
    c = settings or bench.controller
    apc = c.amplitude_phase_control
    on = apc.enabled and not open_loop
    a[ON] = 1.0 if on else 0.0
    a[MAX_GAIN] = apc.max_gain
    a[MAX_PHASE] = math.radians(apc.max_phase_deg)
    a[RATE] = 1.0 / apc.adaptation_cycles
    a[TOLERANCE] = apc.tolerance_pct / 100.0
    a[MAX_CYCLES] = apc.max_cycles
    a[BLEND] = 1.0 - math.exp(-c.period_s / c.blend_time_s)
    for i, k in enumerate(HARMONICS):
        a[CANCEL + i] = 1.0 if k in apc.cancel_harmonics else 0.0
    a[MAX_HARMONIC] = apc.max_harmonic_pct / 100.0
    if on and bench.spring.coupled:
        freq_hz = np.linspace(0.0, SEED_TOP_FRACTION / c.period_s, SEED_POINTS)
        inverse = 1.0 / closed_loop_response(bench, freq_hz, c)
        a[SEED_COUNT], a[SEED_STEP] = SEED_POINTS, freq_hz[1]
        a[SEED_RE:SEED_IM], a[SEED_IM:SIZE] = inverse.real, inverse.imag
    else:
        a[SEED_COUNT], a[SEED_STEP], a[SEED_RE], a[SEED_IM] = 1.0, 1.0, 1.0, 0.0


@njit(cache=True)
def _forget(s):
    """No contribution, the gain back to its seed, no harmonic correction; the report kept."""
    s[:STATE_SIZE] = 0.0
    s[CORRECTION] = 1.0


@njit(cache=True)
def reset(s):
    """Forget everything (a trip, an abort, a new run), the report too; the parameters are kept."""
    _forget(s)
    s[STATE_SIZE:REPORT_END] = 0.0


@njit(cache=True)
def restart(s):
    """Forget what was learnt (a feedforward path switched): the gain back to its seed, the
    harmonic corrections to 0, the error estimates and the convergence count cleared; the
    target's estimate and the blends kept."""
    s[ERROR_1 : ERROR + 2] = 0.0
    s[CORRECTION] = 1.0
    s[CORRECTION + 1] = 0.0
    s[CYCLES] = 0.0
    s[STATUS] = ADAPTING
    for i in range(len(HARMONICS)):
        b = HARMONIC + i * HARMONIC_SLOTS
        s[b : b + H_WEIGHT] = 0.0


@njit(cache=True)
def _seed(s, freq_hz):
    """G0 at ``freq_hz``, linear in the seed table (held beyond its end)."""
    n = int(s[SEED_COUNT])
    x = freq_hz / s[SEED_STEP]
    if x >= n - 1:
        return s[SEED_RE + n - 1], s[SEED_IM + n - 1]
    i = int(x)
    w = x - i
    return (1.0 - w) * s[SEED_RE + i] + w * s[SEED_RE + i + 1], (1.0 - w) * s[SEED_IM + i] + w * s[SEED_IM + i + 1]


@njit(cache=True)
def _bounded(re, im, max_gain, max_phase_rad):
    """(re, im) clamped to 1/max_gain <= |G| <= max_gain, |arg G| <= max_phase_rad."""
    magnitude = math.hypot(re, im)
    angle = math.atan2(im, re)
    bounded_magnitude = min(max(magnitude, 1.0 / max_gain), max_gain)
    bounded_angle = min(max(angle, -max_phase_rad), max_phase_rad)
    if bounded_magnitude == magnitude and bounded_angle == angle:
        return re, im
    return bounded_magnitude * math.cos(bounded_angle), bounded_magnitude * math.sin(bounded_angle)


@njit(cache=True)
def _adapt(s, freq_hz, period_s):
    """One bounded step of C toward E = 0, then G = G0 C within its bounds; True when it is held now."""
    if s[STATUS] == HELD:
        return False
    r_re, r_im = s[TARGET], s[TARGET + 1]
    e_re, e_im = s[ERROR], s[ERROR + 1]
    scale = 1.0 / (r_re * r_re + r_im * r_im + _FLOOR_N2)
    q_re = (e_re * r_re + e_im * r_im) * scale  # E / R, regularised
    q_im = (e_im * r_re - e_re * r_im) * scale
    q = math.hypot(q_re, q_im)
    if q > 1.0:  # the rate's bound: C moves by at most mu per tick
        q_re, q_im = q_re / q, q_im / q
    cycles_per_tick = freq_hz * period_s
    s[CYCLES] += cycles_per_tick
    mu = s[RATE] * cycles_per_tick if s[CYCLES] >= SETTLING_CYCLES else 0.0
    s[CORRECTION] += mu * q_re
    s[CORRECTION + 1] += mu * q_im
    g0_re, g0_im = _seed(s, freq_hz)
    c_re, c_im = s[CORRECTION], s[CORRECTION + 1]
    g_re, g_im = _bounded(g0_re * c_re - g0_im * c_im, g0_re * c_im + g0_im * c_re, s[MAX_GAIN], s[MAX_PHASE])
    s[GAIN], s[GAIN + 1] = g_re, g_im
    seed2 = g0_re * g0_re + g0_im * g0_im
    s[CORRECTION] = (g_re * g0_re + g_im * g0_im) / seed2  # C = G / G0: no wind-up against a bound
    s[CORRECTION + 1] = (g_im * g0_re - g_re * g0_im) / seed2
    if mu > 0.0:
        _adapt_harmonics(s, freq_hz, mu, s[MAX_HARMONIC] * math.hypot(r_re, r_im))
    if s[STATUS] == ADAPTING and s[CYCLES] >= SETTLING_CYCLES:
        if q <= s[TOLERANCE]:
            s[STATUS] = CONVERGED
        elif s[CYCLES] > s[MAX_CYCLES]:
            s[STATUS] = HELD
            s[HELD_AT] = s[CYCLES]
            s[HELD_GAIN], s[HELD_GAIN + 1] = g_re, g_im
            return True
    return False


@njit(cache=True)
def _adapt_harmonics(s, freq_hz, mu, bound_n):
    """One step of each cancelled harmonic's D_k toward E_k = 0, through the seed at k f: |D_k| <= ``bound_n``."""
    for i in range(len(HARMONICS)):
        if s[CANCEL + i] == 0.0:
            continue
        b = HARMONIC + i * HARMONIC_SLOTS
        g_re, g_im = _seed(s, HARMONICS[i] * freq_hz)
        e_re, e_im = s[b + H_ERROR], s[b + H_ERROR + 1]
        d_re = s[b + H_CORRECTION] + mu * (g_re * e_re - g_im * e_im)
        d_im = s[b + H_CORRECTION + 1] + mu * (g_re * e_im + g_im * e_re)
        magnitude = math.hypot(d_re, d_im)
        if magnitude > bound_n:
            d_re, d_im = d_re * bound_n / magnitude, d_im * bound_n / magnitude
        s[b + H_CORRECTION], s[b + H_CORRECTION + 1] = d_re, d_im


@njit(cache=True)
def _harmonics(s, error, c, sn, alpha, estimate):
    """The cancelled harmonics' part of the correction, sum w_k Re{D_k e^{jk theta}} (``c``, ``sn``:
    cos and sin of theta); their error estimates updated with ``error`` when ``estimate``, their
    weights blended toward their switches, and a harmonic switched off and faded out cleared."""
    total = 0.0
    c_k, s_k = c, sn
    for i in range(len(HARMONICS)):
        c_k, s_k = c_k * c - s_k * sn, s_k * c + c_k * sn  # cos, sin of k theta
        b = HARMONIC + i * HARMONIC_SLOTS
        on = s[CANCEL + i]
        if on == 0.0 and s[b + H_WEIGHT] == 0.0:
            continue
        if estimate and on > 0.0:
            s[b + H_ERROR_1] += alpha * (2.0 * error * c_k - s[b + H_ERROR_1])
            s[b + H_ERROR_1 + 1] += alpha * (-2.0 * error * s_k - s[b + H_ERROR_1 + 1])
            s[b + H_ERROR] += alpha * (s[b + H_ERROR_1] - s[b + H_ERROR])
            s[b + H_ERROR + 1] += alpha * (s[b + H_ERROR_1 + 1] - s[b + H_ERROR + 1])
        s[b + H_WEIGHT] += s[BLEND] * (on - s[b + H_WEIGHT])
        if on == 0.0 and s[b + H_WEIGHT] < WEIGHT_FLOOR:
            s[b : b + HARMONIC_SLOTS] = 0.0
            continue
        total += s[b + H_WEIGHT] * (s[b + H_CORRECTION] * c_k - s[b + H_CORRECTION + 1] * s_k)
    return total


@njit(cache=True)
def drive(s, target_n, force_n, freq_hz, period_s):
    """(drive_n, held): the reference the loop follows for this tick's ``target_n``, measured
    ``force_n`` and commanded ``freq_hz`` (0: not a sine; the contribution fades out), and True
    in the tick the gain is held for not converging. Off and faded out, the target at once."""
    on = s[ON] > 0.0 and freq_hz > 0.0
    if not on and s[WEIGHT] == 0.0:
        return target_n, False
    f = freq_hz if freq_hz > 0.0 else s[FREQ]  # fading out after a sine: its last frequency
    theta = (s[PHASE] + math.pi * period_s * (s[FREQ] + f)) % (2.0 * math.pi)  # trapezoidal: sweeps too
    s[PHASE] = theta
    s[FREQ] = f
    c, sn = math.cos(theta), math.sin(theta)
    held = False
    error = target_n - force_n
    cycle_alpha = min(freq_hz * period_s, 0.5)  # one one-pole stage of a cycle
    if freq_hz > 0.0:
        s[MEAN_1] += cycle_alpha * (target_n - s[MEAN_1])
        s[MEAN] += cycle_alpha * (s[MEAN_1] - s[MEAN])
        alpha = min(cycle_alpha / HARMONIC_STAGE_CYCLES, 0.5)
        ac = target_n - s[MEAN]
        s[TARGET_1] += alpha * (2.0 * ac * c - s[TARGET_1])
        s[TARGET_1 + 1] += alpha * (-2.0 * ac * sn - s[TARGET_1 + 1])
        s[ERROR_1] += alpha * (2.0 * error * c - s[ERROR_1])
        s[ERROR_1 + 1] += alpha * (-2.0 * error * sn - s[ERROR_1 + 1])
        for i in range(2):
            s[TARGET + i] += alpha * (s[TARGET_1 + i] - s[TARGET + i])
            s[ERROR + i] += alpha * (s[ERROR_1 + i] - s[ERROR + i])
        if on:
            held = _adapt(s, freq_hz, period_s)
    harmonics_n = _harmonics(s, error, c, sn, min(cycle_alpha / CANCEL_STAGE_CYCLES, 0.5), freq_hz > 0.0)
    s[WEIGHT] += s[BLEND] * ((1.0 if on else 0.0) - s[WEIGHT])
    if not on and s[WEIGHT] < WEIGHT_FLOOR:
        _forget(s)
        return target_n, held
    if s[GAIN] == 0.0 and s[GAIN + 1] == 0.0:  # not adapted yet (switched on between sines)
        return target_n, held
    d_re = s[GAIN] - 1.0  # (G - 1) R
    d_im = s[GAIN + 1]
    p_re = d_re * s[TARGET] - d_im * s[TARGET + 1]
    p_im = d_re * s[TARGET + 1] + d_im * s[TARGET]
    return target_n + s[WEIGHT] * (p_re * c - p_im * sn + harmonics_n), held


def report(s: np.ndarray) -> dict:
    """What amplitude-phase control did in ``s`` so far: ``held`` (its gain held for not
    converging), the cycle it held at, and the gain held (or the one now) as amplitude gain
    and phase in degrees (both None without a gain yet)."""
    held = s[HELD_AT] > 0.0
    g = complex(s[HELD_GAIN], s[HELD_GAIN + 1]) if held else complex(s[GAIN], s[GAIN + 1])
    if g == 0:
        return {"held": False, "held_at_cycle": None, "gain": None, "phase_deg": None}
    return {
        "held": bool(held),
        "held_at_cycle": float(s[HELD_AT]) if held else None,
        "gain": abs(g),
        "phase_deg": math.degrees(math.atan2(g.imag, g.real)),
    }


def commanded_hz(profile: Profile, samples: ProfileSamples) -> np.ndarray:
    """The frequency amplitude-phase control follows at each sample (:attr:`ProfileSamples.frequency_hz`);
    all 0 for an open-loop profile and for one with a virtual load (whose reference depends on
    the motion: compensators do not apply to it)."""
    if profile.mode != "force" or profile.virtual_load is not None:
        return np.zeros_like(samples.time_s)
    return np.array(samples.frequency_hz, dtype=np.float64)
