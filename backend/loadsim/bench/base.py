"""The interface every bench implements: configure, read, write, make safe.

The worker's cycle is ``readings = bench.read(); command = controller.step(...);
bench.write(command, ...)`` once per control period. A bench never runs the controller and
the controller never touches a bench, so a simulated bench and a real one swap freely.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

__all__ = ["BenchIO"]


class BenchIO(ABC):
    """One bench's sensors and actuators.

    ``read`` returns a reading vector in the layout of :mod:`loadsim.physics.sensors`
    (FORCE, SPOOL, LOAD_POSITION, LOAD_VELOCITY, TEST_POSITION, PRESSURE_A, PRESSURE_B, then
    the plant's truth, NaN but on the simulated bench: READING_SIZE values) in working units; ``inputs_ok`` is False while a digital safety input (the emergency-stop
    chain) is open.
    """

    inputs_ok: bool = True

    @abstractmethod
    def configure(self, force_n: float, test_position_mm: float) -> None:
        """Get ready to hold ``force_n`` with the test article at ``test_position_mm``."""

    @abstractmethod
    def read(self) -> np.ndarray:
        """The sensors now."""

    def read_into(self, out: np.ndarray) -> np.ndarray:
        """:meth:`read` into ``out`` (the caller's reading array, READING_SIZE values); ``out``."""
        out[:] = self.read()
        return out

    @abstractmethod
    def write(self, command_v: float, setpoint_mm: float, setpoint_speed_mm_s: float, valve_enabled: bool) -> None:
        """The valve command and the test article's set-point for the coming period."""

    @abstractmethod
    def safe(self) -> None:
        """Null and disable the valve and hold the test article where it is."""

    def status(self) -> dict:
        """Counters worth reporting (e.g. lost frames)."""
        return {}

    def close(self) -> None:
        """Release the bench (make it safe first)."""
        self.safe()
