"""Where one sub-environment's engine state lives in the batch's two packed arrays.

* ``fbuf[e] = [fstate (4) | R (N) | theta (N) | P (N) | heap keys (N or 0)]`` (float64);
* ``ibuf[e] = [istate (3) | rcount (N) | failed (N) | links (N) | heap index (N or 0) | queue (2) | buckets (nb)]``
  (int64).

The heap parts are used only for concentrated thresholds and the bucket parts otherwise
(``failure_queue.py``).  ``fstate, R, theta, P, istate, rcount`` are the saved state; the rest
is the failure queue's scratch, rebuilt from ``P``.
"""

from __future__ import annotations

from collections import namedtuple

from numba import njit

from . import fast
from .failure_queue import Q_LEN
from .jit import INLINE_KERNEL

#: Start offsets of the parts of a float row, and its length ``end``; part ``k`` ends where ``k+1`` starts.
FloatRow = namedtuple("FloatRow", "fstate R theta P heap_keys end")
#: Start offsets of the parts of an int row, and its length ``end``.
IntRow = namedtuple("IntRow", "istate rcount failed link heap_index queue buckets end")


@njit(**INLINE_KERNEL)
def float_row_layout(n, heap):
    """Layout of ``fbuf[e]`` for ``n`` springs; ``heap`` is ``n`` for the heap queue, else 0."""
    R = fast.FSTATE_LEN
    return FloatRow(0, R, R + n, R + 2 * n, R + 3 * n, R + 3 * n + heap)


@njit(**INLINE_KERNEL)
def int_row_layout(n, heap, nb):
    """Layout of ``ibuf[e]`` for ``n`` springs, ``heap`` as above and ``nb`` buckets."""
    rc = fast.ISTATE_LEN
    queue = rc + 3 * n + heap
    return IntRow(0, rc, rc + n, rc + 2 * n, rc + 3 * n, queue, queue + Q_LEN, queue + Q_LEN + nb)


@njit(**INLINE_KERNEL)
def row_layouts(med):
    """``(float_row_layout, int_row_layout)`` of one env whose medium record is ``med``.

    Every medium of one batch has the same springs and queue kind, so every row has the same layout.
    """
    n = med.n_springs
    heap = 0 if med.buckets else n
    return float_row_layout(n, heap), int_row_layout(n, heap, med.n_buckets)


@njit(**INLINE_KERNEL)
def env_rows(fbuf, ibuf, keys, jdepth, med, e):
    """Env ``e``'s engine state as ``(fast.Springs, fast.Queue)`` views into the packed rows."""
    fl, il = row_layouts(med)
    f, i = fbuf[e], ibuf[e]
    springs = fast.Springs(f[fl.R:fl.theta], f[fl.theta:fl.P], f[fl.P:fl.heap_keys], i[il.rcount:il.failed],
                           f[fl.fstate:fl.R], i[il.istate:il.rcount], jdepth, keys[e])
    queue = fast.Queue(i[il.failed:il.link], i[il.buckets:il.end], i[il.link:il.heap_index],
                       f[fl.heap_keys:fl.end], i[il.heap_index:il.queue], i[il.queue:il.buckets])
    return springs, queue
