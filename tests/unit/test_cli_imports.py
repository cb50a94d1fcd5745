"""What each command's start imports: the heavy libraries only where they are used."""

import json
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
    """``loadsim simulate`` needs numba, numpy, pydantic and yaml; not python-control, scipy's
    linear algebra or signal processing, nor any plotting library."""
    imported = _imported("simulate", CHIRP)
    assert {"numba", "numpy", "pydantic", "yaml"} <= imported
    assert imported.isdisjoint({"control", "matplotlib", "scipy.linalg", "scipy.signal", "pydantic_settings"}), imported
