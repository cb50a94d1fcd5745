"""``loadsim campaign run SPEC``: a Monte Carlo or sizing campaign on Dask, summarised as a table (progress
on stderr) or as one JSON object. Ctrl-C cancels the batches not yet finished and summarises
those that did. Dask is imported only when the command runs."""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from loadsim.errors import ConfigError

__all__ = ["OUT_SUFFIXES", "register"]

#: What ``--out`` writes: CSV or Parquet.
OUT_SUFFIXES = (".csv", ".parquet")


def register(sub, parser_class: type[argparse.ArgumentParser]) -> None:
    """Add ``campaign run`` to the ``loadsim`` sub-commands."""
    campaign = sub.add_parser("campaign", help="campaigns: many predictions at once, on Dask", description="campaigns on Dask")
    campaign_sub = campaign.add_subparsers(dest="campaign_command", required=True, parser_class=parser_class)
    run = campaign_sub.add_parser(
        "run",
        help="run a campaign: pass probability, percentiles and sensitivities (rank correlation, first-order index) (a sizing study: its designs and Pareto front)",
        description="run every sample of a campaign specification on a local Dask cluster (or an existing scheduler) and summarise",
    )
    run.add_argument("spec", type=Path, help="campaign specification, YAML or JSON")
    run.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler (default: $LOADSIM_DASK_SCHEDULER, else a local cluster)"
    )
    run.add_argument("--workers", type=int, help="processes of the local cluster (default: one per core)")
    run.add_argument("--samples", type=int, help="override the specification's sample count")
    run.add_argument("--out", type=Path, metavar="FILE", help="write every sample (.csv or .parquet), the console's export's columns")
    run.add_argument("--json", action="store_true", help="print one JSON object")
    run.set_defaults(handler=run_command)


def _fmt(value: float | None, spec: str = ".4g") -> str:
    return "none" if value is None else format(value, spec)


def _interval(entry: dict) -> str:
    lo, hi = entry["pass_probability_ci95"]
    return f"{_fmt(entry['pass_probability'], '.3f')} (95 % CI {_fmt(lo, '.3f')} .. {_fmt(hi, '.3f')}), {entry['passed']} passed"


def _table(run, summary: dict, per_profile: dict[str, dict]) -> str:
    counts = {status: sum(s.status == status for s in run.samples) for status in ("invalid", "failed")}
    stopped = {"done": "", "cancelled": ", cancelled", "budget": ", stopped by budget.max_wall_s"}[run.stopped]
    lines = [
        f"{run.campaign.spec.name}: {summary['samples']} of {run.campaign.samples} samples{stopped} in {summary['wall_s']:.1f} s "
        f"on {run.workers} workers ({summary['valid']} valid, {counts['invalid']} invalid, {counts['failed']} failed)",
        f"pass probability {_interval(summary)}",
        *(f"  {label}: {_interval(entry)}" for label, entry in per_profile.items()),
    ]
    params = list(run.campaign.parameter_names)
    width = max([len("metric"), *(len(name) for name in summary["metrics"])])
    lines += [
        "",
        f"{'metric':<{width}} {'p5':>10} {'p50':>10} {'p95':>10}  rank correlation | first-order index, with " + ", ".join(params),
    ]
    for name, pct in summary["metrics"].items():
        rho = "  ".join(f"{_fmt(summary['sensitivity'][name][key], '+.2f'):>6}" for key in params)
        index = "  ".join(f"{_fmt(summary['sensitivity_index'][name][key], '.2f'):>5}" for key in params)
        lines.append(f"{name:<{width}} {_fmt(pct['p5']):>10} {_fmt(pct['p50']):>10} {_fmt(pct['p95']):>10}  {rho} | {index}")
    if "designs" in summary:
        front = set(summary["pareto"])
        width = max(len(row["design"]) for row in summary["designs"]) if summary["designs"] else 6
        lines += ["", f" {'design':<{width}} {'cost':>9} {'margin':>7}  verdict (* on the Pareto front of margin against cost)"]
        for row in summary["designs"]:
            verdict = "pass" if row["passed"] else "fails " + ", ".join(row["failed_profiles"])
            mark = "*" if row["index"] in front else " "
            lines.append(f"{mark}{row['design']:<{width}} {row['cost']:>9.0f} {_fmt(row['margin'], '+.3f'):>7}  {verdict}")
    invalid = [s for s in run.samples if s.status != "ok"][:5]
    lines += [f"sample {s.index} {s.status}: {s.reason}" for s in invalid]
    return "\n".join(lines)


def _progress(done: int, total: int) -> None:
    print(f"\r{done}/{total} samples", end="" if done < total else "\n", file=sys.stderr, flush=True)


def _write_samples(path: Path, run) -> None:
    """Every sample of the run as CSV or Parquet, by the file's suffix."""
    from loadsim.exports.campaignsamples import SampleColumns, csv_blocks, write_parquet

    graded = next((s for s in run.samples if s.status == "ok"), None)
    columns = SampleColumns.of(run.campaign.sizing, graded, run.campaign.parameter_names)
    try:
        if path.suffix.lower() == ".parquet":
            write_parquet(path, columns, run.samples)
        else:
            with path.open("wb") as out:
                out.writelines(csv_blocks(columns, run.samples))
    except OSError as exc:
        raise ConfigError(f"--out {path}: {exc.strerror or exc}") from None


def run_command(args) -> tuple[dict, str]:
    from loadsim.campaigns import load_campaign
    from loadsim.campaigns.execute import run_campaign
    from loadsim.campaigns.summary import profile_pass, summarize

    if args.out is not None and args.out.suffix.lower() not in OUT_SUFFIXES:
        raise ConfigError(f"--out {args.out}: give a file ending in {' or '.join(OUT_SUFFIXES)}")
    campaign = load_campaign(args.spec)
    if args.samples is not None:
        campaign = campaign.with_samples(args.samples)
    interrupted: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: interrupted.append(signum))
    try:
        run = run_campaign(
            campaign,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=None if args.json else _progress,
            cancelled=lambda: bool(interrupted),
        )
    finally:
        signal.signal(signal.SIGINT, previous)
    summary = summarize(run)
    if args.out is not None:
        _write_samples(args.out, run)
    return summary, _table(run, summary, profile_pass(run))


def tolerance_check(bench, profile, spec: str, samples: int | None, margin_fraction: float) -> tuple[dict, str]:
    """``check --tolerances SPEC``: the profile on plausible benches drawn from a campaign file's
    parameters (its seed too) or a shipped campaign's, and its line of text."""
    from pydantic import ValidationError

    from loadsim.campaigns.spec import CampaignSpec
    from loadsim.campaigns.tolerance import DEFAULT_SAMPLES, Tolerances, check_with_tolerances
    from loadsim.errors import describe_validation_error
    from loadsim.plans.schema import read_document

    path = Path(spec)
    try:
        if path.suffix.lower() in (".yaml", ".yml", ".json"):
            campaign = CampaignSpec.model_validate(read_document(path, "campaign"))
            if not campaign.parameters:
                raise ConfigError(f"{path.name}: a sizing study has no tolerances (give a Monte Carlo study's parameters)")
            source = {"parameters": campaign.parameters, "seed": campaign.seed}
        else:
            source = {"campaign": spec}
        tolerances = Tolerances.model_validate({**source, "samples": DEFAULT_SAMPLES if samples is None else samples})
    except ValidationError as exc:
        raise ConfigError(f"--tolerances {spec}: {describe_validation_error(exc)}") from None
    try:
        result = check_with_tolerances(bench, profile, tolerances, margin_fraction)
    except ConfigError as exc:
        raise ConfigError(f"--tolerances {spec}: {exc}") from None
    lo, hi = result["feasible_fraction_ci95"]
    text = (
        f"feasible on {_fmt(100 * result['feasible_fraction'], '.1f')} % of {result['valid']} plausible benches "
        f"(95 % CI {_fmt(100 * lo, '.1f')} .. {_fmt(100 * hi, '.1f')} %; {result['source']}, seed {result['seed']}); "
        f"the parameter that matters most: {result['most_important']}"
    )
    return result, text
