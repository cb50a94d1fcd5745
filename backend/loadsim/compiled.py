"""The one door to numba: its cache directory is set before numba is first imported.

numba invalidates a cached function only when its own file changes, not when a function it
calls in another module does; keying the whole cache on every source file of the package keeps
an edited or upgraded installation from running stale machine code. Commands that compile
nothing (``loadsim --help``, the API's routes) never pay for hashing the sources.
"""

import hashlib
import os
from pathlib import Path

__all__ = ["njit"]


def _compiled_cache_dir() -> Path:
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    base = Path(os.environ.get("LOADSIM_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "loadsim")
    return base / f"numba-{digest.hexdigest()[:16]}"


os.environ["NUMBA_CACHE_DIR"] = str(_compiled_cache_dir())

from numba import njit  # noqa: E402  (after the cache directory is set)
