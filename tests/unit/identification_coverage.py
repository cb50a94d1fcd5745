"""Coverage of the estimator's 95 % intervals over noise seeds (issue 14's done-when).

Two fits per seed, on records simulated with sensor noise on benches 10-20 % off the shipped
ones, each fitted from the shipped bench with the controller designed from it:

- closed loop, the shipped bench: a 4 s force chirp (1 kN, 0.5-20 Hz) and a 4 s
  disturbance-rejection sweep (5 mm, 1-5 Hz) for bandwidth, rated flow, supply, spring and
  viscous friction;
- open loop, the free piston: a 4 s valve chirp (1.5 V, 1-40 Hz) for the flow ratio per
  direction and Coulomb friction (started at 100 N, since the shipped bench has none).

And one fit per seed of the active test article's four keys (:func:`article_fit_seed`, 8 seeds,
asserted in tests/unit/test_active_article.py).

``python -m tests.unit.identification_coverage`` prints the table of docs/identification.md.
"""

from __future__ import annotations

import statistics
from concurrent.futures import ProcessPoolExecutor

from loadsim.analysis.estimate import FitRecord, estimate
from loadsim.analysis.predict import predict
from loadsim.physics.bench import load_bench
from loadsim.profiles import Profile
from tests.conftest import BENCHES
from tests.unit.test_active_article import ARTICLE_DISTURBANCE, ARTICLE_SWEEP, _article
from tests.unit.test_active_article import START as ARTICLE_START
from tests.unit.test_active_article import TRUE as ARTICLE_TRUE
from tests.unit.test_active_article import _bench as _metu
from tests.unit.test_estimate import CHIRP, DISTURBANCE, TRUTH, _bench, _record

FREE_PISTON = BENCHES / "metu-2014-free-piston.yaml"
#: The open-loop truth on the free piston, and the positive start Coulomb friction needs.
OPEN_TRUTH = {"valve.flow_ratio_extension": 0.9, "valve.flow_ratio_retraction": 1.1, "cylinder.coulomb_friction_n": 150.0}
OPEN_START = ["cylinder.coulomb_friction_n=100"]
VALVE_CHIRP = Profile.model_validate({
    "name": "short open-loop valve chirp", "mode": "open_loop", "fade_in_s": 0.5, "fade_out_s": 0.5,
    "reference": [{"type": "chirp", "duration_s": 4, "amplitude": 1.5, "start_hz": 1, "end_hz": 40, "sweep": "logarithmic"}],
})  # fmt: skip
SEEDS = 20
ARTICLE_SEEDS = 8


def fit_seed(seed: int) -> dict[str, tuple[float, float, float, float]]:
    """Per key: (truth, estimate, lower, upper) of both fits on noise seed ``seed``."""
    start = load_bench()
    closed = [
        FitRecord(_record(_bench(TRUTH, seed=2 * seed + offset), start, profile), profile.name, False)
        for offset, profile in ((1, CHIRP), (2, DISTURBANCE))
    ]
    truth = load_bench(FREE_PISTON, [f"{key}={value}" for key, value in OPEN_TRUTH.items()] + [f"simulation.seed={seed + 1}"])
    opened = [FitRecord(predict(truth, VALVE_CHIRP), VALVE_CHIRP.name, True)]
    out = {}
    for bench, records, keys in ((start, closed, TRUTH), (load_bench(FREE_PISTON, OPEN_START), opened, OPEN_TRUTH)):
        for key, estimate_ in estimate(bench, records, list(keys))["parameters"].items():
            out[key] = (keys[key], estimate_["value"], *estimate_["ci95"])
    return out


def article_fit_seed(seed: int) -> dict[str, tuple[float, float, float, float]]:
    """Per active-article key: (truth, estimate, lower, upper) on noise seed ``seed``, fitted from
    starts 15-25 % off (tests/unit/test_active_article.py's TRUE and START)."""
    truth = _metu(*_article(ARTICLE_TRUE), f"simulation.seed={seed + 1}")
    records = [FitRecord(predict(truth, profile), profile.name, False) for profile in (ARTICLE_SWEEP, ARTICLE_DISTURBANCE)]
    result = estimate(_metu(*_article(ARTICLE_START)), records, [f"test_article.{key}" for key in ARTICLE_TRUE])
    return {key: (ARTICLE_TRUE[key.split(".")[1]], fitted["value"], *fitted["ci95"]) for key, fitted in result["parameters"].items()}


def fit_seeds(seeds: int = SEEDS, workers: int = 2) -> list[dict[str, tuple[float, float, float, float]]]:
    """:func:`fit_seed` over ``seeds`` noise seeds in a pool of ``workers`` processes."""
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(fit_seed, range(seeds)))


def summary(fits: list[dict]) -> dict[str, dict[str, float]]:
    """Per key: mean and largest error, median half-width (upper half over the estimate) and coverage count."""
    rows = {}
    for key in fits[0]:
        errors = [value / truth - 1 for truth, value, _, _ in (fit[key] for fit in fits)]
        rows[key] = {
            "mean_error": statistics.fmean(errors),
            "largest_error": max(abs(e) for e in errors),
            "half_width": statistics.median(hi / value - 1 for _, value, _, hi in (fit[key] for fit in fits)),
            "covered": sum(lo <= truth <= hi for truth, _, lo, hi in (fit[key] for fit in fits)),
        }
    return rows


def table(rows: dict[str, dict[str, float]], seeds: int = SEEDS) -> str:
    """The markdown table of docs/identification.md."""
    lines = ["| parameter | error: mean, largest | interval half-width (median) | interval covers the truth |", "|---|---|---|---|"]
    for key, row in rows.items():
        lines.append(
            f"| `{key}` | {row['mean_error']:+.3%}, {row['largest_error']:.3%} | {row['half_width']:.3%} | {row['covered']} of {seeds} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(summary(fit_seeds())))
    print()
    print(table(summary([article_fit_seed(seed) for seed in range(ARTICLE_SEEDS)]), ARTICLE_SEEDS))
