"""Each sample's parameter values, drawn reproducibly (a sizing study's are its combinations),
and the bench they make: sample i's generator is the numpy SeedSequence of the campaign's seed
with spawn key (i,), the i-th child that ``SeedSequence(seed).spawn`` would give, so its values
do not depend on the worker count, the batch size or which samples ran before it."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import ValidationError

from loadsim.campaigns.spec import Campaign, Distribution
from loadsim.errors import ConfigError, describe_validation_error
from loadsim.physics.bench import BenchConfig, merge

__all__ = ["bench_with", "draw", "sample_generator", "sample_parameters", "sample_seed"]


def sample_generator(seed: int, index: int) -> np.random.Generator:
    """The generator of sample ``index`` of a campaign seeded with ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index,)))


def sample_seed(seed: int, index: int) -> int:
    """Sample ``index``'s own seed as stored with it: 63 bits of its SeedSequence's state (it
    names the sample's stream; the stream itself is :func:`sample_generator` of the campaign's seed and the index)."""
    return int(np.random.SeedSequence(seed, spawn_key=(index,)).generate_state(1, np.uint64)[0] >> np.uint64(1))


def sample_parameters(campaign: Campaign, index: int) -> dict[str, float]:
    """Sample ``index``'s value of every parameter: one uniform draw per parameter, in the
    specification's order, through the parameter's inverse CDF; for a sizing study, its
    combination's values."""
    if campaign.sizing:
        return campaign.design(index).values
    return draw(campaign.spec.parameters, campaign.nominals, campaign.spec.seed, index)


def draw(parameters: Mapping[str, Distribution], nominals: Mapping[str, float], seed: int, index: int) -> dict[str, float]:
    """Sample ``index``'s value of each parameter (seeded with ``seed``): one uniform draw per
    parameter, in order, through its distribution's inverse CDF about its nominal."""
    fractions = sample_generator(seed, index).random(len(parameters))
    return {key: dist.quantile(float(u), nominals[key]) for (key, dist), u in zip(parameters.items(), fractions)}


def _nested(values: Mapping[str, float]) -> dict[str, Any]:
    """``{"supply.pressure_mpa": 12.1}`` as ``{"supply": {"pressure_mpa": 12.1}}``."""
    nested: dict[str, Any] = {}
    for key, value in values.items():
        *sections, last = key.split(".")
        target = nested
        for section in sections:
            target = target.setdefault(section, {})
        target[last] = value
    return nested


def bench_with(base: dict[str, Any], values: Mapping[str, float]) -> BenchConfig:
    """The bench ``base`` (as data) with a sample's values; ConfigError naming the key when they make no bench."""
    try:
        return BenchConfig.model_validate(merge(base, _nested(values)))
    except ValidationError as exc:
        raise ConfigError(describe_validation_error(exc)) from None
