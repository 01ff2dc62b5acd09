"""Compilation options shared by the engine kernels.

``KERNEL`` turns off numba's reference counting (the private ``_nrt=False``
flag, stable since numba 0.4x): with it on, every array handed to a helper in
the event loop costs an atomic increment and decrement, which profiling showed
to be about 60% of the fast engine's time.  It is safe only for kernels that
neither allocate nor return arrays, as these do: they work on arrays their
caller owns.  Functions that allocate use ``ALLOC_KERNEL``.

Every kernel must take its options from here: ``cache`` is on only when
:mod:`jam_env._cache` found a writable directory, and that module keys the
cache by the whole package's sources (a literal ``cache=True`` elsewhere would
bypass the fallback when no directory is writable).
"""

from __future__ import annotations

import numba

from .._cache import CACHE_DIR

if numba.config.DISABLE_JIT:
    # The kernels are built on compiled-only features (typed record fields, ``.py_func``, explicit
    # signatures): in numba's pure-Python mode they would fail later, deep inside the first step.
    raise ImportError("jam_env needs numba's compiler, and NUMBA_DISABLE_JIT is set (numba.config.DISABLE_JIT "
                      "is true); unset it to import jam_env")

CACHE = CACHE_DIR is not None
KERNEL = {"cache": CACHE, "_nrt": False}
INLINE_KERNEL = {"cache": CACHE, "_nrt": False, "inline": "always"}
ALLOC_KERNEL = {"cache": CACHE}


def compiled_function(kernel, args: tuple):
    """``kernel``'s compiled function for the types of ``args``, compiled (or loaded from the cache) now.

    Calling it skips the dispatcher's resolution of every argument's type on every call, which costs
    about 0.1 us for each structured array (the task, media and outputs records): a tenth of the
    single environment's kernel call.  Numba does not check the arguments it is then given, so it
    must only ever be called with arguments of these types, as the single env's fixed arrays are.
    """
    import numba

    return kernel.compile(tuple(numba.typeof(a) for a in args))
