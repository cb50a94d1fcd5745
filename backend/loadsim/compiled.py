"""The one door to numba: its cache directory is set before numba is first imported.

numba invalidates a cached function only when its own file changes, not when a function it
calls in another module does; keying the whole cache on every source file of the package keeps
an edited or upgraded installation from running stale machine code. Commands that compile
nothing (``loadsim --help``, the API's routes) never pay for hashing the sources.

numba loads its CPU target the first time anything is compiled or loaded from the cache, and
two optional probes cost most of that: its array library imports scipy.linalg to look for a
BLAS (about half a second, numpy.f2py included) and its typing imports cffi (with pycparser).
loadsim's compiled code uses neither, so the target is loaded here with both hidden: numba
then uses its own inner product in ``np.convolve``/``np.correlate`` and types no cffi
functions; its linear algebra, typed later, still imports the BLAS it needs.
"""

import hashlib
import os
import sys
from pathlib import Path

__all__ = ["njit"]


def _compiled_cache_dir() -> Path:
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    base = Path(os.environ.get("LOADSIM_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "loadsim")
    return base / f"numba-{digest.hexdigest()[:16]}"


def _load_cpu_target() -> None:
    """Load numba's CPU target with its optional BLAS and cffi probes skipped."""
    hidden = [name for name in ("scipy.linalg.cython_blas", "cffi") if name not in sys.modules]
    for name in hidden:
        sys.modules[name] = None  # an import of it now fails at once
    try:
        from numba.core.registry import cpu_target

        cpu_target.target_context.refresh()
    finally:
        for name in hidden:
            del sys.modules[name]


os.environ["NUMBA_CACHE_DIR"] = str(_compiled_cache_dir())
_load_cpu_target()

from numba import njit  # noqa: E402  (after the cache directory is set)
