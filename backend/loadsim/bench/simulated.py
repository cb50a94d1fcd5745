"""The simulated bench: the nonlinear plant read through the simulated sensors.

Each ``write`` advances the plant by exactly one nominal control period, whatever the
pacing did, so a real-time run on it reproduces the offline prediction sample for sample.
The bench's I/O delays apply as in the prediction: ``read`` returns the readings of
``io.measurement_delay_ticks`` periods ago, and a command written reaches the plant
``io.command_delay_ticks`` writes later (``safe`` nulls the valve at once).
"""

from __future__ import annotations

import numpy as np

from loadsim.bench.base import BenchIO
from loadsim.physics import delay, plant, sensors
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
        self._command = np.zeros(1)
        self._command_line = delay.new_line(bench.io.command_delay_ticks, 1)
        self._measurement_line = delay.new_line(bench.io.measurement_delay_ticks, sensors.READINGS)
        self._primed = False
        self._period_s = bench.controller.period_s
        self._substeps = bench.simulation.substeps_per_period
        self.state = plant.initial_state(bench)
        self._safe = True
        # Load the compiled kernels now rather than in the first tick.
        sensors.measure(self.state, self._sensors, self._reading)
        plant.step(self.state.copy(), 0.0, 0.0, 0.0, self._plant, self._period_s, self._substeps, self._work)
        delay.shift(*self._command_line, self._command)
        self._rest()
        sensors.seed(bench.simulation.seed)

    def _rest(self) -> None:
        """The delay lines as after a long rest: valve command 0, readings those of the next read."""
        self._command[0] = 0.0
        delay.fill(*self._command_line, self._command)
        self._primed = False

    def configure(self, force_n: float, test_position_mm: float) -> None:
        """Start from the equilibrium that holds ``force_n``, noise reseeded: the same
        initial conditions as an offline prediction."""
        self.state = plant.initial_state(self.bench, force_n, test_position_mm)
        self._safe = False
        self._rest()
        sensors.seed(self.bench.simulation.seed)

    def read(self) -> np.ndarray:
        sensors.measure(self.state, self._sensors, self._reading)
        if not self._primed:
            delay.fill(*self._measurement_line, self._reading)
            self._primed = True
        delay.shift(*self._measurement_line, self._reading)
        return self._reading

    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        self._command[0] = command_v if valve_enabled else 0.0
        delay.shift(*self._command_line, self._command)
        plant.step(
            self.state,
            0.0 if self._safe else self._command[0],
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
