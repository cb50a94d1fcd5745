"""The thesis's chapter-5 experiments predicted on a bench, beside the figures the thesis measured
(Akova 2014, sections 5.1-5.3): the comparison page ``docs/thesis-comparison.md``.

Each quantity is measured from a prediction of the shipped thesis profile, with the controller
paths the experiment had (F_d off in the first 5.1 run, F_u off in the first 5.2 run):

- disturbance errors: the largest force error over the cycle of the test article's 5 mm chirp
  nearest the frequency, sensor noise included, as the thesis reads them off Figures 5-2 and 5-5;
- tracking: gain and phase of the force FRF against the reference (Figures 5-11, 5-14), and
  where the phase first leaves 10 degrees;
- the 3 kN, 5 Hz sine: gain and phase of the force's first harmonic over the reference's over
  the steady part (the thesis's Fourier analysis of Figure 5-16), and the article's peak speed
  (Figure 5-17).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from loadsim.analysis.frf import estimate_frf
from loadsim.analysis.harmonics import first_harmonic
from loadsim.analysis.metrics import steady_part
from loadsim.analysis.predict import predict
from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.profiles import load_profile
from loadsim.profiles.library import profiles_dir

__all__ = ["Quantity", "QUANTITIES", "chapter5_figures", "comparison_rows", "comparison_markdown"]

#: The test article's commanded amplitude in the 5.1 chirp.
_DISTURBANCE_MM = 5.0


@dataclass(frozen=True)
class Quantity:
    """One figure of chapter 5: its key, what it is, its unit, the thesis's value and where it is read."""

    key: str
    label: str
    unit: str
    thesis: float
    source: str


QUANTITIES: tuple[Quantity, ...] = (
    Quantity("disturbance_1p7hz_n", "disturbance error without F_d at 1.7 Hz", "N", 500.0, "5.1, Fig. 5-2"),
    Quantity("disturbance_4hz_n", "disturbance error without F_d at 4 Hz", "N", 1200.0, "5.1, Fig. 5-2"),
    Quantity("disturbance_ff_1p7hz_n", "disturbance error with F_d at 1.7 Hz", "N", 100.0, "5.1, Fig. 5-5"),
    Quantity("disturbance_ff_6p5hz_n", "disturbance error with F_d at 6.5 Hz", "N", 200.0, "5.1, Fig. 5-5"),
    Quantity("tracking_phase_10deg_hz", "tracking without F_u: phase within 10 deg up to", "Hz", 5.0, "5.2, Fig. 5-11"),
    Quantity("tracking_gain_10hz_db", "tracking with F_u: gain at 10 Hz", "dB", 0.7, "5.2, Fig. 5-14"),
    Quantity("tracking_phase_10hz_deg", "tracking with F_u: phase at 10 Hz", "deg", -6.0, "5.2, Fig. 5-14"),
    Quantity("loading_3kn_5hz_gain_db", "3 kN at 5 Hz: gain", "dB", 0.26, "5.3, Fig. 5-16"),
    Quantity("loading_3kn_5hz_phase_deg", "3 kN at 5 Hz: phase", "deg", -2.1, "5.3, Fig. 5-16"),
    Quantity("loading_3kn_5hz_article_speed_mm_s", "3 kN at 5 Hz: test article's peak speed", "mm/s", 100.0, "5.3, Fig. 5-17"),
)


def _thesis(name: str):
    return load_profile(profiles_dir() / "thesis" / f"{name}.yaml")


def _with(bench: BenchConfig, path: str, enabled: bool) -> BenchConfig:
    """The bench with one controller path (``reference_ff`` or ``disturbance_ff``) on or off."""
    controller = bench.controller
    setting = getattr(controller, path).model_copy(update={"enabled": enabled})
    return bench.model_copy(update={"controller": controller.model_copy(update={path: setting})})


def _disturbance_n(bench: BenchConfig, freqs_hz: tuple[float, ...]) -> list[float]:
    """The largest |F_ref - F| over the chirp's cycle nearest each frequency (cycles between the
    set-point's upward zero crossings), as the thesis reads Figure 5-2: sensor noise included."""
    record = predict(bench, _thesis("disturbance-rejection"))
    setpoint = record.channel("test_setpoint_mm")
    error = np.abs(record.channel("force_ref_n") - record.channel("force_n"))
    up = np.flatnonzero((setpoint[:-1] < 0) & (setpoint[1:] >= 0))
    cycle_hz = 1.0 / (np.diff(up) * record.period_s)
    out = []
    for freq in freqs_hz:
        i = int(np.argmin(np.abs(cycle_hz - freq)))
        out.append(float(error[up[i] : up[i + 1]].max()))
    return out


def _tracking(bench: BenchConfig):
    record = predict(bench, _thesis("force-tracking-chirp"))
    return estimate_frf(record.channel("force_ref_n"), record.channel("force_n"), record.period_s, band_hz=(0.1, 15.0))


def chapter5_figures(bench: BenchConfig) -> dict[str, float]:
    """Every :data:`QUANTITIES` figure predicted on ``bench`` (the module docstring says how)."""
    figures: dict[str, float] = {}
    off = _disturbance_n(_with(bench, "disturbance_ff", False), (1.7, 4.0))
    on = _disturbance_n(_with(bench, "disturbance_ff", True), (1.7, 6.5))
    figures["disturbance_1p7hz_n"], figures["disturbance_4hz_n"] = off
    figures["disturbance_ff_1p7hz_n"], figures["disturbance_ff_6p5hz_n"] = on
    figures["tracking_phase_10deg_hz"] = _tracking(_with(bench, "reference_ff", False)).dual_ten_hz().phase_hz
    gain_db, phase_deg = _tracking(_with(bench, "reference_ff", True)).at(np.array([10.0]))
    figures["tracking_gain_10hz_db"], figures["tracking_phase_10hz_deg"] = float(gain_db[0]), float(phase_deg[0])
    profile = _thesis("loading-3kn-5hz")
    record = predict(bench, profile)
    steady = steady_part(profile, record.period_s, len(record))
    ratio = first_harmonic(record.channel("force_n")[steady], record.period_s, 5.0) / first_harmonic(
        record.channel("force_ref_n")[steady], record.period_s, 5.0
    )
    figures["loading_3kn_5hz_gain_db"] = 20 * math.log10(abs(ratio))
    figures["loading_3kn_5hz_phase_deg"] = math.degrees(np.angle(ratio))
    figures["loading_3kn_5hz_article_speed_mm_s"] = float(np.max(np.abs(record.channel("test_velocity_true_mm_s")[steady])))
    return figures


def _difference(value: float, thesis: float, unit: str) -> str:
    """Relative for forces, speeds and frequencies; absolute for dB and degrees."""
    if unit in ("dB", "deg"):
        return f"{value - thesis:+.2f} {unit}"
    return f"{100 * (value - thesis) / thesis:+.1f} %"


def comparison_rows(catalogue: BenchConfig, revised: BenchConfig) -> list[dict]:
    """One row per quantity: the thesis's value and both benches' predictions with their differences."""
    figures = chapter5_figures(catalogue), chapter5_figures(revised)
    return [
        {
            "quantity": q,
            "catalogue": figures[0][q.key],
            "revised": figures[1][q.key],
            "catalogue_difference": _difference(figures[0][q.key], q.thesis, q.unit),
            "revised_difference": _difference(figures[1][q.key], q.thesis, q.unit),
        }
        for q in QUANTITIES
    ]


def comparison_markdown(catalogue_path: Path, revised_path: Path, rows: list[dict] | None = None) -> str:
    """The comparison page for two bench files (catalogue, revised); ``rows``: their
    :func:`comparison_rows` when already computed."""
    catalogue, revised = load_bench(catalogue_path), load_bench(revised_path)
    if rows is None:
        rows = comparison_rows(catalogue, revised)
    lines = [
        "# Chapter 5 of the thesis against loadsim's benches",
        "",
        "Generated by `scripts/thesis_comparison.py`; do not edit by hand. Each figure is a prediction of the",
        "shipped thesis profile (`profiles/thesis/`) on the bench, measured as `loadsim/analysis/thesis.py` says;",
        "the thesis's figures are read off Akova (2014), chapter 5. Differences are relative for forces, speeds",
        "and frequencies, absolute for dB and degrees.",
        "",
        f"- catalogue bench: `{catalogue_path.name}` ({catalogue.name}), test article {catalogue.test_article.model}",
        f"- revised bench: `{revised_path.name}` ({revised.name}), test article {revised.test_article.model}",
        "",
        "| quantity | thesis experiment | thesis | catalogue bench | difference | revised bench | difference |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        q = row["quantity"]
        lines.append(
            f"| {q.label} ({q.unit}) | {q.source} | {q.thesis:g} | {row['catalogue']:.4g} | {row['catalogue_difference']} "
            f"| {row['revised']:.4g} | {row['revised_difference']} |"
        )
    lines += [
        "",
        "The revised bench changes only the test article (its file gives the thesis source of each value). Left",
        "as differences: the 10 Hz gain with F_u (0.7 dB measured) wants a softer article than the 5.1 errors",
        "allow; the errors with F_d are dominated by the sensor noise and the Kalman estimate, whose thesis",
        "readings (100 and 200 N) are rough; and the article's speed under 5.3's large loads comes from its",
        "valve's flow falling with load pressure, which the active model's linear compliance does not model.",
    ]
    return "\n".join(lines) + "\n"
