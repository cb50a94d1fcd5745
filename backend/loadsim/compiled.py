"""The one door to numba: its cache directory is set before numba is first imported.

numba invalidates a cached function only when its own file changes, not when a function it
calls in another module does; keying the whole cache on every source file of the package keeps
an edited or upgraded installation from running stale machine code. Commands that compile
nothing (``loadsim --help``, the API's routes) never pay for hashing the sources.

numba refreshes its CPU target (imports and installs every typing and lowering registry, about
a fifth of a second) before anything is compiled or loaded from the cache, although loading
machine code from the cache needs only its runtime. Here the runtime is started at import and
the refresh waits for the first compile (a command that only loads from the cache, such as
``loadsim simulate`` with the cache warm, never pays it).

Three optional probes are settled once, at import, with their targets hidden: numba's import
checks scipy's version (importing scipy), its array library imports scipy.linalg to look for a
BLAS (about half a second, numpy.f2py included) and its typing imports cffi (with pycparser).
loadsim's compiled code uses neither, so numba then uses its own inner product in
``np.convolve``/``np.correlate`` and types no cffi functions; its linear algebra, typed later,
still imports the BLAS it needs. Nothing is hidden after this module's import, so no other
thread's import can meet a hidden module.

:func:`store_release` is the one memory-ordering primitive compiled code needs: a writer
publishing rows to readers in other processes (the trace ring's counter). :func:`entry`
calls a compiled function without numba's per-call type dispatch, which costs more than
the real-time tick's whole computation when the arguments include parameter tuples.
"""

import hashlib
import os
import sys
from contextlib import contextmanager
from pathlib import Path

__all__ = ["entry", "njit", "store_release", "structref", "types"]


def _compiled_cache_dir() -> Path:
    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    base = Path(os.environ.get("LOADSIM_CACHE_DIR") or Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "loadsim")
    return base / f"numba-{digest.hexdigest()[:16]}"


@contextmanager
def _probes_hidden(*names: str):
    """Imports of ``names`` fail at once (those already imported stay)."""
    hidden = [name for name in names if name not in sys.modules]
    for name in hidden:
        sys.modules[name] = None
    try:
        yield
    finally:
        for name in hidden:
            del sys.modules[name]


def _load_numba() -> None:
    """Import numba with its optional probes settled as absent and start its runtime; its CPU
    target's refresh waits for the first compile."""
    with _probes_hidden("scipy", "scipy.linalg.cython_blas", "cffi"):
        from numba.core.caching import Cache
        from numba.core.registry import cpu_target
        from numba.core.runtime import rtsys
        from numba.core.typing import cffi_utils  # noqa: F401  (its cffi probe, once)
        from numba.np import arraymath  # noqa: F401  (its BLAS probe, once)

    if not all(hasattr(Cache, name) for name in ("_load_overload", "_guard_against_spurious_io_errors")):
        return  # a numba whose cache is built otherwise: its own load, refresh included

    def load_overload(cache, sig, target_context):
        """numba's ``Cache.load_overload`` without its refresh of ``target_context``."""
        with cache._guard_against_spurious_io_errors():
            return cache._load_overload(sig, target_context)

    Cache.load_overload = load_overload
    rtsys.initialize(cpu_target.target_context)  # all that machine code loaded from the cache needs of the refresh


os.environ["NUMBA_CACHE_DIR"] = str(_compiled_cache_dir())
_load_numba()

from numba import njit, types  # noqa: E402  (after the cache directory is set)
from numba.core import cgutils  # noqa: E402
from numba.experimental import structref  # noqa: E402
from numba.extending import intrinsic  # noqa: E402


@intrinsic
def store_release(typingctx, array, index, value):
    """``array[index] = value`` as an atomic store with release ordering (compiled code only).

    Every load and store before it, in program order, becomes visible to another thread or
    process before this value does: neither the compiler nor the processor (x86-64 or
    ARM64) may move them after it. A reader that sees the value therefore sees them too.
    """
    if not isinstance(array, types.Array) or not isinstance(index, types.Integer) or array.ndim != 1:
        return None
    sig = types.void(array, index, value)

    def codegen(context, builder, signature, args):
        array_type, _, value_type = signature.args
        ary = context.make_array(array_type)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, array_type, ary, [args[1]], wraparound=False)
        item = context.cast(builder, args[2], value_type, array_type.dtype)
        builder.store_atomic(item, ptr, "release", align=array_type.dtype.bitwidth // 8)

    return sig, codegen


#: The entries found so far, by function and argument types: numba's own look-up of a compiled
#: signature costs some 30 us, and the worker asks for its entries again at every command.
_ENTRIES: dict[tuple, object] = {}


def entry(function, *args):
    """The machine code of ``function`` (an ``@njit`` dispatcher) for the types of ``args``.

    It is compiled, or loaded from the cache, here (``args`` are only typed, not passed);
    calling the entry skips the type resolution of every call and only converts the
    arguments. The caller must pass arguments of exactly these types on every call: the
    same arrays (or arrays of the same dtype, layout and dimensions), tuples of the same
    types, and Python ``bool``, ``int`` or ``float`` scalars where ``args`` had them.
    """
    signature = tuple(function.typeof_pyval(arg) for arg in args)
    key = (function, signature)
    found = _ENTRIES.get(key)
    if found is None:
        found = _ENTRIES[key] = function.compile(signature)
    return found
