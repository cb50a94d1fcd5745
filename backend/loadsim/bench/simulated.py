"""The simulated bench: the nonlinear plant read through the simulated sensors.

Each ``write`` advances the plant by exactly one nominal control period, whatever the
pacing did, so a real-time run on it reproduces the offline prediction sample for sample.
Read and write are compiled functions over the bench's :class:`SimulatedIO`, so the
worker's compiled tick calls them directly (:mod:`loadsim.runtime.tick`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from loadsim.bench.base import BenchIO
from loadsim.compiled import njit
from loadsim.physics import plant, sensors
from loadsim.physics.bench import BenchConfig

__all__ = ["SimulatedBench", "SimulatedIO", "read", "write"]


class SimulatedIO(NamedTuple):
    """What the compiled read and write work on; the arrays are the bench's own."""

    state: np.ndarray  # the plant state (see loadsim.physics.plant)
    sensors: sensors.SensorParams
    plant: plant.PlantParams
    work: np.ndarray  # the integrator's workspace
    safe: np.ndarray  # (1,) bool: the valve is nulled until the next configure
    period_s: float
    substeps: int


@njit(cache=True)
def read(io, reading):
    """The sensors now, into ``reading``."""
    sensors.measure(io.state, io.sensors, reading)


@njit(cache=True)
def write(io, command_v, setpoint_mm, setpoint_speed_mm_s, valve_enabled):
    """Advance the plant one period under this command (0 V while the valve is off or safe)."""
    command_v = command_v if valve_enabled and not io.safe[0] else 0.0
    plant.step(io.state, command_v, setpoint_mm, setpoint_speed_mm_s, io.plant, io.period_s, io.substeps, io.work)


class SimulatedBench(BenchIO):
    """The bench configuration's plant and sensors, with seeded sensor noise."""

    def __init__(self, bench: BenchConfig):
        self.bench = bench
        self.state = plant.initial_state(bench)
        self._reading = np.empty(sensors.READINGS)
        self.io = SimulatedIO(
            self.state,
            sensors.sensor_params(bench),
            plant.plant_params(bench),
            plant.new_workspace(),
            np.ones(1, dtype=np.bool_),
            bench.controller.period_s,
            bench.simulation.substeps_per_period,
        )
        # Load the compiled kernels now rather than in the first tick.
        read(self.io, self._reading)
        write(self.io._replace(state=self.state.copy()), 0.0, 0.0, 0.0, False)
        sensors.seed(bench.simulation.seed)

    def configure(self, force_n: float, test_position_mm: float) -> None:
        """Start from the equilibrium that holds ``force_n``, noise reseeded: the same
        initial conditions as an offline prediction."""
        self.state[:] = plant.initial_state(self.bench, force_n, test_position_mm)
        self.io.safe[0] = False
        sensors.seed(self.bench.simulation.seed)

    def read(self) -> np.ndarray:
        read(self.io, self._reading)
        return self._reading

    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        write(self.io, float(command_v), float(setpoint_mm), float(setpoint_speed_mm_s), bool(valve_enabled))

    def safe(self) -> None:
        """Null the model's valve until the next ``configure``."""
        self.io.safe[0] = True
