"""The linear model's force tracking: recorded force over reference with the bench's designed controller,

    T(s) = (K_p + K_ff s / (T_LP s + 1)) G(s) / (1 + K_p G(s)),   G(s) = G_FU(s) e^{-s T_io},

in extension at the critical point and in continuous time (the thesis's design view), with the
I/O path's delay T_io (command and measurement: the record holds the readings the controller
used), evaluated with numpy alone (no python-control)."""

from __future__ import annotations

import numpy as np

from loadsim.controller.design import closed_loop_response
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig

__all__ = ["linear_tracking"]


def linear_tracking(bench: BenchConfig, freq_hz: np.ndarray) -> np.ndarray:
    """T(j 2 pi f) at ``freq_hz`` (complex, N per N; 1 at 0 Hz, where the integrating loop tracks
    exactly). ConfigError for a free piston (no force loop)."""
    if not bench.spring.coupled:
        raise ConfigError("spring.coupled is false: a free piston has no force loop")
    return closed_loop_response(bench, freq_hz)
