"""A model-validation report's sections: the verdict per check, then for every record its
channels beside the model's replay and its frequency responses (measured, nonlinear model,
linear model) overlaid."""

from __future__ import annotations

import numpy as np

from loadsim.analysis.frf import FrequencyResponse
from loadsim.analysis.validation import Validation, load_pressure_mpa
from loadsim.physics.bench import BenchConfig
from loadsim.reports.page import Fragment, figure, json_block, paragraph, table
from loadsim.storage.traces import minmax_indices

__all__ = ["PLOT_POINTS", "validation_sections"]

#: Points per time plot (each plotted series keeps its minimum and maximum of every bucket).
PLOT_POINTS = 4000


#: One colour per source, the same in every plot.
COLORS = {"measured": "#1f77b4", "model": "#ff7f0e", "nonlinear model": "#ff7f0e", "residual": "#2ca02c", "linear model": "#9467bd"}


def _trace(name: str, x: np.ndarray, y: np.ndarray, color: str | None = None, **extra) -> dict:
    color = color or COLORS[name]
    return {
        "type": "scatter",
        "mode": "lines",
        "name": name,
        "x": np.asarray(x).tolist(),
        "y": np.asarray(y).tolist(),
        "line": {"color": color},
        **extra,
    }


def _series(validation: Validation, bench: BenchConfig, channel: str) -> tuple[np.ndarray, np.ndarray]:
    def values(record):
        return load_pressure_mpa(record, bench) if channel == "load_pressure_mpa" else record.channel(channel)

    return values(validation.record), values(validation.model)


def _time_plot(plot_id: str, validation: Validation, bench: BenchConfig, channel: str, unit: str) -> str:
    measured, model = _series(validation, bench, channel)
    index = minmax_indices(np.column_stack([measured, model, measured - model]), PLOT_POINTS)
    t = validation.record.time_s[index]
    traces = [
        _trace("measured", t, measured[index]),
        _trace("model", t, model[index]),
        _trace("residual", t, (measured - model)[index], yaxis="y2"),
    ]
    layout = {
        "margin": {"l": 70, "r": 20, "t": 20, "b": 50},
        "xaxis": {"title": {"text": "time (s)"}, "anchor": "y2"},
        "yaxis": {"title": {"text": f"{channel} ({unit})"}, "domain": [0.4, 1.0]},
        "yaxis2": {"title": {"text": f"residual ({unit})"}, "domain": [0.0, 0.3]},
        "legend": {"orientation": "h", "y": -0.2},
    }
    return figure(plot_id, traces, layout)


def _frf_plot(plot_id: str, responses: list[tuple[str, FrequencyResponse]]) -> str:
    traces = []
    for name, response in responses:
        traces.append(_trace(f"{name} gain", response.freq_hz, response.gain_db, color=COLORS[name]))
        traces.append(
            _trace(
                f"{name} phase",
                response.freq_hz,
                response.phase_deg,
                color=COLORS[name],
                yaxis="y2",
                line={"dash": "dot", "color": COLORS[name]},
            )
        )
    layout = {
        "margin": {"l": 70, "r": 70, "t": 20, "b": 50},
        "xaxis": {"title": {"text": "frequency (Hz)"}, "type": "log"},
        "yaxis": {"title": {"text": "gain (dB)"}},
        "yaxis2": {"title": {"text": "phase (deg)"}, "overlaying": "y", "side": "right"},
        "legend": {"orientation": "h", "y": -0.2},
    }
    return figure(plot_id, traces, layout)


def validation_sections(bench: BenchConfig, validations: list[Validation]) -> list[Fragment]:
    """The report's sections for the records validated against ``bench``."""
    passed = all(v.passed for v in validations)
    rows = [
        (
            v.name,
            v.mode,
            c.band.channel,
            c.band.statistic,
            c.value,
            c.band.limit,
            c.band.unit,
            "PASS" if c.passed else "FAIL",
            c.band.source,
        )
        for v in validations
        for c in v.checks
    ]
    sections = [
        Fragment(
            "Verdict",
            paragraph(
                f"{'PASS' if passed else 'FAIL'}: {sum(v.passed for v in validations)} of {len(validations)} records within their bands."
            )
            + table(rows, header=("record", "loop", "channel", "statistic", "residual", "limit", "unit", "result", "band")),
        ),
        Fragment(
            "Model",
            paragraph(
                f"{bench.name}, replayed without sensor noise from each record's reference (closed loop) or valve command (open loop) and measured test-article motion."
            )
            + json_block(bench.model_dump(mode="json"), "Bench configuration (JSON)"),
        ),
    ]
    for i, v in enumerate(validations):
        html = "".join(_time_plot(f"record-{i}-{c.band.channel}", v, bench, c.band.channel, c.band.unit) for c in v.checks)
        responses = [
            (name, r)
            for name, r in (("measured", v.measured_frf), ("nonlinear model", v.model_frf), ("linear model", v.linear_frf))
            if r is not None
        ]
        what = f"{v.frf_channels[1]} over {v.frf_channels[0]}"
        html += _frf_plot(f"record-{i}-frf", responses) if responses else paragraph("The record sweeps no band: no frequency response.")
        if responses:
            html += paragraph(f"Frequency response: {what}.")
        sections.append(Fragment(f"{v.name} ({v.mode} loop): {'PASS' if v.passed else 'FAIL'}", html))
    return sections
