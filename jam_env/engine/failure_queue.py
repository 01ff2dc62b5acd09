"""Priority queue of failure positions ``P_n`` (smallest first, ties to the lower index).

Between steps every position lies in the window ``(U, U + W]`` with
``W = (g1-f0)/k0`` the largest failure compression (``x_n < theta_n``; docs/model.md, "The failure queue's window").
That makes a bucket queue exact and O(1) per operation: ``nb`` buckets of width
``w = W/(nb-2)`` cover the window without wrapping onto themselves, a cursor
walks forward over them, and the few positions in a bucket are scanned for the
exact minimum.  When the thresholds are concentrated (``g1-g0 < W/16``, e.g.
``g1 == g0``) the buckets would fill unevenly, and a binary heap is used instead.
Both give the same pop sequence, so the choice never changes a trajectory.

The queue is scratch: it is rebuilt from ``P`` in O(N + nb) at the start of an
engine call and after a rebase or a spanning avalanche; ``P`` is the state.
Scalars travel in ``q``, an int64 vector ``[cursor, size]``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .heap import heap_pop, heap_push, heapify
from .jit import INLINE_KERNEL, KERNEL

Q_CURSOR = 0  #: absolute index of the first bucket that may hold the minimum
Q_SIZE = 1  #: number of queued springs
Q_LEN = 2

#: Thresholds spread over less than this fraction of the window use the heap.
BUCKET_MIN_SPREAD = 1.0 / 16.0


def bucket_count(n_springs: int) -> int:
    """Buckets for ``n_springs``: a power of two >= 2N (at most half full on average)."""
    return 1 << max(4, int(math.ceil(math.log2(max(2 * n_springs, 2)))))


def bucket_inverse_width(window: float, n_buckets: int) -> float:
    """``1/w`` with ``w = window/(n_buckets - 2)``: the window spans < n_buckets - 1 buckets."""
    return (n_buckets - 2) / window


def use_buckets(theta_low: float, theta_span: float) -> bool:
    return theta_span >= BUCKET_MIN_SPREAD * (theta_low + theta_span)


def queue_parameters(theta_low: float, theta_span: float, n_springs: int) -> tuple[bool, int, float]:
    """``(buckets, n_buckets, inv_w)`` of the queue for these thresholds: the kind (bucket
    queue or heap), the bucket count and ``1/w`` (0 and 0.0 for the heap)."""
    if not use_buckets(theta_low, theta_span):
        return False, 0, 0.0
    n_buckets = bucket_count(n_springs)
    return True, n_buckets, bucket_inverse_width(theta_low + theta_span, n_buckets)


@njit(**INLINE_KERNEL)
def _bucket_of(p, inv_w):
    return np.int64(math.floor(p * inv_w))


@njit(**KERNEL)
def queue_build(P, buckets, head, link, hk, hi, inv_w, U, q):
    """Queue every spring ``n`` with key ``P[n]``; all keys must exceed ``U``."""
    n_springs = P.shape[0]
    q[Q_SIZE] = n_springs
    if buckets:
        head[:] = -1
        mask = head.shape[0] - 1
        for n in range(n_springs - 1, -1, -1):  # lists come out in increasing index order
            slot = _bucket_of(P[n], inv_w) & mask
            link[n] = head[slot]
            head[slot] = n
        q[Q_CURSOR] = _bucket_of(U, inv_w)
    else:
        for n in range(n_springs):
            hk[n] = P[n]
            hi[n] = n
        heapify(hk, hi, n_springs)


@njit(**INLINE_KERNEL)
def queue_peek(P, buckets, head, link, hk, hi, inv_w, q):
    """``(n, prev)``: the spring with the smallest ``(P, n)`` and its list predecessor; n = -1 if empty."""
    if q[Q_SIZE] == 0:
        return -1, -1
    if not buckets:
        return hi[0], -1
    mask = head.shape[0] - 1
    cursor = q[Q_CURSOR]
    while True:
        best = -1
        best_prev = -1
        prev = -1
        n = head[cursor & mask]
        while n != -1:
            p = P[n]
            if _bucket_of(p, inv_w) == cursor and (best == -1 or p < P[best] or (p == P[best] and n < best)):
                best = n
                best_prev = prev
            prev = n
            n = link[n]
        if best != -1:
            q[Q_CURSOR] = cursor
            return best, best_prev
        cursor += 1


@njit(**INLINE_KERNEL)
def queue_pop(P, buckets, head, link, hk, hi, inv_w, q, n, prev):
    """Remove ``n`` (as returned by ``queue_peek`` with ``prev``)."""
    q[Q_SIZE] -= 1
    if not buckets:
        heap_pop(hk, hi, q[Q_SIZE] + 1)
        return
    if prev == -1:
        head[_bucket_of(P[n], inv_w) & (head.shape[0] - 1)] = link[n]
    else:
        link[prev] = link[n]


@njit(**INLINE_KERNEL)
def queue_push(P, buckets, head, link, hk, hi, inv_w, q, n):
    """Queue spring ``n`` with key ``P[n]``."""
    if not buckets:
        heap_push(hk, hi, q[Q_SIZE], P[n], n)
        q[Q_SIZE] += 1
        return
    b = _bucket_of(P[n], inv_w)
    slot = b & (head.shape[0] - 1)
    link[n] = head[slot]
    head[slot] = n
    if b < q[Q_CURSOR]:
        q[Q_CURSOR] = b
    q[Q_SIZE] += 1
