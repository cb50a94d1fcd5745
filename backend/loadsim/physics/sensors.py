"""Simulated sensors: what the simulated bench reads from the plant, as the real one would.

Force transducer and pressure transducers with Gaussian noise and ADC resolution, the
spool's LVDT with noise, quantised encoders on the load piston and the test article.
Compiled, seeded through :func:`seed` for reproducible records. A reading vector holds the
:data:`READINGS` sensor values, then the plant's noise-free truth (:func:`measure_truth`; NaN
from a real bench), :data:`READING_SIZE` values in all. The noise is drawn by a
ziggurat (Marsaglia and Tsang 2000, 128 layers) over numba's seeded uniform generator: one
uniform per sample almost always, a quarter of the cost of numba's own normal generator.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from loadsim.compiled import njit
from loadsim.physics.bench import BenchConfig
from loadsim.physics.plant import P_A, P_B, V_D, V_P, X_D, X_P, X_V

__all__ = [
    "SensorParams",
    "sensor_params",
    "seed",
    "standard_normal",
    "measure",
    "measure_truth",
    "READINGS",
    "READING_SIZE",
    "FORCE_TRUE",
    "TEST_POSITION_TRUE",
    "TEST_VELOCITY_TRUE",
    "FORCE",
    "SPOOL",
    "LOAD_POSITION",
    "LOAD_VELOCITY",
    "TEST_POSITION",
    "PRESSURE_A",
    "PRESSURE_B",
]

# Layout of a reading vector: the sensors ...
FORCE, SPOOL, LOAD_POSITION, LOAD_VELOCITY, TEST_POSITION, PRESSURE_A, PRESSURE_B = range(7)
READINGS = 7
# ... then the simulated plant's truth at the same instant.
FORCE_TRUE, TEST_POSITION_TRUE, TEST_VELOCITY_TRUE = range(READINGS, READINGS + 3)
READING_SIZE = READINGS + 3


class SensorParams(NamedTuple):
    spring_n_per_mm: float
    force_noise_std_n: float
    force_lsb_n: float
    force_range_n: float
    pressure_noise_std_mpa: float
    pressure_lsb_mpa: float
    pressure_range_mpa: float
    spool_noise_std_v: float
    spool_lsb_v: float
    spool_range_v: float
    load_lsb_mm: float
    test_lsb_mm: float


def sensor_params(bench: BenchConfig) -> SensorParams:
    """The sensor model of a bench: analog inputs span +-range over 2^adc_bits codes."""
    s = bench.sensors
    codes = 2.0**s.adc_bits
    spool_range_v = bench.valve.max_command_v * 1.1
    return SensorParams(
        spring_n_per_mm=bench.spring_stiffness_n_per_mm,
        force_noise_std_n=s.force_noise_std_n,
        force_lsb_n=2 * s.force_range_n / codes,
        force_range_n=s.force_range_n,
        pressure_noise_std_mpa=s.pressure_noise_std_mpa,
        pressure_lsb_mpa=2 * s.pressure_range_mpa / codes,
        pressure_range_mpa=s.pressure_range_mpa,
        spool_noise_std_v=s.spool_noise_std_v,
        spool_lsb_v=2 * spool_range_v / codes,
        spool_range_v=spool_range_v,
        load_lsb_mm=s.load_encoder_resolution_mm,
        test_lsb_mm=s.test_encoder_resolution_mm,
    )


@njit(cache=True)
def seed(value):
    """Seed the compiled noise generator."""
    np.random.seed(value)


# The ziggurat of the standard normal density f(x) = exp(-x^2/2): 128 layers of equal area
# _V, the base layer reaching to _R with the tail beyond; _X[i] is layer i's right edge.
_LAYERS = 128
_R = 3.442619855899
_V = 9.91256303526217e-3


def _ziggurat_edges() -> np.ndarray:
    x = np.empty(_LAYERS + 1)
    x[0] = _V / math.exp(-0.5 * _R * _R)
    x[1] = _R
    for i in range(1, _LAYERS - 1):
        x[i + 1] = math.sqrt(-2.0 * math.log(_V / x[i] + math.exp(-0.5 * x[i] * x[i])))
    x[_LAYERS] = 0.0
    return x


_X = _ziggurat_edges()
_F = np.exp(-0.5 * _X * _X)
_INNER = _X[1:] / _X[:-1]  # below this fraction of its edge a layer's point lies under the curve


@njit(cache=True)
def standard_normal():
    """One standard normal sample from the seeded generator.

    The top 8 bits of a uniform pick the layer (7) and the sign (1); its other 45 bits are
    the point's place along the layer.
    """
    while True:
        scaled = np.random.random() * 2.0 * _LAYERS
        bits = int(scaled)
        fraction = scaled - bits
        i = bits >> 1
        sign = 2.0 * (bits & 1) - 1.0
        if fraction < _INNER[i]:
            return sign * fraction * _X[i]
        if i == 0:  # the tail beyond _R
            while True:
                a = -math.log(1.0 - np.random.random()) / _R
                b = -math.log(1.0 - np.random.random())
                if 2.0 * b > a * a:
                    return sign * (_R + a)
        z = fraction * _X[i]
        if _F[i] + np.random.random() * (_F[i + 1] - _F[i]) < math.exp(-0.5 * z * z):
            return sign * z


@njit(cache=True, inline="always")
def _adc(value, noise_std, lsb, span):
    noisy = value + noise_std * standard_normal() if noise_std > 0.0 else value
    return min(max(np.round(noisy / lsb) * lsb, -span), span)


@njit(cache=True)
def measure(x, sp, out):
    """Write one reading of plant state ``x`` into ``out`` (layout: FORCE ... PRESSURE_B)."""
    out[FORCE] = _adc(sp.spring_n_per_mm * (x[X_P] - x[X_D]), sp.force_noise_std_n, sp.force_lsb_n, sp.force_range_n)
    out[SPOOL] = _adc(x[X_V], sp.spool_noise_std_v, sp.spool_lsb_v, sp.spool_range_v)
    out[LOAD_POSITION] = np.round(x[X_P] / sp.load_lsb_mm) * sp.load_lsb_mm
    out[LOAD_VELOCITY] = x[V_P]
    out[TEST_POSITION] = np.round(x[X_D] / sp.test_lsb_mm) * sp.test_lsb_mm
    out[PRESSURE_A] = _adc(x[P_A], sp.pressure_noise_std_mpa, sp.pressure_lsb_mpa, sp.pressure_range_mpa)
    out[PRESSURE_B] = _adc(x[P_B], sp.pressure_noise_std_mpa, sp.pressure_lsb_mpa, sp.pressure_range_mpa)


@njit(cache=True)
def measure_truth(x, sp, out):
    """Write plant state ``x``'s noise-free force, test-article position and speed into ``out``
    (FORCE_TRUE ... TEST_VELOCITY_TRUE)."""
    out[FORCE_TRUE] = sp.spring_n_per_mm * (x[X_P] - x[X_D])
    out[TEST_POSITION_TRUE] = x[X_D]
    out[TEST_VELOCITY_TRUE] = x[V_D]
