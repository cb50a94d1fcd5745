"""Each sample's parameter values, drawn reproducibly (a sizing study's are its combinations): sample i's generator is the numpy
SeedSequence of the campaign's seed with spawn key (i,), the i-th child that
``SeedSequence(seed).spawn`` would give, so its values do not depend on the worker count,
the batch size or which samples ran before it."""

from __future__ import annotations

import numpy as np

from loadsim.campaigns.spec import Campaign

__all__ = ["sample_generator", "sample_parameters", "sample_seed"]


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
    fractions = sample_generator(campaign.spec.seed, index).random(len(campaign.spec.parameters))
    return {key: dist.quantile(float(u), campaign.nominals[key]) for (key, dist), u in zip(campaign.spec.parameters.items(), fractions)}
