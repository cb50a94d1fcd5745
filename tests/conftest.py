"""Fixtures shared by every suite."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from loadsim.physics.bench import BenchConfig, load_bench
from loadsim.profiles import FMU_DIRS_ENV

REPO = Path(__file__).resolve().parents[1]
BENCHES = REPO / "profiles" / "benches"


@pytest.fixture(scope="session", autouse=True)
def fmus_from_temporary_directories(tmp_path_factory):
    """The FMUs tests build live in pytest's temporary directories: those are allowed beside the
    library, in this process and in the servers and workers it starts (they inherit it)."""
    before = os.environ.get(FMU_DIRS_ENV)
    os.environ[FMU_DIRS_ENV] = str(tmp_path_factory.getbasetemp().resolve())
    yield
    if before is None:
        del os.environ[FMU_DIRS_ENV]
    else:
        os.environ[FMU_DIRS_ENV] = before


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


def _build_fmu(tmp_path_factory, name: str, fmi: str) -> Path:
    out = tmp_path_factory.mktemp("fmu") / name
    subprocess.run([sys.executable, str(REPO / "profiles" / "hil" / "fmu-src" / "build_fmu.py"), str(out), "--fmi", fmi], check=True)
    return out


@pytest.fixture(scope="session")
def spring_fmu(tmp_path_factory) -> Path:
    """The example spring-damper FMU (FMI 2.0 co-simulation), built from its C source in
    profiles/hil/fmu-src with gcc into a temporary directory."""
    return _build_fmu(tmp_path_factory, "spring-damper.fmu", "2")


@pytest.fixture(scope="session")
def spring_fmu3(tmp_path_factory) -> Path:
    """The same spring-damper as an FMI 3.0 co-simulation FMU, built the same way."""
    return _build_fmu(tmp_path_factory, "spring-damper-fmi3.fmu", "3")
