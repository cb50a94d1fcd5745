"""The linear model's force tracking: recorded force over reference with the bench's designed controller,

    T(s) = (K_p + K_ff s / (T_LP s + 1)) G(s) / (1 + K_p G(s)),   G(s) = G_FU(s) e^{-s T_io},

in extension at the critical point and in continuous time (the thesis's design view), with the
I/O path's delay T_io (command and measurement: the record holds the readings the controller
used), evaluated with numpy alone (no python-control)."""

from __future__ import annotations

import numpy as np

from loadsim.controller.design import design_controller
from loadsim.errors import ConfigError
from loadsim.physics.bench import BenchConfig
from loadsim.physics.linear import linearise

__all__ = ["linear_tracking"]


def linear_tracking(bench: BenchConfig, freq_hz: np.ndarray) -> np.ndarray:
    """T(j 2 pi f) at ``freq_hz`` (complex, N per N; 1 at 0 Hz, where the integrating loop tracks
    exactly). ConfigError for a free piston (no force loop)."""
    if not bench.spring.coupled:
        raise ConfigError("spring.coupled is false: a free piston has no force loop")
    model = linearise(bench, "extension")
    params = design_controller(bench, False)
    freq_hz = np.asarray(freq_hz, dtype=np.float64)
    s = 2j * np.pi * np.where(freq_hz == 0.0, 1.0, freq_hz)
    plant = model.g_fu_at(s) * np.exp(-s * bench.io_delay_s)
    feedforward = params.reference_gain_extension_v_s_per_n * s / (bench.controller.reference_ff.filter_time_s * s + 1.0)
    return np.where(freq_hz == 0.0, 1.0, (params.kp_v_per_n + feedforward) * plant / (1.0 + params.kp_v_per_n * plant))
