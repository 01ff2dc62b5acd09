"""One scene's constants as the kernels read them: a typed record per scene (the engine's one source).

``DragParams`` holds what a user chooses; ``medium_record`` derives, once, everything the
kernels need from it: the collective stiffness, the failure-compression window, the
ambient force, where ``fast_run`` drops the common offset, and the failure queue's kind
and bucket width.  The record is a numpy structured scalar of ``MEDIUM_DTYPE``; numba reads
its fields by name and with their own types (integers and flags stay integers and flags).
The task's vector env keeps one record per sub-environment (``media``), so every
sub-environment can carry its own medium.
"""

from __future__ import annotations

import numpy as np

from .failure_queue import queue_parameters
from .params import DragParams

#: ``fast_run`` drops the common offset of ``U`` once it passes this many threshold windows.
REBASE_WINDOWS = 8.0

#: Fields of a medium record: name, type, meaning (the symbols of ``DragParams`` and the paper).
MEDIUM_FIELDS: tuple[tuple[str, type, str], ...] = (
    ("f0", np.float64, "ambient force per unit depth, f_ij(0) = f0*j"),
    ("g0", np.float64, "lower threshold per unit depth"),
    ("g1", np.float64, "upper threshold per unit depth"),
    ("k0", np.float64, "grain-spring constant per unit depth, k_ij = k0*j"),
    ("k_t", np.float64, "collective stiffness k0*d*H*(H+1)/2 (text after eq. 1)"),
    ("depth_sum", np.int64, "sum of the depths j over all springs, d*H*(H+1)/2 (exact)"),
    ("n_springs", np.int64, "N = d*H"),
    ("exact", np.bool_, "loading by eqs. 1-2 (True) or eq. 3, k_t >> K (False)"),
    ("ambient_force", np.float64, "F0 = f0*d*H*(H+1)/2, the drag force with every spring relaxed"),
    ("theta_low", np.float64, "smallest failure compression (g0 - f0)/k0 (cells)"),
    ("theta_span", np.float64, "width of the failure compressions (g1 - g0)/k0 (cells)"),
    ("window", np.float64, "largest failure compression (g1 - f0)/k0 (cells)"),
    ("rebase_at", np.float64, "the compression U past which fast_run subtracts the common offset (cells)"),
    ("buckets", np.bool_, "failure queue: buckets (True) or a binary heap (concentrated thresholds)"),
    ("n_buckets", np.int64, "failure queue: number of buckets (0 for the heap)"),
    ("inv_w", np.float64, "failure queue: inverse bucket width (0 for the heap)"),
)
MEDIUM_DTYPE = np.dtype([(name, kind) for name, kind, _ in MEDIUM_FIELDS], align=True)


def rebase_point(theta_low: float, theta_span: float) -> float:
    """The compression ``U`` past which ``fast_run`` subtracts the common offset (``rebase_at``)."""
    return REBASE_WINDOWS * (theta_low + theta_span)


def medium_record(params: DragParams, out: np.ndarray | None = None,
                  queue_window: tuple[float, float] | None = None) -> np.ndarray:
    """The record of ``params`` (a one-element ``MEDIUM_DTYPE`` array, or written into ``out[...]``).

    ``queue_window``, ``(theta_low, theta_span)``, sizes the failure queue and the rebase point for
    failure compressions wider than the scene's own (a layered bed's, ``bed.queue_window``)."""
    rec = np.zeros(1, dtype=MEDIUM_DTYPE) if out is None else out
    q_low, q_span = (params.theta_low, params.theta_span) if queue_window is None else queue_window
    buckets, n_buckets, inv_w = queue_parameters(q_low, q_span, params.n_springs)
    values = {
        "f0": params.f0, "g0": params.g0, "g1": params.g1, "k0": params.k0, "k_t": params.k_t,
        "depth_sum": params.depth_sum, "n_springs": params.n_springs, "exact": params.exact,
        "ambient_force": params.ambient_force, "theta_low": params.theta_low, "theta_span": params.theta_span,
        "window": params.theta_low + params.theta_span,
        "rebase_at": rebase_point(q_low, q_span),
        "buckets": buckets, "n_buckets": n_buckets, "inv_w": inv_w,
    }
    for name, value in values.items():
        rec[name] = value
    return rec
