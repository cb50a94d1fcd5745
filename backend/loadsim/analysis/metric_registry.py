"""The metric registry: every figure a run's metrics can hold, with its unit and description.

Criteria, reports, exports and the page read it (``GET /api/v1/metrics``); a feature that adds
a metric adds a row here and computes it in :func:`loadsim.analysis.metrics.run_metrics`.
Kept free of numerical imports so that reading it is cheap.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["METRICS", "VIRTUAL_LOAD_METRICS", "Metric", "metric"]


class Metric(BaseModel):
    """One figure of a run's metrics."""

    model_config = ConfigDict(frozen=True)

    name: str = Field(description="the key in a run's metrics")
    unit: str = Field(description="its unit ('' for fractions and counts)")
    description: str
    criterion: bool = Field(True, description="whether a plan criterion may grade a run by it")
    at_hz: bool = Field(False, description="measured at frequencies: the value maps each frequency (Hz, as text) to a number")


#: Every metric a run can have, in the order reports list them.
METRICS: tuple[Metric, ...] = (
    Metric(name="rms_error_n", unit="N", description="RMS of reference minus force (closed-loop runs)"),
    Metric(name="max_abs_error_n", unit="N", description="largest |reference - force| (closed-loop runs)"),
    Metric(
        name="rms_error_true_n",
        unit="N",
        description="RMS of reference minus the noise-free force (closed-loop runs on the simulated bench, whose records carry it)",
    ),
    Metric(name="saturated_fraction", unit="", description="fraction of ticks with the valve command at its limit"),
    Metric(name="peak_force_n", unit="N", description="largest |force|"),
    Metric(name="duration_s", unit="s", description="recorded duration"),
    Metric(name="samples", unit="", description="recorded ticks"),
    Metric(
        name="dual_ten_magnitude_hz",
        unit="Hz",
        description="frequency, from the low end, where the tracking gain first leaves +-1 dB (sweeps)",
    ),
    Metric(
        name="dual_ten_phase_hz",
        unit="Hz",
        description="frequency, from the low end, where the tracking phase first leaves +-10 deg (sweeps)",
    ),
    Metric(name="dual_ten_bandwidth_hz", unit="Hz", description="the lesser of the two dual-ten frequencies (sweeps)"),
    Metric(name="gain_db_at_hz", unit="dB", description="tracking gain at the run's response frequencies (sweeps)", at_hz=True),
    Metric(name="phase_deg_at_hz", unit="deg", description="tracking phase at the run's response frequencies (sweeps)", at_hz=True),
    Metric(
        name="feasibility_margin",
        unit="",
        description="least margin of the profile's feasibility check, a fraction of the valve's limit speed (campaigns' predictions)",
    ),
    Metric(
        name="rendered_stiffness_n_per_mm",
        unit="N/mm",
        description="magnitude of the rendered dynamic stiffness: first harmonic of force over the test article's "
        "displacement toward the load actuator at its motion's frequency (virtual loads, single-frequency motion)",
    ),
    Metric(
        name="rendered_phase_deg",
        unit="deg",
        description="phase of the rendered dynamic stiffness (virtual loads, single-frequency motion)",
    ),
    Metric(
        name="rendered_dual_ten_gain_hz",
        unit="Hz",
        description="frequency, from the low end, where the rendered impedance first leaves +-1 dB of the commanded one "
        "(a virtual spring-damper-mass against a sweep of the test article)",
    ),
    Metric(
        name="rendered_dual_ten_phase_hz",
        unit="Hz",
        description="frequency, from the low end, where the rendered impedance's phase first leaves +-10 deg of the commanded one "
        "(a virtual spring-damper-mass against a sweep of the test article)",
    ),
    Metric(
        name="virtual_load_error_rms_n",
        unit="N",
        description="RMS of force minus the reference with the load model evaluated on the article's recorded motion, steady part, "
        "on the noise-free channels where the record has them (the simulated bench), else the measured ones (virtual loads)",
    ),
    Metric(
        name="virtual_load_error_on_truth",
        unit="",
        description="whether virtual_load_error_rms_n was judged on the noise-free channels (force_true_n, test_position_true_mm, "
        "test_velocity_true_mm_s: a simulated bench) rather than the measured ones (a real bench, whose truth is NaN)",
        criterion=False,
    ),
)
_BY_NAME = {m.name: m for m in METRICS}
#: The metrics measured of a virtual-load run, in the registry's order.
VIRTUAL_LOAD_METRICS: tuple[str, ...] = (
    "rendered_stiffness_n_per_mm",
    "rendered_phase_deg",
    "rendered_dual_ten_gain_hz",
    "rendered_dual_ten_phase_hz",
    "virtual_load_error_rms_n",
    "virtual_load_error_on_truth",
)


def metric(name: str) -> Metric:
    """The registry's entry for a metrics key; KeyError naming the known ones."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown metric {name!r}; metrics are {', '.join(_BY_NAME)}") from None
