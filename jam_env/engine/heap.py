"""Binary min-heap over (key, index) pairs, stored in two parallel arrays.

Ties on ``key`` are broken by the smaller ``index``, so the order of failures
(and hence everything that depends on it) is fully deterministic.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .jit import INLINE_KERNEL, KERNEL


@njit(**INLINE_KERNEL)
def _before(key_a, idx_a, key_b, idx_b):
    return key_a < key_b or (key_a == key_b and idx_a < idx_b)


@njit(**INLINE_KERNEL)
def _put(keys, idx, pos, key, index):
    """Entry ``pos`` becomes ``(key, index)``."""
    keys[pos] = key
    idx[pos] = index


@njit(**KERNEL)
def heap_push(keys, idx, size, key, index):
    """Insert ``(key, index)``; returns the new size."""
    pos = size
    while pos > 0:
        parent = (pos - 1) >> 1
        if not _before(key, index, keys[parent], idx[parent]):
            break
        _put(keys, idx, pos, keys[parent], idx[parent])
        pos = parent
    _put(keys, idx, pos, key, index)
    return size + 1


@njit(**KERNEL)
def _sift_down(keys, idx, size, pos, key, index):
    while True:
        child = 2 * pos + 1
        if child >= size:
            break
        right = child + 1
        if right < size and _before(keys[right], idx[right], keys[child], idx[child]):
            child = right
        if not _before(keys[child], idx[child], key, index):
            break
        _put(keys, idx, pos, keys[child], idx[child])
        pos = child
    _put(keys, idx, pos, key, index)


@njit(**KERNEL)
def heap_pop(keys, idx, size):
    """Remove the smallest entry (read it first from ``keys[0], idx[0]``); returns the new size."""
    size -= 1
    if size > 0:
        _sift_down(keys, idx, size, np.int64(0), keys[size], idx[size])  # int64, as heapify passes: one compile
    return size


@njit(**KERNEL)
def heapify(keys, idx, size):
    """Arrange the first ``size`` entries into a heap in O(size)."""
    for pos in range((size >> 1) - 1, -1, -1):
        _sift_down(keys, idx, size, pos, keys[pos], idx[pos])

