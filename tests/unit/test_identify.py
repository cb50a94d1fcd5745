"""Checks of the friction identification (thesis 3.2) on records made by the plant simulator.

The free-piston bench takes a 1 Hz valve sine for 5 s; a record row k holds the state at the
start of period k (``states[:-1]``) and the command over it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from loadsim.analysis.identify import identify_friction
from loadsim.analysis.records import Record
from loadsim.channels import SIGNALS, column
from loadsim.errors import ConfigError
from loadsim.physics import plant
from loadsim.physics.bench import BenchConfig, load_bench

BENCHES = Path(__file__).resolve().parents[2] / "profiles" / "benches"
FREE_PISTON = BENCHES / "metu-2014-free-piston.yaml"
FRICTION_3 = ["cylinder.viscous_friction_n_s_per_mm=3"]
DURATION_S = 5.0


def _record(bench: BenchConfig, command_v: float, start_mm: float = -60.0, pressure_noise_mpa: float = 0.0) -> Record:
    """An open-loop run: ``command_v`` amplitude 1 Hz sine from piston position ``start_mm``."""
    period_s = bench.controller.period_s
    t_s = np.arange(int(round(DURATION_S / period_s))) * period_s
    command = command_v * np.sin(2 * np.pi * 1.0 * t_s)
    x0 = plant.initial_state(bench)
    x0[plant.X_P] = start_mm
    states = plant.simulate_open_loop(bench, command, x0=x0)[:-1]
    samples = np.zeros((states.shape[0], len(SIGNALS)))
    samples[:, column("force_ref_n")] = command
    samples[:, column("command_v")] = command
    for name, index in (
        ("spool_v", plant.X_V),
        ("pressure_a_mpa", plant.P_A),
        ("pressure_b_mpa", plant.P_B),
        ("load_position_mm", plant.X_P),
        ("load_velocity_mm_s", plant.V_P),
    ):
        samples[:, column(name)] = states[:, index]
    rng = np.random.default_rng(7)
    for name in ("pressure_a_mpa", "pressure_b_mpa"):
        samples[:, column(name)] += rng.normal(0.0, pressure_noise_mpa, states.shape[0])
    return Record(period_s, samples.astype(np.float32))


def _with(record: Record, name: str, values) -> Record:
    samples = record.samples.copy()
    samples[:, column(name)] = values
    return Record(record.period_s, samples)


@pytest.mark.parametrize("overrides", [[], FRICTION_3], ids=["6.5", "3"])
@pytest.mark.parametrize("command_v", [3.0, 5.0])
def test_identifies_the_bench_friction(overrides, command_v):
    """b comes back within 3 % of the bench's value (6.5, or 3 by override), at 3 V and 5 V."""
    bench = load_bench(FREE_PISTON, overrides)
    result = identify_friction(_record(bench, command_v), bench)
    assert result["viscous_friction_n_s_per_mm"] == pytest.approx(bench.cylinder.viscous_friction_n_s_per_mm, rel=0.03)
    assert result["r_squared"] > 0.99
    assert result["rms_residual_n"] < 5.0
    assert result["samples"] > 0.99 * DURATION_S / bench.controller.period_s
    assert result["rms_speed_mm_s"] > 30.0


@pytest.mark.parametrize("overrides", [[], FRICTION_3], ids=["6.5", "3"])
def test_identifies_friction_through_pressure_noise(overrides):
    """With 0.02 MPa sensor noise on each pressure b is within 10 %; the residual is the noise force."""
    bench = load_bench(FREE_PISTON, overrides)
    result = identify_friction(_record(bench, 3.0, pressure_noise_mpa=0.02), bench)
    assert result["viscous_friction_n_s_per_mm"] == pytest.approx(bench.cylinder.viscous_friction_n_s_per_mm, rel=0.10)
    noise_n = 0.02 * np.hypot(bench.area_a_mm2, bench.area_b_mm2)
    assert result["rms_residual_n"] == pytest.approx(noise_n, rel=0.1)
    assert result["viscous_friction_std_error_n_s_per_mm"] < 0.05


def test_end_stop_contact_is_left_out():
    """A 5 V run from +60 mm drifts into the extension stop; rows near it are excluded, b stays right."""
    bench = load_bench(FREE_PISTON)
    record = _record(bench, 5.0, start_mm=60.0)
    position_mm = record.channel("load_position_mm")
    assert position_mm.max() > bench.half_stroke_mm
    result = identify_friction(record, bench)
    near_stop = np.count_nonzero(np.abs(position_mm) > bench.half_stroke_mm - 2.0)
    assert result["samples"] <= len(record) - near_stop
    assert result["viscous_friction_n_s_per_mm"] == pytest.approx(6.5, rel=0.03)
    assert result["rms_residual_n"] < 5.0


def test_nan_rows_are_left_out():
    """Rows with a NaN (a dropped sample) are skipped, and the derivative around them too."""
    bench = load_bench(FREE_PISTON)
    record = _record(bench, 3.0)
    speed = record.channel("load_velocity_mm_s")
    speed[1000:1010] = np.nan
    pressure = record.channel("pressure_a_mpa")
    pressure[3000] = np.nan
    record = _with(_with(record, "load_velocity_mm_s", speed), "pressure_a_mpa", pressure)
    result = identify_friction(record, bench)
    assert result["samples"] < len(record) - 11 - 20
    assert result["viscous_friction_n_s_per_mm"] == pytest.approx(6.5, rel=0.03)


def test_inertia_is_subtracted():
    """With a 30 kg piston the inertia force (in quadrature with the speed) leaves b alone but would
    dominate the residual; subtracted, the residual stays far below it."""
    bench = load_bench(FREE_PISTON, ["cylinder.moving_mass_kg=30"])
    record = _record(bench, 3.0)
    result = identify_friction(record, bench)
    assert result["viscous_friction_n_s_per_mm"] == pytest.approx(6.5, rel=0.03)
    accel_mm_s2 = np.gradient(record.channel("load_velocity_mm_s"), record.period_s)
    inertia_rms_n = bench.moving_mass_t * np.sqrt(np.mean(accel_mm_s2**2))
    assert inertia_rms_n > 5.0
    assert result["rms_residual_n"] < 0.1 * inertia_rms_n


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda r, b: _with(r, "pressure_a_mpa", np.nan), "no pressure_a_mpa"),
        (lambda r, b: _with(r, "pressure_b_mpa", np.nan), "no pressure_b_mpa"),
        (lambda r, b: _with(r, "load_velocity_mm_s", np.nan), "no load_velocity_mm_s"),
        (lambda r, b: _with(r, "load_position_mm", np.nan), "no load_position_mm"),
        (lambda r, b: _with(r, "load_position_mm", b.half_stroke_mm), "usable samples"),
        (lambda r, b: Record(r.period_s, r.samples[:150]), "usable samples"),
        (lambda r, b: _with(r, "load_velocity_mm_s", 0.0), "barely moves"),
    ],
)
def test_refusals(change, match):
    """Records that cannot identify friction raise ConfigError with a one-line reason."""
    bench = load_bench(FREE_PISTON)
    with pytest.raises(ConfigError, match=match):
        identify_friction(change(_record(bench, 3.0), bench), bench)


def test_missing_force_is_zero_only_on_a_free_piston():
    """A record without force_n identifies on the free piston but not on a coupled-spring bench."""
    free = load_bench(FREE_PISTON)
    record = _with(_record(free, 3.0), "force_n", np.nan)
    assert identify_friction(record, free)["viscous_friction_n_s_per_mm"] == pytest.approx(6.5, rel=0.03)
    coupled = load_bench(BENCHES / "metu-2014.yaml")
    with pytest.raises(ConfigError, match="no force_n"):
        identify_friction(record, coupled)
