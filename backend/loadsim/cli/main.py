"""``loadsim``: the command line. Human tables by default, one JSON object with ``--json``.

Every error is one line on stderr and exit status 2; no traceback reaches the user.
``check`` exits 1 when the profile is not feasible, ``plan run`` when the plan fails.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path

from loadsim.cli import campaign as campaign_cli
from loadsim.cli import stream_send as stream_send_cli
from loadsim.errors import ConfigError
from loadsim.jsonsafe import finite_or_none

__all__ = ["main"]


def _bench(args):
    from loadsim.physics.bench import load_bench

    return load_bench(args.bench, args.set)


def _bench_with_paths(args):
    """The bench with ``--no-reference-ff`` / ``--no-disturbance-ff`` applied as overrides."""
    from loadsim.physics.bench import load_bench

    overrides = list(args.set)
    if args.no_reference_ff:
        overrides.append("controller.reference_ff.enabled=false")
    if args.no_disturbance_ff:
        overrides.append("controller.disturbance_ff.enabled=false")
    return load_bench(args.bench, overrides)


def _fmt(value: float | None, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "none"
    return f"{value:.{digits}g}"


def _roots(pairs: list[list[float]]) -> str:
    parts = []
    for re, im in pairs:
        if im < 0:
            continue
        parts.append(f"{re:.0f}" if im == 0 else f"{re:.0f}±{im:.0f}j")
    return ", ".join(parts)


def _analyze(args) -> tuple[dict, str]:
    from loadsim.physics.figures import bench_figures

    fig = bench_figures(_bench(args))
    ext, ret = fig["extension"], fig["retraction"]
    rows = [
        ("force integrator gain", "N/(V s)", ext["dc_gain_n_per_v_s"], ret["dc_gain_n_per_v_s"]),
        ("disturbance ff gain F_d", "V/(mm/s)", ext["disturbance_ff_gain_v_per_mm_s"], ret["disturbance_ff_gain_v_per_mm_s"]),
        ("reference ff gain F_u (before K*)", "V s/N", ext["reference_ff_gain_v_s_per_n"], ret["reference_ff_gain_v_s_per_n"]),
    ]
    cl_rows = [
        ("-3 dB bandwidth", "Hz", "bandwidth_hz"),
        ("phase margin", "deg", "phase_margin_deg"),
        ("gain margin", "dB", "gain_margin_db"),
        ("gain crossover", "Hz", "gain_crossover_hz"),
        ("dual-ten bandwidth, 1 dB", "Hz", "dual_ten_magnitude_hz"),
        ("dual-ten bandwidth, 10 deg", "Hz", "dual_ten_phase_hz"),
        ("velocity error constant", "1/s", "velocity_error_constant_1_s"),
    ]
    rows += [(name, unit, ext["closed_loop"][key], ret["closed_loop"][key]) for name, unit, key in cl_rows]
    rows.append(("no-load maximum speed", "mm/s", fig["max_speed_mm_s"]["extension"], fig["max_speed_mm_s"]["retraction"]))
    delay = f", I/O delay {fig['io_delay_s'] * 1e3:g} ms" if fig["io_delay_s"] else ""
    lines = [fig["bench"], f"closed loop with K_p = {fig['kp_v_per_n']:g} V/N{delay}, linearised at x_v = 0, p_L = 0", ""]
    lines.append(f"{'':36} {'unit':>9} {'extension':>12} {'retraction':>12}")
    lines += [f"{name:36} {unit:>9} {_fmt(e):>12} {_fmt(r):>12}" for name, unit, e, r in rows]
    lines.append(f"{'poles of G_FU':36} {'rad/s':>9}  ext: {_roots(ext['poles_rad_s'])}")
    lines.append(f"{'':36} {'':>9}  ret: {_roots(ret['poles_rad_s'])}")
    lines.append(f"{'zeros of G_FXd':36} {'rad/s':>9}  {_roots(ext['disturbance_zeros_rad_s'])}")
    if args.virtual_load is not None:
        lines += ["", _analyze_virtual_load(args, fig)]
    elif args.load_aware_ff:
        raise ConfigError("--load-aware-ff goes with --virtual-load PROFILE")
    return fig, "\n".join(lines)


def _analyze_virtual_load(args, fig: dict) -> str:
    """Add the profile's virtual load, its rendered dual-ten band and its loop's margins to ``fig``; return their lines."""
    from loadsim.analysis.rendered import load_analysis
    from loadsim.profiles import load_profile

    profile = load_profile(args.virtual_load)
    if profile.virtual_load is None:
        raise ConfigError(f"--virtual-load {args.virtual_load.name}: the profile has no virtual_load section")
    load = profile.virtual_load.model_copy(update={"load_aware_ff": True}) if args.load_aware_ff else profile.virtual_load
    analysis = load_analysis(_bench(args), load)
    verdict, band = analysis.margins, analysis.band
    fig["virtual_load"] = load.model_dump(mode="json")
    fig["rendered_dual_ten_hz"] = None if band is None else band.as_dict()
    fig["virtual_load_stable"] = verdict.stable
    fig["virtual_load_margins"] = verdict.as_dict()
    status = "accepted" if verdict.accepted else f"REFUSED: {verdict.reason}"
    lines = [f"virtual load {load.model} of {profile.name}{', load-aware reference ff' if load.load_aware_ff else ''}: {status}"]
    if band is not None:
        lines.append(
            f"rendered dual-ten band: {_fmt(band.gain_hz)} Hz (1 dB), {_fmt(band.phase_hz)} Hz (10 deg), {_fmt(band.combined_hz)} Hz (both)"
        )
    lines.append(
        f"load loop: gain margin {_fmt(verdict.gain_margin_db)} dB, phase margin {_fmt(verdict.phase_margin_deg)} deg, "
        f"crossover {_fmt(verdict.gain_crossover_hz)} Hz, {'stable' if verdict.stable else 'UNSTABLE'}"
    )
    return "\n".join(lines)


def _float_list(text: str) -> list[float]:
    try:
        values = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise ConfigError(f"--amplitudes-n {text!r}: expected numbers separated by commas") from None
    if not values:
        raise ConfigError("--amplitudes-n: give at least one amplitude")
    return values


def _limits(args) -> tuple[dict, str]:
    from loadsim.physics.saturation import FRICTION_AND_INERTIA_INCLUDED, loading_limits

    if not (math.isfinite(args.test_speed_mm_s) and args.test_speed_mm_s >= 0):
        raise ConfigError("--test-speed-mm-s must be a non-negative number")
    bench = _bench(args)
    limits = loading_limits(bench, _float_list(args.amplitudes_n), args.test_speed_mm_s)
    result = {
        "bench": bench.name,
        "test_speed_mm_s": args.test_speed_mm_s,
        "friction_and_inertia_included": FRICTION_AND_INERTIA_INCLUDED,
        "limits": limits,
    }
    lines = [
        f"{bench.name}: highest sine frequency per force amplitude,",
        f"test article at a constant ±{args.test_speed_mm_s:g} mm/s (worse direction), "
        f"friction and inertia {'included' if FRICTION_AND_INERTIA_INCLUDED else 'neglected'}",
        "",
        f"{'amplitude N':>12} {'max frequency Hz':>17}",
    ]
    lines += [f"{row['amplitude_n']:>12g} {row['max_frequency_hz']:>17.2f}" for row in limits]
    return result, "\n".join(lines)


def _check(args) -> tuple[dict, str, int]:
    from loadsim.analysis.load_check import check_with_load
    from loadsim.physics.saturation import FRICTION_AND_INERTIA_INCLUDED
    from loadsim.profiles import load_profile

    profile = load_profile(args.profile)
    bench = _bench(args)
    result = check_with_load(bench, profile, args.margin_fraction).summary()
    result["warnings"] = profile.bench_warnings(bench.name)
    verdict = "feasible" if result["feasible"] else "NOT feasible: the valve saturates"
    lines = [
        *(f"warning: {text}" for text in result["warnings"]),
        f"{profile.name} on {bench.name}: {verdict}",
        f"minimum margin {result['min_margin']:.3f} of the limit speed (asked: {args.margin_fraction:g}); "
        f"friction and inertia {'included' if FRICTION_AND_INERTIA_INCLUDED else 'neglected'}; "
        f"test article {bench.test_article.model}",
    ]
    if args.tolerances is not None:
        from loadsim.cli.campaign import tolerance_check

        result["tolerance"], text = tolerance_check(bench, profile, args.tolerances, args.tolerance_samples, args.margin_fraction)
        lines.append(text)
    if result["violations"]:
        lines += ["", f"{'start s':>9} {'end s':>9} {'force N':>9} {'needs mm/s':>11} {'limit mm/s':>11}"]
        lines += [
            f"{v['start_s']:>9.3f} {v['end_s']:>9.3f} {v['worst_force_n']:>9.0f} "
            f"{v['required_speed_mm_s']:>11.1f} {v['limit_speed_mm_s']:>11.1f}"
            for v in result["violations"]
        ]
    return result, "\n".join(lines), 0 if result["feasible"] else 1


def _frequencies(text: str | None, option: str) -> tuple[float, ...]:
    if not text:
        return ()
    try:
        values = tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError:
        raise ConfigError(f"{option} {text!r}: expected frequencies in Hz separated by commas") from None
    if not all(math.isfinite(f) and f > 0 for f in values):
        raise ConfigError(f"{option}: frequencies must be positive numbers")
    return values


def _metric_lines(metrics: dict) -> list[str]:
    lines = []
    for key, value in metrics.items():
        if isinstance(value, dict):
            value = ", ".join(f"{f} Hz: {_fmt(v)}" for f, v in value.items())
        elif isinstance(value, float):
            value = _fmt(value, 5)
        lines.append(f"{key:28} {value}")
    return lines


def _simulate(args) -> tuple[dict, str]:
    # One BLAS thread, unless the user says otherwise: the prediction is compiled code and FFTs, and
    # numpy's OpenBLAS otherwise starts a thread per core as it loads (about 0.08 s of CPU here).
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from loadsim.analysis.metrics import excitation_band_hz, run_metrics, virtual_load_metrics
    from loadsim.analysis.predict import predict, replay
    from loadsim.analysis.records import read_record

    bench = _bench_with_paths(args)
    at_hz = _frequencies(args.at_hz, "--at-hz")
    if args.replay:
        if args.profile is not None:
            raise ConfigError("give a PROFILE or --replay RECORD, not both")
        if at_hz:
            raise ConfigError("--at-hz needs a swept profile; use `loadsim frf` on a replayed record")
        open_loop = args.replay_mode == "open"
        record, residuals = replay(bench, read_record(args.replay), open_loop=open_loop)
        metrics = run_metrics(record, bench.valve.max_command_v, open_loop=open_loop)
        result = dict(metrics, residuals=residuals)
        title = f"replay of {args.replay.name} ({args.replay_mode} loop) on {bench.name}"
    else:
        if args.profile is None:
            raise ConfigError("give a PROFILE (or --replay RECORD)")
        from loadsim.controller.compensator import refuse_inapplicable
        from loadsim.profiles import load_profile

        profile = load_profile(args.profile)
        refuse_inapplicable(profile, bench.controller)
        band = excitation_band_hz(profile)
        if at_hz and band is None:
            raise ConfigError("--at-hz needs a chirp or multisine force reference; use `loadsim frf` on the record")
        from loadsim.runtime.external_load import open_external

        external = open_external(profile.virtual_load, bench.controller.period_s, predicting=True)  # an FMU's checks refuse it here
        try:
            record = predict(bench, profile, external)
        finally:
            if external is not None:
                external.close()
        result = run_metrics(record, bench.valve.max_command_v, profile.mode == "open_loop", band, at_hz)
        result.update(virtual_load_metrics(record, profile))
        result["warnings"] = profile.bench_warnings(bench.name)
        title = "\n".join([*(f"warning: {text}" for text in result["warnings"]), f"{profile.name} on {bench.name}"])
    if args.out:
        record.write(args.out)
    lines = [title, ""] + _metric_lines({k: v for k, v in result.items() if k not in ("residuals", "warnings")})
    for channel, res in result.get("residuals", {}).items():
        lines.append(f"residual {channel:19} rms {_fmt(res['rms'])}, max {_fmt(res['max_abs'])}")
    if args.out:
        lines.append(f"record written to {args.out}")
    return result, "\n".join(lines)


def _frf(args) -> tuple[dict, str]:
    from loadsim.analysis.frf import estimate_frf
    from loadsim.analysis.records import read_record

    record = read_record(args.record)
    band = _frequencies(args.band_hz, "--band-hz") or None
    if band is not None and len(band) != 2:
        raise ConfigError("--band-hz: give LOW,HIGH")
    response = estimate_frf(record.channel(args.input), record.channel(args.output), record.period_s, band_hz=band)
    dual = response.dual_ten_hz()
    at_hz = _frequencies(args.at_hz, "--at-hz")
    result = {
        "input": args.input,
        "output": args.output,
        "band_hz": [float(response.freq_hz[0]), float(response.freq_hz[-1])],
        "dual_ten_magnitude_hz": dual.magnitude_hz,
        "dual_ten_phase_hz": dual.phase_hz,
        "dual_ten_bandwidth_hz": min(dual.magnitude_hz, dual.phase_hz),
        "dual_ten_limited_by_band": dual.magnitude_limited_by_band and dual.phase_limited_by_band,
    }
    if at_hz:
        import numpy as np

        gain_db, phase_deg = response.at(np.asarray(at_hz))
        result["gain_db_at_hz"] = {f"{f:g}": float(g) for f, g in zip(at_hz, gain_db)}
        result["phase_deg_at_hz"] = {f"{f:g}": float(p) for f, p in zip(at_hz, phase_deg)}
    if args.spectrum:
        result["response"] = response.as_dict()
    lines = [f"{args.output} over {args.input} from {args.record.name}", ""] + _metric_lines(
        {k: v for k, v in result.items() if k not in ("input", "output", "response")}
    )
    return result, "\n".join(lines)


def _identify(args) -> tuple[dict, str]:
    from loadsim.analysis.records import read_record

    bench = _bench(args)
    if args.fit is None:
        from loadsim.analysis.identify import identify_friction

        if len(args.record) > 1 or args.rest is not None:
            raise ConfigError("without --fit, identify fits the viscous friction to one open-loop record; give --fit KEY,... for more")
        result = identify_friction(read_record(args.record[0]), bench)
        lines = [f"viscous friction from {args.record[0].name} (thesis 3.2, least squares through the origin)", ""]
        return result, "\n".join(lines + _metric_lines(result))
    from loadsim.analysis.estimate import FitRecord, estimate, looks_open_loop

    if args.max_iterations < 1:
        raise ConfigError("--max-iterations must be at least 1")
    items = []
    for path in args.record:
        record = read_record(path)
        items.append(FitRecord(record, path.name, looks_open_loop(record, bench.valve.max_command_v)))
    rest = read_record(args.rest) if args.rest is not None else None
    result = estimate(bench, items, args.fit.split(","), rest=rest, max_iterations=args.max_iterations)
    loops = ", ".join(f"{item.name} ({'open' if item.open_loop else 'closed'} loop)" for item in items)
    lines = [f"fit of {bench.name} to {loops}", "", f"{'parameter':40} {'value':>12} {'95 % interval':>27} {'initial':>12}"]
    for key, p in result["parameters"].items():  # six digits: an interval is often a few hundredths of a per cent wide
        lo, hi = p["ci95"]
        interval = f"[{_fmt(lo, 6)}, {_fmt(hi, 6)}]"
        lines.append(f"{key:40} {_fmt(p['value'], 6):>12} {interval:>27} {_fmt(p['initial'], 6):>12}")
    lines.append("")
    lines.append(
        f"started from {'the frequency-domain fit of the linear model' if result['start']['method'] == 'frequency' else 'the bench'}"
    )
    lines += [f"residual rms {channel:22} {_fmt(value)}" for channel, value in result["residual_rms"].items()]
    lines += [f"warning: {text}" for text in result["warnings"]]
    return result, "\n".join(lines)


def _compensate(args) -> tuple[dict, str]:
    from loadsim.analysis.drive_iteration import final_figures, iterate_drive
    from loadsim.analysis.harmonics import harmonic_error_pct, sine_frequency_hz
    from loadsim.analysis.metrics import judged_force
    from loadsim.profiles import load_profile

    profile = load_profile(args.profile)
    bench = _bench(args)
    if args.method in _ONLINE:
        return _compensate_online(args, bench, profile)
    if args.iterations < 1 or args.iterations > 50:
        raise ConfigError(f"--iterations {args.iterations}: give 1 to 50")
    result = iterate_drive(bench, profile, args.iterations, args.target_rms_n or 0.0, model_only=args.model_only)
    freq_hz = sine_frequency_hz(profile)
    period_s = bench.controller.period_s

    judged_on = judged_force(result.record)[1]

    def judged(figures: dict, record, prefix: str = "") -> dict:
        """The interface's figures on the noise-free force where the record has it: rms_error_n
        (the measured one the iteration judged by beside it) and harmonic_error_pct."""
        true_rms = figures.pop(f"{prefix}rms_error_true_n")
        measured = figures[f"{prefix}rms_error_n"]
        if true_rms is not None:
            figures[f"{prefix}rms_error_n"] = true_rms
        figures[f"{prefix}rms_error_measured_n"] = measured
        if record is not None:
            force = judged_force(record)[0]
            figures["harmonic_error_pct"] = None if freq_hz is None else harmonic_error_pct(result.target_n, force, period_s, freq_hz)
        return figures

    rows = [judged(i.as_dict(), i.record) for i in result.iterations]
    final = judged(judged(final_figures(bench, profile, result, args.model_only), result.kept[-1].record), None, "initial_")
    if final["rms_error_n"] > 0:
        final["reduction"] = final["initial_rms_error_n"] / final["rms_error_n"]
    saturated = final.pop("saturated")
    out = {
        "method": args.method,
        "model_only": args.model_only,
        "judged_on": judged_on,
        "iterations": rows,
        "final": final,
        "saturated": saturated,
    }
    where = "the model alone (noise-free)" if args.model_only else "the simulated bench (sensor noise, reseeded per repeat)"
    lines = [
        f"drive iteration of {profile.name} on {bench.name}, {where}",
        "",
        f"{'#':>3} {'rms error N':>12} {'max error N':>12} {'gain':>6}  result",
    ]
    lines += [
        f"{r['index']:>3} {r['rms_error_n']:>12.2f} {r['max_abs_error_n']:>12.1f} {r['gain']:>6.3g}  {'kept' if r['accepted'] else 'refused: ' + r['reason']}"
        for r in rows
    ]
    lines += [
        "",
        f"rms error on {judged_on} {final['initial_rms_error_n']:.1f} N -> {final['rms_error_n']:.2f} N ({_fmt(final['reduction'], 3)}x)",
        f"the drive's own saturation margin: {final['drive_saturation']['min_margin']:.3f}",
    ]
    return out, "\n".join(lines)


_ONLINE = {"apc": ("amplitude_phase_control", "amplitude-phase control"), "pvc": ("peak_valley_control", "peak-valley control")}


def _compensate_online(args, bench, profile) -> tuple[dict, str]:
    """An online compensator (``--method apc`` or ``pvc``) over one run of the profile on the
    simulated bench (its sensor noise, seeded with the bench's seed: one repeat); an iteration
    per cycle of a sine. Its figures (rms and first-harmonic error, peak-valley control's peak
    and valley errors) are judged on the noise-free force (force_true_n) where the record has
    it, else on the measured force; the noise floor is reported beside them."""
    import numpy as np

    from loadsim.analysis.cycles import cycles, peak_valley_error_pct
    from loadsim.analysis.harmonics import harmonic_error_pct, sine_frequency_hz
    from loadsim.analysis.metrics import judged_force
    from loadsim.analysis.predict import predict

    key, title = _ONLINE[args.method]
    freq_hz = sine_frequency_hz(profile)
    if freq_hz is None or profile.virtual_load is not None:
        raise ConfigError(
            f"--method {args.method}: “{profile.name}” is not a force profile of sines of one frequency without a virtual load"
        )
    others = {k: getattr(bench.controller, k).model_copy(update={"enabled": False}) for k, _ in _ONLINE.values() if k != key}
    settings = {key: getattr(bench.controller, key).model_copy(update={"enabled": True}), **others}
    bench = bench.model_copy(update={"controller": bench.controller.model_copy(update=settings)})
    record = predict(bench, profile)
    period_s = bench.controller.period_s
    target = record.channel("force_ref_n")
    force, judged_on = judged_force(record)
    rows = []
    for index, cycle in enumerate(cycles(profile, period_s, freq_hz)):
        error = target[cycle] - force[cycle]
        row = {
            "index": index,
            "cycles": index + 1,
            "rms_error_n": float(np.sqrt(np.mean(error**2))),
            "harmonic_error_pct": harmonic_error_pct(target[cycle], force[cycle], period_s, freq_hz),
        }
        if args.method == "pvc":
            row["peak_error_pct"], row["valley_error_pct"] = peak_valley_error_pct(target[cycle], force[cycle])
        rows.append(row)
    if not rows:
        raise ConfigError(f"--method {args.method}: “{profile.name}” holds no whole cycle of {freq_hz:g} Hz")
    final = dict(
        rows[-1],
        noise_floor_n=bench.sensors.force_noise_std_n,
        max_abs_drive_correction_n=float(np.max(np.abs(record.channel("drive_n") - target))),
    )
    if args.method == "apc":
        final.update({k: v for k, v in record.meta["compensator"].items() if k != "method"})
    saturated = bool(np.abs(record.channel("command_v")).max() >= bench.valve.max_command_v)
    out = {
        "method": args.method,
        "frequency_hz": freq_hz,
        "cycles_per_iteration": 1,
        "judged_on": judged_on,
        "iterations": rows,
        "final": final,
        "saturated": saturated,
    }
    pvc = args.method == "pvc"
    lines = [
        f"{title} of {profile.name} ({freq_hz:g} Hz) on {bench.name}, the simulated bench (sensor noise), judged on {judged_on}",
        "",
        f"{'#':>3} {'cycles':>6} {'rms error N':>12} {'harmonic %':>11}" + (f" {'peak %':>8} {'valley %':>8}" if pvc else ""),
    ]
    for r in rows:
        extra = f" {r['peak_error_pct']:>8.2f} {r['valley_error_pct']:>8.2f}" if pvc else ""
        lines.append(f"{r['index']:>3} {r['cycles']:>6} {r['rms_error_n']:>12.2f} {r['harmonic_error_pct']:>11.3f}{extra}")
    lines += [
        "",
        f"first-harmonic error {rows[0]['harmonic_error_pct']:.2f} % -> {final['harmonic_error_pct']:.3f} %, "
        f"rms error {rows[0]['rms_error_n']:.1f} N -> {final['rms_error_n']:.2f} N (noise floor {final['noise_floor_n']:g} N rms)",
    ]
    if not pvc and final["gain"] is not None:
        state = f"held at cycle {final['held_at_cycle']:.1f} (not converged within its cycles)" if final["held"] else "its gain"
        lines.append(f"{state}: gain {final['gain']:.4f}, phase {final['phase_deg']:+.2f} deg")
    if pvc:
        lines.append(
            f"peak / valley error {rows[0]['peak_error_pct']:.2f} / {rows[0]['valley_error_pct']:.2f} % -> "
            f"{final['peak_error_pct']:.2f} / {final['valley_error_pct']:.2f} % of the amplitude"
        )
    return out, "\n".join(lines)


def _validate(args) -> tuple[dict, str, int]:
    from loadsim.analysis.records import read_record
    from loadsim.analysis.validation import validate

    bench = _bench(args)
    mode = "open" if args.open_loop else "closed"
    validations = [validate(bench, read_record(path), path.name, mode) for path in args.records]
    passed = all(v.passed for v in validations)
    result = {"bench": bench.name, "passed": passed, "records": [v.as_dict() for v in validations]}
    lines = [f"validation of {bench.name} ({mode} loop): {'PASS' if passed else 'FAIL'}", ""]
    for v in validations:
        lines.append(f"{v.name}: {'PASS' if v.passed else 'FAIL'}")
        lines += [
            f"  {c.band.channel:18} {c.band.statistic:7} {_fmt(c.value):>9} {c.band.unit:4} limit {_fmt(c.band.limit):>9}  {'ok' if c.passed else 'FAIL'}"
            for c in v.checks
        ]
    if args.out:
        from loadsim.reports import render_page, validation_sections

        try:
            args.out.write_text(render_page(f"Model validation: {bench.name}", validation_sections(bench, validations)), encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"--out {args.out}: {exc.strerror}") from None
        lines.append(f"report written to {args.out}")
    return result, "\n".join(lines), 0 if passed else 1


def _io(bench, spec: str):
    if spec == "sim":
        from loadsim.bench.simulated import SimulatedBench

        return SimulatedBench(bench)
    if spec.startswith("udp://"):
        from loadsim.bench.udp import UdpBench

        return UdpBench(bench, spec)
    raise ConfigError(f"--io {spec!r}: expected sim or udp://HOST:PORT")


def _probe(args) -> tuple[dict, str]:
    from loadsim.bench.udp import BenchIOError, probe_target

    bench = _bench(args)
    target = args.target if "://" in args.target else f"udp://{args.target}"
    try:
        result = probe_target(bench, target, args.commands)
    except BenchIOError as exc:
        raise ConfigError(str(exc)) from None
    ticks = result["loop_delay_ticks"]
    trip = result["round_trip_ms"]
    period_ms = bench.controller.period_s * 1e3
    n = ticks["median"]
    configured = bench.io.command_delay_ticks + bench.io.measurement_delay_ticks
    result["bench_loop_delay_ticks"] = configured
    lines = [
        f"{target}: {result['commands']} commands, {result['acknowledged']} acknowledged, {result['lost']} sensor frames lost",
        f"loop delay (command + measurement): {n} ticks = {n * period_ms:g} ms at {period_ms:g} ms a period "
        f"(min {ticks['min']}, max {ticks['max']})",
        f"round trip, command sent to its acknowledgement received: p50 {trip['p50']:.2f} ms, max {trip['max']:.2f} ms",
        "",
        "The frames tell the sum of the two delays, not how it splits (a constant measurement delay",
        "looks like a clock offset); put the sensors' own delay, if known, into the measurement delay:",
        f"  --set io.command_delay_ticks={n} --set io.measurement_delay_ticks=0",
        f"  bench YAML:  io: {{command_delay_ticks: {n}, measurement_delay_ticks: 0}}",
        f"The bench now says {bench.io.command_delay_ticks} + {bench.io.measurement_delay_ticks} = {configured} "
        + ("ticks: it matches." if configured == n else f"ticks: its model of the loop is {n - configured:+d} ticks off."),
    ]
    return result, "\n".join(lines)


def _run(args) -> tuple[dict, str, int]:
    import tempfile

    from loadsim.analysis.metrics import excitation_band_hz, run_metrics, virtual_load_metrics
    from loadsim.analysis.records import Record
    from loadsim.profiles import load_profile
    from loadsim.runtime.oneshot import run_once

    bench = _bench_with_paths(args)
    profile = load_profile(args.profile)
    io = _io(bench, args.io)
    journal_dir = args.journal_dir or Path(tempfile.mkdtemp(prefix="loadsim-journal-"))
    record, summary = run_once(bench, profile, io, journal_dir, realtime=not args.no_realtime)
    if args.out:
        record.write(args.out)
    n = min(summary["profile_samples"], len(record))
    profile_part = Record(record.period_s, record.samples[:n], record.first_tick, record.meta)
    open_loop = profile.mode == "open_loop"
    band = excitation_band_hz(profile)
    at_hz = _frequencies(args.at_hz, "--at-hz")
    metrics = run_metrics(profile_part, bench.valve.max_command_v, open_loop, band if n == summary["profile_samples"] else None, at_hz)
    metrics.update(virtual_load_metrics(profile_part, profile))
    result = dict(
        metrics,
        warnings=profile.bench_warnings(bench.name),
        recorded_s=summary["duration_s"],
        end_state=summary["end_state"],
        cause=summary["cause"],
        timing=summary["timing"],
        io=summary["io"],
        realtime=summary.get("realtime"),
        run_id=summary["run_id"],
        journal=str(Path(journal_dir) / f"{summary['run_id']}.journal"),
    )
    timing = summary["timing"]
    lines = [
        *(f"warning: {text}" for text in result["warnings"]),
        f"{profile.name} on {bench.name} ({args.io}): {summary['end_state']}",
        "",
    ]
    lines += _metric_lines(metrics)
    if summary["cause"]:
        lines.append(f"{'cause':28} {summary['cause'].get('message', summary['cause'])}")
    if timing.get("period_jitter_us"):
        jitter, cost = timing["period_jitter_us"], timing["tick_cost_us"]
        lines.append(
            f"{'timing':28} jitter p50/p99/max {jitter['p50']:.0f}/{jitter['p99']:.0f}/{jitter['max']:.0f} us, "
            f"late ticks {timing['late_ticks']}, tick cost p50/p99 {cost['p50']:.0f}/{cost['p99']:.0f} us"
        )
    lines.append(f"{'journal':28} {result['journal']}")
    return result, "\n".join(lines), 0 if summary["end_state"] == "done" else 1


def _worker(args) -> tuple[dict, str]:
    import logging

    from loadsim.logs import configure_logging
    from loadsim.runtime.process import serve_worker

    configure_logging(args.log_level, args.log_format)  # stderr: the server sends it to data/worker.log
    bench = _bench(args)
    status = serve_worker(
        bench,
        _io(bench, args.io),
        args.socket,
        args.journal_dir,
        ring_name=args.ring,
        realtime=not args.no_realtime,
        exit_when_orphaned=args.exit_when_orphaned,
        announce=logging.getLogger("loadsim.worker").info,
    )
    return status.model_dump(mode="json"), f"worker ended in state {status.state}"


def _serve(args) -> tuple[dict, str]:
    import logging

    import uvicorn
    from sqlalchemy.exc import SQLAlchemyError

    from loadsim.api.app import create_app
    from loadsim.logs import configure_logging
    from loadsim.server.settings import Settings
    from loadsim.storage.db import mask_url, upgrade_to_head

    settings = Settings.from_environment(**{name: getattr(args, name) for name in Settings.model_fields})
    settings.export_fmu_dirs()
    configure_logging(settings.log_level, settings.log_format, settings.log_file)
    try:
        upgrade_to_head(settings.database_url)
    except SQLAlchemyError as exc:  # e.g. a file that is not a database
        raise ConfigError(f"database {mask_url(settings.database_url)}: {str(exc.orig or exc).splitlines()[0]}") from None
    app = create_app(settings)
    url = f"http://{settings.host}:{settings.port}/"
    print(f"loadsim: console on {url} (database {mask_url(settings.database_url)})", flush=True)
    logging.getLogger("loadsim.server").info("console on %s, data in %s, log level %s", url, settings.data_dir, settings.log_level)
    trusted = ",".join(settings.trusted_proxies)
    # No permessage-deflate: compressing every frame once per viewer (each connection has its own
    # compressor) cost the event loop more than encoding it; a frame is some 20 kB of JSON at 25 Hz.
    uvicorn.run(
        app, host=settings.host, port=settings.port, log_config=None, access_log=False,
        proxy_headers=bool(trusted), forwarded_allow_ips=trusted or None, ws_per_message_deflate=False,
    )  # fmt: skip
    return {}, "loadsim: stopped"


def _serve_flags(serve: argparse.ArgumentParser) -> None:
    """One flag per setting (``--log-level`` for ``log_level``), ``None`` when not given."""
    from loadsim.server.settings import ENV_PREFIX, Settings

    for name, field in Settings.model_fields.items():
        flag = f"--{name.replace('_', '-')}"
        default = "" if field.default in ("", None, []) else f"; default {field.default}"
        help_text = f"{field.description} (${ENV_PREFIX}{name.upper()}{default})".replace("%", "%%")
        if field.annotation is bool:
            serve.add_argument(flag, dest=name, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        else:
            serve.add_argument(flag, dest=name, default=None, metavar=name.upper(), help=help_text)


def _users(args) -> tuple[dict, str]:
    from loadsim.server.accounts import create_user
    from loadsim.server.errors import Conflict, Invalid
    from loadsim.server.security import username_problem
    from loadsim.server.settings import Settings
    from loadsim.storage.db import make_engine, session_factory, upgrade_to_head
    from loadsim.storage.models import ROLES

    if args.role not in ROLES:
        raise ConfigError(f"--role {args.role!r}: one of {', '.join(ROLES)}")
    problem = username_problem(args.username)
    if problem is not None:
        raise ConfigError(f"--username: {problem}")
    settings = Settings.from_environment(data_dir=args.data_dir, database_url=args.database_url)
    upgrade_to_head(settings.database_url)
    with session_factory(make_engine(settings.database_url))() as session:
        try:
            user = create_user(session, None, args.username, args.password, args.role, "command line")
        except Invalid as exc:
            raise ConfigError(f"--password: {exc}") from None
        except Conflict as exc:
            raise ConfigError(str(exc)) from None
        return {"username": user.username, "role": user.role}, f"created {user.role} {user.username}"


def _plan_run(args) -> tuple[dict, str, int]:
    from loadsim.cli.plan import run_plan

    return run_plan(args)


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"loadsim: {message}\n")


def _parser(serve_flags: bool = True) -> argparse.ArgumentParser:
    """The command line; ``serve_flags=False`` leaves out the flags of ``serve``, which come from
    the console's settings model (building it costs pydantic-settings' import)."""
    parser = _Parser(prog="loadsim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def command(name: str, handler: Callable, help_text: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("--bench", type=Path, help="bench configuration YAML (default: the shipped METU 2014 bench)")
        p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE", help="override a bench value; repeatable")
        p.add_argument("--json", action="store_true", help="print one JSON object")
        p.set_defaults(handler=handler)
        return p

    analyze = command("analyze", _analyze, "linear analysis: transfer functions, feedforward gains, closed-loop figures")
    analyze.add_argument(
        "--virtual-load", type=Path, metavar="PROFILE", help="a profile whose virtual load to analyse: rendered band, load loop margins"
    )
    analyze.add_argument(
        "--load-aware-ff",
        action="store_true",
        help="reference feedforward from the load model and the estimated motion (as the load's load_aware_ff: true)",
    )
    limits = command("limits", _limits, "loading-limit table: highest sine frequency per force amplitude")
    limits.add_argument("--amplitudes-n", required=True, help="force amplitudes in N, comma separated")
    limits.add_argument("--test-speed-mm-s", type=float, default=0.0, help="constant test-article speed, mm/s")
    check = command("check", _check, "feasibility of a force profile against the valve's saturation limits")
    check.add_argument("profile", type=Path, help="profile YAML or JSON")
    check.add_argument("--margin-fraction", type=float, default=0.0, help="headroom to keep, as a fraction of the limit speed")
    check.add_argument(
        "--tolerances",
        metavar="SPEC",
        help="also check on plausible benches: a campaign specification's parameter distributions (a file, or a shipped name such as thesis-tolerance)",
    )
    check.add_argument("--tolerance-samples", type=int, default=None, metavar="N", help="plausible benches to draw (default 300)")
    simulate = command("simulate", _simulate, "offline prediction: the closed loop run as fast as possible")
    simulate.add_argument("profile", type=Path, nargs="?", help="profile YAML or JSON")
    simulate.add_argument("--no-reference-ff", action="store_true", help="switch the reference feedforward off")
    simulate.add_argument("--no-disturbance-ff", action="store_true", help="switch the disturbance feedforward off")
    simulate.add_argument("--out", type=Path, help="write the record (.csv or .npz)")
    simulate.add_argument("--at-hz", help="frequencies for gain and phase of a swept reference, comma separated")
    simulate.add_argument("--replay", type=Path, metavar="RECORD", help="drive the model with a record's test-article motion")
    simulate.add_argument(
        "--replay-mode",
        choices=("closed", "open"),
        default="closed",
        help="closed: replay the record's force reference through the controller; open: its valve command",
    )
    frf = command("frf", _frf, "measured frequency response of one channel over another in a record")
    frf.add_argument("record", type=Path, help="record (.csv or .npz)")
    frf.add_argument("--input", required=True, help="input channel, e.g. force_ref_n")
    frf.add_argument("--output", required=True, help="output channel, e.g. force_n")
    frf.add_argument("--at-hz", help="frequencies for gain and phase, comma separated")
    frf.add_argument("--band-hz", help="LOW,HIGH: the excited band (default: where the input has power)")
    frf.add_argument("--spectrum", action="store_true", help="include the whole response in the JSON")
    run = command("run", _run, "one test in real time through the worker, without the server")
    run.add_argument("profile", type=Path, help="profile YAML or JSON")
    run.add_argument("--io", default="sim", help="sim (the simulated bench) or udp://HOST:PORT (an I/O target)")
    run.add_argument("--out", type=Path, help="write the record (.csv or .npz), unload included")
    run.add_argument("--journal-dir", type=Path, help="where the run's journal goes (default: a new temporary folder)")
    run.add_argument("--at-hz", help="frequencies for gain and phase of a swept reference, comma separated")
    run.add_argument("--no-reference-ff", action="store_true", help="switch the reference feedforward off")
    run.add_argument("--no-disturbance-ff", action="store_true", help="switch the disturbance feedforward off")
    run.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO, mlockall and a pinned core")
    worker = command("worker", _worker, "the real-time worker process: owns the bench, commanded over a local socket")
    worker.add_argument("--io", default="sim", help="sim (the simulated bench) or udp://HOST:PORT (an I/O target)")
    worker.add_argument("--socket", type=Path, required=True, help="Unix socket path for commands")
    worker.add_argument("--journal-dir", type=Path, required=True, help="where run journals go")
    worker.add_argument("--ring", help="name of the shared-memory trace ring (default: generated)")
    worker.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO, mlockall and a pinned core")
    worker.add_argument("--exit-when-orphaned", action="store_true", help="exit once a lost supervisor's unload is done")
    worker.add_argument("--log-level", choices=("debug", "info", "warning", "error"), default="info", help="lowest level logged")
    worker.add_argument("--log-format", choices=("plain", "json"), default="plain", help="log lines as text or JSON")
    serve = sub.add_parser(
        "serve", help="the console: API, worker and browser GUI",
        description="the console: API, worker and browser GUI; each flag wins over its environment variable",
    )  # fmt: skip
    if serve_flags:
        _serve_flags(serve)
    serve.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    serve.set_defaults(handler=_serve)
    users = sub.add_parser("users", help="manage users", description="manage users")
    users_sub = users.add_subparsers(dest="users_command", required=True, parser_class=_Parser)
    create = users_sub.add_parser("create", help="create a user")
    create.add_argument("--username", required=True)
    create.add_argument("--password", required=True)
    create.add_argument("--role", required=True, help="viewer, operator or admin")
    create.add_argument("--database-url")
    create.add_argument("--data-dir", type=Path)
    create.add_argument("--json", action="store_true")
    create.set_defaults(handler=_users)
    plan = sub.add_parser("plan", help="test plans on a console server", description="test plans on a console server")
    plan_sub = plan.add_subparsers(dest="plan_command", required=True, parser_class=_Parser)
    plan_run = plan_sub.add_parser(
        "run", help="run a plan unattended: print each step's verdict; exit 0 pass, 1 fail, 2 error",
        description="create the plan (or a new version of the plan of the same name), run it, print each step's verdict",
    )  # fmt: skip
    plan_run.add_argument("file", type=Path, help="plan YAML or JSON")
    plan_run.add_argument("--server", required=True, help="the console's URL, e.g. http://127.0.0.1:8000")
    plan_run.add_argument("--token", help="an API token (default: $LOADSIM_TOKEN)")
    plan_run.add_argument("--report", type=Path, metavar="PATH", help="write the execution's HTML report here")
    plan_run.add_argument("--timeout-s", type=float, help="abort the execution if it has no verdict after this long")
    plan_run.add_argument("--json", action="store_true", help="print the ended execution as one JSON object")
    plan_run.set_defaults(handler=_plan_run)
    campaign_cli.register(sub, _Parser)
    stream_send_cli.register(sub, _Parser)
    sub.add_parser("emulate-target", help="a UDP I/O target with the plant inside and its own 20 ms watchdog", add_help=False)
    probe = command("probe-target", _probe, "measure an I/O target's loop delay in ticks, all its outputs switched off")
    probe.add_argument("target", help="udp://HOST:PORT (or HOST:PORT) of the target; no console may drive it meanwhile")
    probe.add_argument("--commands", type=int, default=1000, help="commands to send, one per sensor frame (default 1000)")
    identify = command("identify", _identify, "bench parameters fitted to records (default: the viscous friction from an open-loop record)")
    identify.add_argument(
        "record", type=Path, nargs="+", help="records (.csv or .npz); a record whose reference is its valve command is open loop"
    )
    identify.add_argument(
        "--fit", metavar="KEY,KEY,...", help="bench keys to fit by replaying the records, e.g. valve.bandwidth_hz,supply.pressure_mpa"
    )
    identify.add_argument("--rest", type=Path, metavar="RECORD", help="a rest record whose spread gives each channel's noise level")
    identify.add_argument("--max-iterations", type=int, default=40, help="iterations of the fit at most (default 40)")
    compensate = command(
        "compensate",
        _compensate,
        "make the force follow a profile: drive iteration over repeats, or amplitude-phase or peak-valley control online",
    )
    compensate.add_argument("profile", type=Path, help="force profile YAML or JSON")
    compensate.add_argument(
        "--method",
        choices=("drive", "apc", "pvc"),
        default="drive",
        help="drive: iterate the whole drive between repeats; apc: amplitude-phase control of a sine during one run; "
        "pvc: peak-valley control of a cyclic profile during one run",
    )
    compensate.add_argument("--iterations", type=int, default=5, help="repeats after the uncompensated one (default 5)")
    compensate.add_argument("--target-rms-n", type=float, help="stop once the rms error is at most this (N)")
    compensate.add_argument(
        "--model-only", action="store_true", help="iterate on the noise-free model alone (default: the simulated bench, with noise)"
    )
    validation = command(
        "validate", _validate, "replay records through the bench model and hold the residuals against bands; exit 1 if any fails"
    )
    validation.add_argument("records", type=Path, nargs="+", metavar="RECORD", help="records (.csv or .npz) the fit did not use")
    validation.add_argument("--open-loop", action="store_true", help="replay the records' valve command (default: their force reference)")
    validation.add_argument("--out", type=Path, help="write the HTML validation report here")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["emulate-target"]:
        from loadsim.bench.emulator import main_emulate

        return main_emulate(argv[1:])
    args = _parser(serve_flags=argv[:1] == ["serve"]).parse_args(argv)
    try:
        result, text, *status = args.handler(args)
    except ConfigError as exc:
        print(f"loadsim {args.command}: {exc}", file=sys.stderr)
        return 2
    if args.json or text:
        try:
            print(json.dumps(finite_or_none(result), indent=2) if args.json else text, flush=True)
        except BrokenPipeError:  # the reader (`| head`) has gone: the rest is not wanted
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return status[0] if status else 0


if __name__ == "__main__":
    sys.exit(main())
