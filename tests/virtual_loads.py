"""Inputs the virtual-load tests share: a test-article motion and hinge tables that exercise
interpolation, a schedule, the table's ends and the clamp."""

from __future__ import annotations

import socket

import numpy as np

from loadsim.profiles import HingeTable

PERIOD_S = 0.001

#: Three hinge tables: one row with a negative slope, a schedule of three rows, flat beyond its ends and clamped.
TABLES = (
    HingeTable(position_mm=[-8, -2, 0, 2, 5, 8], force_n=[[-900, -400, 0, 400, 280, 700]], rate_n_s_per_mm=2, max_force_n=5000),
    HingeTable(
        position_mm=[-6, 0, 3, 6],
        force_n=[[-300, 0, 200, 100], [-900, 0, 600, 300], [-450, 0, 300, 150]],
        schedule_time_s=[0.5, 2.0, 3.5],
        max_force_n=5000,
    ),
    HingeTable(position_mm=[-1, 1], force_n=[[-2000, 2000]], max_force_n=1200),
)


def motion() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, x, v, a) over 4 s: a test-article position starting at 3 mm that reverses and shrinks."""
    t = np.arange(4000) * PERIOD_S
    x = 3.0 + 4.0 * np.sin(2 * np.pi * 1.3 * t) * np.exp(-0.3 * t)
    v = np.gradient(x, PERIOD_S)
    return t, x, v, np.gradient(v, PERIOD_S)


def fmu_profile(path, duration_s: float = 3.0, nan_after_s: float = -1.0, stiffness_n_per_mm: float = 300.0) -> dict:
    """A profile whose virtual load is the example spring-damper FMU at ``path`` against a
    5 mm, 2 Hz test-article sine; ``nan_after_s`` >= 0 makes the FMU return NaN after that time."""
    return {
        "name": "FMU spring",
        "mode": "force",
        "fade_in_s": 0.5,
        "fade_out_s": 0.5,
        "reference": [{"type": "hold", "duration_s": duration_s, "value": 0}],
        "test_article": [{"type": "sine", "duration_s": duration_s, "amplitude": 5, "freq_hz": 2}],
        "virtual_load": {
            "model": "fmu",
            "path": str(path),
            "inputs": {"position_mm": "x_mm", "velocity_mm_s": "v_mm_s", "time_s": "t_s"},
            "outputs": {"force_n": "F_n"},
            "parameters": {"k_n_per_mm": stiffness_n_per_mm, "nan_after_s": nan_after_s},
            "max_force_n": 5000,
        },
    }


def stream_profile(port: int, duration_s: float = 3.0, stale_after_s: float = 0.2, **load) -> dict:
    """A profile whose virtual load streams in on UDP ``port`` (its force, unless ``load`` says
    otherwise) against a 5 mm, 2 Hz test-article sine."""
    body = fmu_profile("unused.fmu", duration_s)
    body["name"] = "stream load"
    body["virtual_load"] = {"model": "stream", "port": port, "stale_after_s": stale_after_s, "max_force_n": 5000, **load}
    return body


def free_udp_port() -> int:
    """A UDP port free on loopback now (for a stream load and its sender)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]
