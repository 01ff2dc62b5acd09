"""Counter-based randomness: the threshold of the r-th reset of spring n is a pure
function of ``(seed, n, r)``.

Construction (SplitMix64 streams, Steele et al. 2014):

* ``seed_key = mix64(seed XOR C_SEED)``;
* spring ``n`` owns the stream key ``h_n = mix64(seed_key + (n+1)*GOLDEN)``;
* its r-th draw is ``mix64(h_n + (r+1)*GOLDEN)``, the r-th output of a SplitMix64
  generator seeded with ``h_n``;
* the top 53 bits give ``u = (z >> 11 + 0.5) / 2**53``, in the open interval (0, 1).

Because ``u > 0``, a fresh threshold is strictly above ``g0*j``; with ``g0 == f0``
a reset spring is never at its threshold.  Engines that process failures in any
order therefore draw identical thresholds.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .jit import ALLOC_KERNEL, INLINE_KERNEL

MASK64 = (1 << 64) - 1
GOLDEN_INT = 0x9E3779B97F4A7C15
MIX1_INT = 0xBF58476D1CE4E5B9
MIX2_INT = 0x94D049BB133111EB
SEED_SALT_INT = 0x5DEECE66D1A4F2B3

_GOLDEN = np.uint64(GOLDEN_INT)
_MIX1 = np.uint64(MIX1_INT)
_MIX2 = np.uint64(MIX2_INT)
_SALT = np.uint64(SEED_SALT_INT)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ONE = np.uint64(1)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@njit(**INLINE_KERNEL)
def mix64(z: np.uint64) -> np.uint64:
    """SplitMix64 finaliser (a bijection of uint64)."""
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    return z ^ (z >> _S31)


@njit(**INLINE_KERNEL)
def seed_key(seed: np.uint64) -> np.uint64:
    """Whitened seed; computed once per simulator."""
    return mix64(seed ^ _SALT)


@njit(**INLINE_KERNEL)
def counter_uniform(key: np.uint64, n: np.int64, r: np.int64) -> float:
    """Uniform draw in (0, 1) for reset ``r`` of spring ``n`` under ``key = seed_key(seed)``."""
    stream = mix64(key + (np.uint64(n) + _ONE) * _GOLDEN)
    z = mix64(stream + (np.uint64(r) + _ONE) * _GOLDEN)
    return (float(z >> _S11) + 0.5) * _INV53


@njit(**INLINE_KERNEL)
def threshold_draw(key: np.uint64, n: np.int64, r: np.int64, low: float, span: float) -> float:
    """Threshold of spring ``n`` after its ``r``-th reset: ``low + span*u`` with ``u = counter_uniform``.

    The fast engine draws failure compressions (``low = theta_low``, ``span = theta_span``),
    the reference engine force thresholds (``low = g0*j``, ``span = (g1-g0)*j``).
    """
    return low + span * counter_uniform(key, n, r)


@njit(**INLINE_KERNEL)
def normal_pair(key: np.uint64, n: np.int64, r: np.int64) -> tuple[float, float]:
    """Two independent standard normal draws (Box-Muller) from draw ``r`` of streams ``n`` and ``n + 1``.

    The springs use streams ``0..N-1``; the task's sensor noise uses stream ``N`` and ``N + 1``.
    """
    radius = math.sqrt(-2.0 * math.log(counter_uniform(key, n, r)))
    angle = 2.0 * math.pi * counter_uniform(key, n + 1, r)
    return radius * math.cos(angle), radius * math.sin(angle)


#: The largest magnitude a ``normal_pair`` draw reaches: ``sqrt(-2 log u)`` at the smallest ``counter_uniform``,
#: ``0.5/2**53`` (about 8.65): what bounds the sensor's noise in a saved history.
NORMAL_MAX = math.sqrt(-2.0 * math.log(0.5 / 2.0**53))


@njit(**ALLOC_KERNEL)  # allocates its result: keeps reference counting
def threshold_draws(key: np.uint64, rcount: np.ndarray, low: np.ndarray, span: np.ndarray) -> np.ndarray:
    """Every spring's current threshold, ``threshold_draw(key, n, rcount[n], low[n], span[n])``."""
    out = np.empty(rcount.shape[0], dtype=np.float64)
    for n in range(rcount.shape[0]):
        out[n] = threshold_draw(key, n, rcount[n], low[n], span[n])
    return out


@njit(**ALLOC_KERNEL)  # allocates its result: keeps reference counting
def counter_uniform_array(key: np.uint64, n: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Vectorised ``counter_uniform`` over equal-length int64 arrays ``n`` and ``r``."""
    out = np.empty(n.shape[0], dtype=np.float64)
    for i in range(n.shape[0]):
        out[i] = counter_uniform(key, n[i], r[i])
    return out


# ----------------------------------------------------------- pure-Python twin
def _mix64_py(z: int) -> int:
    z = ((z ^ (z >> 30)) * MIX1_INT) & MASK64
    z = ((z ^ (z >> 27)) * MIX2_INT) & MASK64
    return z ^ (z >> 31)


def counter_uniform_py(seed: int, n: int, r: int) -> float:
    """Pure-Python transcription of :func:`counter_uniform`, used as a test oracle."""
    key = _mix64_py((seed ^ SEED_SALT_INT) & MASK64)
    stream = _mix64_py((key + (n + 1) * GOLDEN_INT) & MASK64)
    z = _mix64_py((stream + (r + 1) * GOLDEN_INT) & MASK64)
    return ((z >> 11) + 0.5) / 2.0**53


def seed_key_py(seed: int) -> int:
    """Pure-Python :func:`seed_key`."""
    return _mix64_py((seed ^ SEED_SALT_INT) & MASK64)
