"""What each command's start imports: the heavy libraries only where they are used."""

import json
import os
import subprocess
import sys

from tests.conftest import REPO

CHIRP = REPO / "profiles" / "thesis" / "force-tracking-chirp.yaml"
HEAVY = ("numba", "pydantic", "pydantic_settings", "yaml", "numpy", "scipy", "scipy.linalg", "scipy.signal", "control", "matplotlib")

_PROBE = """
import contextlib, io, json, sys
from loadsim.cli.main import main
with contextlib.redirect_stdout(io.StringIO()):
    try:
        main(sys.argv[1:])
    except SystemExit:
        pass
print(json.dumps([name for name in {heavy!r} if name in sys.modules]))
"""


def _imported(*args: str) -> set[str]:
    out = subprocess.run([sys.executable, "-c", _PROBE.format(heavy=HEAVY), *map(str, args)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.splitlines()[-1]))


def test_help_imports_no_heavy_library():
    """``loadsim --help`` (and a command's ``--help``) stays on the standard library."""
    assert _imported("--help") == set()
    assert _imported("simulate", "--help") == set()


def test_simulate_imports_no_plotting_linear_algebra_or_control():
    """``loadsim simulate`` needs numba, numpy, pydantic and yaml; not python-control, scipy (not
    even for numba's check of its version), nor any plotting library."""
    imported = _imported("simulate", CHIRP)
    assert {"numba", "numpy", "pydantic", "yaml"} <= imported
    assert imported.isdisjoint({"control", "matplotlib", "scipy", "scipy.linalg", "scipy.signal", "pydantic_settings"}), imported


#: Modules that only numba's CPU-target refresh imports (its typing and lowering registries).
_REGISTRIES = ("numba.np.polynomial", "numba.cpython.setobj", "numba.typed.typedlist", "numba.misc.gdb_hook")


def test_simulate_loads_its_compiled_code_without_refreshing_numbas_target():
    """With numba's cache warm, ``loadsim simulate`` loads machine code only: the registries that
    numba's refresh imports (a fifth of a second) wait for a compile that never comes."""
    _imported("simulate", CHIRP)  # warm the cache
    out = subprocess.run(
        [sys.executable, "-c", _PROBE.format(heavy=_REGISTRIES), "simulate", str(CHIRP)], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.splitlines()[-1]) == []


_COMPILE_AFTER_LOAD = """
import contextlib, io, json, sys
import numpy as np
from loadsim.cli.main import main
from loadsim.compiled import njit
with contextlib.redirect_stdout(io.StringIO()):
    main(["simulate", sys.argv[1]])

@njit
def distinct_convolved(a, b):
    return len(set(np.convolve(a, b))), np.convolve(a, b)

count, values = distinct_convolved(np.array([1.0, 2.0]), np.array([1.0, 1.0]))
print(json.dumps([count, values.tolist(), "scipy.linalg" in sys.modules]))
"""


def test_a_compile_after_cached_loads_refreshes_numbas_target_with_its_probes_hidden():
    """The deferred refresh happens at the first compile: a new function using sets and
    ``np.convolve`` compiles and runs after ``simulate`` loaded from the cache, and numba's BLAS
    probe stays hidden (scipy.linalg not imported)."""
    out = subprocess.run([sys.executable, "-c", _COMPILE_AFTER_LOAD, str(CHIRP)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.splitlines()[-1]) == [3, [1.0, 3.0, 2.0], False]


_THREADS = """
import contextlib, io, os, sys
from loadsim.cli.main import main
with contextlib.redirect_stdout(io.StringIO()):
    main(["simulate", sys.argv[1]])
print(len(os.listdir("/proc/self/task")))
"""


def test_simulate_runs_on_one_thread():
    """``loadsim simulate`` starts no BLAS thread pool (numpy's OpenBLAS would start one thread per
    core as it loads) unless ``OPENBLAS_NUM_THREADS`` asks for one."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", _THREADS, str(CHIRP)], capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == "1"
    if os.cpu_count() > 1:  # the user's own setting wins
        asked = subprocess.run(
            [sys.executable, "-c", _THREADS, str(CHIRP)],
            capture_output=True,
            text=True,
            timeout=300,
            env=dict(env, OPENBLAS_NUM_THREADS="2"),
        )
        assert asked.returncode == 0, asked.stderr
        assert asked.stdout.split()[-1] == "2"
