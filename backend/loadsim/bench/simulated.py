"""The simulated bench: the nonlinear plant read through the simulated sensors.

Each ``write`` advances the plant by exactly one nominal control period, whatever the
pacing did, so a real-time run on it reproduces the offline prediction sample for sample.
"""

from __future__ import annotations

import numpy as np

from loadsim.bench.base import BenchIO
from loadsim.physics import plant, sensors
from loadsim.physics.bench import BenchConfig

__all__ = ["SimulatedBench"]


class SimulatedBench(BenchIO):
    """The bench configuration's plant and sensors, with seeded sensor noise."""

    def __init__(self, bench: BenchConfig):
        self.bench = bench
        self._plant = plant.plant_params(bench)
        self._sensors = sensors.sensor_params(bench)
        self._work = plant.new_workspace()
        self._reading = np.empty(sensors.READINGS)
        self._period_s = bench.controller.period_s
        self._substeps = bench.simulation.substeps_per_period
        self.state = plant.initial_state(bench)
        self._safe = True
        # Load the compiled kernels now rather than in the first tick.
        sensors.measure(self.state, self._sensors, self._reading)
        plant.step(self.state.copy(), 0.0, 0.0, 0.0, self._plant, self._period_s, self._substeps, self._work)
        sensors.seed(bench.simulation.seed)

    def configure(self, force_n: float, test_position_mm: float) -> None:
        """Start from the equilibrium that holds ``force_n``, noise reseeded: the same
        initial conditions as an offline prediction."""
        self.state = plant.initial_state(self.bench, force_n, test_position_mm)
        self._safe = False
        sensors.seed(self.bench.simulation.seed)

    def read(self) -> np.ndarray:
        sensors.measure(self.state, self._sensors, self._reading)
        return self._reading

    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        plant.step(
            self.state,
            command_v if valve_enabled and not self._safe else 0.0,
            setpoint_mm,
            setpoint_speed_mm_s,
            self._plant,
            self._period_s,
            self._substeps,
            self._work,
        )

    def safe(self) -> None:
        """Null the model's valve until the next ``configure``."""
        self._safe = True
