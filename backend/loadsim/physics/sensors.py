"""Simulated sensors: what the simulated bench reads from the plant, as the real one would.

Force transducer and pressure transducers with Gaussian noise and ADC resolution, the
spool's LVDT with noise, quantised encoders on the load piston and the test article.
Compiled, seeded through :func:`seed` for reproducible records.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from loadsim.compiled import njit
from loadsim.physics.bench import BenchConfig
from loadsim.physics.plant import P_A, P_B, V_P, X_D, X_P, X_V

__all__ = [
    "SensorParams",
    "sensor_params",
    "seed",
    "measure",
    "READINGS",
    "FORCE",
    "SPOOL",
    "LOAD_POSITION",
    "LOAD_VELOCITY",
    "TEST_POSITION",
    "PRESSURE_A",
    "PRESSURE_B",
]

# Layout of a reading vector.
FORCE, SPOOL, LOAD_POSITION, LOAD_VELOCITY, TEST_POSITION, PRESSURE_A, PRESSURE_B = range(7)
READINGS = 7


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


@njit(cache=True, inline="always")
def _adc(value, noise_std, lsb, span):
    noisy = value + noise_std * np.random.standard_normal() if noise_std > 0.0 else value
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
