"""loadsim: operator console for electro-hydraulic load simulators."""

import hashlib
import os
from pathlib import Path

__version__ = "0.1.0"


def _compiled_cache_dir() -> Path:
    """A numba cache directory keyed by the package's source.

    numba invalidates a cached function only when its own file changes, not when a function
    it calls in another module does; keying the whole cache on every source file keeps an
    edited or upgraded installation from running stale machine code.
    """
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    base = Path(os.environ.get("LOADSIM_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "loadsim")
    return base / f"numba-{digest.hexdigest()[:16]}"


os.environ["NUMBA_CACHE_DIR"] = str(_compiled_cache_dir())
