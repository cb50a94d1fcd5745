"""The simulated bench: the nonlinear plant read through the simulated sensors.

Each ``write`` advances the plant by exactly one nominal control period, whatever the
pacing did, so a real-time run on it reproduces the offline prediction sample for sample.
The bench's I/O delays apply as in the prediction: ``read`` returns the readings of
``io.measurement_delay_ticks`` periods ago, and a command written reaches the plant
``io.command_delay_ticks`` writes later (``safe`` nulls the valve at once). Read and write are
compiled functions over the bench's :class:`SimulatedIO`, so the worker's compiled tick calls
them directly (:mod:`loadsim.runtime.tick`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from loadsim.bench.base import BenchIO
from loadsim.compiled import njit
from loadsim.physics import delay, plant, sensors
from loadsim.physics.bench import BenchConfig

__all__ = ["SimulatedBench", "SimulatedIO", "copy_state", "read", "write"]


class SimulatedIO(NamedTuple):
    """What the compiled read and write work on; the arrays are the bench's own."""

    state: np.ndarray  # the plant state (see loadsim.physics.plant)
    sensors: sensors.SensorParams
    plant: plant.PlantParams
    work: np.ndarray  # the integrator's workspace
    safe: np.ndarray  # (1,) bool: the valve is nulled until the next configure
    period_s: float
    substeps: int
    command: np.ndarray  # (1,): the command on its way through the command delay line
    command_ring: np.ndarray  # the command delay line (loadsim.physics.delay)
    command_head: np.ndarray
    measurement_ring: np.ndarray  # the measurement delay line
    measurement_head: np.ndarray
    primed: np.ndarray  # (1,) bool: the measurement line holds readings (since the last configure)


@njit(cache=True)
def read(io, reading):
    """The sensors as the controller sees them, ``io.measurement_delay_ticks`` periods old, into
    ``reading``, with the plant's truth of the same instant."""
    sensors.measure(io.state, io.sensors, reading)
    sensors.measure_truth(io.state, io.sensors, reading)
    if not io.primed[0]:
        delay.fill(io.measurement_ring, io.measurement_head, reading)  # as if the plant had stood still
        io.primed[0] = True
    delay.shift(io.measurement_ring, io.measurement_head, reading)


@njit(cache=True)
def write(io, command_v, setpoint_mm, setpoint_speed_mm_s, valve_enabled):
    """Advance the plant one period under the command written ``io.command_delay_ticks`` writes
    ago (0 V while the valve is off; at once 0 V while it is safe)."""
    io.command[0] = command_v if valve_enabled else 0.0
    delay.shift(io.command_ring, io.command_head, io.command)
    applied = 0.0 if io.safe[0] else io.command[0]
    plant.step(io.state, applied, setpoint_mm, setpoint_speed_mm_s, io.plant, io.period_s, io.substeps, io.work)


@njit(cache=True)
def copy_state(src, dst):
    """Copy everything :func:`read` and :func:`write` change from one SimulatedIO into another of the same shapes."""
    dst.state[:] = src.state
    dst.work[:] = src.work
    dst.safe[:] = src.safe
    dst.command[:] = src.command
    dst.command_ring[:] = src.command_ring
    dst.command_head[:] = src.command_head
    dst.measurement_ring[:] = src.measurement_ring
    dst.measurement_head[:] = src.measurement_head
    dst.primed[:] = src.primed


class SimulatedBench(BenchIO):
    """The bench configuration's plant and sensors, with seeded sensor noise."""

    def __init__(self, bench: BenchConfig):
        self.bench = bench
        self.state = plant.initial_state(bench)
        self._reading = np.empty(sensors.READING_SIZE)
        command_line = delay.new_line(bench.io.command_delay_ticks, 1)
        measurement_line = delay.new_line(bench.io.measurement_delay_ticks, sensors.READING_SIZE)
        self.io = SimulatedIO(
            self.state,
            sensors.sensor_params(bench),
            plant.plant_params(bench),
            plant.new_workspace(),
            np.ones(1, dtype=np.bool_),
            bench.controller.period_s,
            bench.simulation.substeps_per_period,
            np.zeros(1),
            *command_line,
            *measurement_line,
            np.zeros(1, dtype=np.bool_),
        )
        # Load the compiled kernels now rather than in the first tick.
        read(self.io, self._reading)
        write(self.io._replace(state=self.state.copy()), 0.0, 0.0, 0.0, False)
        self._rest()
        sensors.seed(bench.simulation.seed)

    def _rest(self) -> None:
        """The delay lines as after a long rest: valve command 0, readings those of the next read."""
        self.io.command[0] = 0.0
        delay.fill(self.io.command_ring, self.io.command_head, self.io.command)
        self.io.primed[0] = False

    def configure(self, force_n: float, test_position_mm: float) -> None:
        """Start from the equilibrium that holds ``force_n``, noise reseeded: the same
        initial conditions as an offline prediction."""
        self.state[:] = plant.initial_state(self.bench, force_n, test_position_mm)
        self.io.safe[0] = False
        self._rest()
        sensors.seed(self.bench.simulation.seed)

    def read(self) -> np.ndarray:
        read(self.io, self._reading)
        return self._reading

    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        write(self.io, float(command_v), float(setpoint_mm), float(setpoint_speed_mm_s), bool(valve_enabled))

    def safe(self) -> None:
        """Null the model's valve until the next ``configure``."""
        self.io.safe[0] = True

    def understudy(self) -> SimulatedIO:
        """A SimulatedIO of the same types on arrays of its own (fill them with :func:`copy_state`),
        its sensors noise-free: its reads draw nothing from the seeded noise generator."""
        quiet = self.io.sensors._replace(force_noise_std_n=0.0, spool_noise_std_v=0.0, pressure_noise_std_mpa=0.0)
        return SimulatedIO(*(x.copy() if isinstance(x, np.ndarray) else x for x in self.io._replace(sensors=quiet)))
