"""Fixtures shared by every suite."""

from pathlib import Path

import pytest

from loadsim.physics.bench import BenchConfig, load_bench

REPO = Path(__file__).resolve().parents[1]
BENCHES = REPO / "profiles" / "benches"


@pytest.fixture(scope="session")
def bench() -> BenchConfig:
    """The shipped thesis bench (8 kg moving mass, 1130 N/mm, compliant test article)."""
    return load_bench(BENCHES / "metu-2014.yaml")


@pytest.fixture(scope="session")
def rigid_bench() -> BenchConfig:
    """The shipped bench against a rigid test article."""
    return load_bench(BENCHES / "metu-2014.yaml", ["test_article.model=rigid"])


@pytest.fixture(scope="session")
def free_piston() -> BenchConfig:
    """The open-loop validation bench: 3 kg bare piston, spring uncoupled."""
    return load_bench(BENCHES / "metu-2014-free-piston.yaml")
