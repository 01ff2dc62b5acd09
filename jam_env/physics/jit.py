"""Compilation options shared by the engine kernels.

``KERNEL`` turns off numba's reference counting (the private ``_nrt=False``
flag, stable since numba 0.4x): with it on, every array handed to a helper in
the event loop costs an atomic increment and decrement, which profiling showed
to be about 60% of the fast engine's time.  It is safe only for kernels that
neither allocate nor return arrays, as these do: they work on arrays their
caller owns.  Functions that allocate use plain ``njit(cache=True)``.
"""

from __future__ import annotations

KERNEL = {"cache": True, "_nrt": False}
INLINE_KERNEL = {"cache": True, "_nrt": False, "inline": "always"}
