"""Reference engine: a direct, step-by-step transcription of the paper's algorithm.

Per time step (Kahng et al. 2001, text around eqs. 1-3; docs/model.md, "One time step"):

1. Loading: every spring's force rises by ``df_ij = k0*j*dU`` with
   ``dU = K*v*dt/(k_t+K)`` (eqs. 1-2) or ``K*v*dt/k_t`` (eq. 3).
2. Relaxation in parallel sweeps: every spring with ``f >= g`` is reset to
   ``f0*j`` and draws a new threshold; the released force ``Delta`` moves the
   cylinder back by ``l = Delta/(K + sum' k_ij)`` over the springs not reset in
   this step, each of which gains ``k_ij*l``.  Repeat until no spring fails.
3. The avalanche size is the number of springs reset in the step.

Cost: O(N) per step plus O(N) per sweep.  This engine is the oracle the fast
engine is checked against; it favours transparency over speed.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np
from numba import njit

from .jit import KERNEL
from .kernels_common import STAT_FORCE_MAX, STAT_FORCE_SUM, STAT_STEPS, add_avalanche, add_slip_work, write_record
from .rng import threshold_draw

#: The paper's state of one scene: spring forces ``f``, thresholds ``g``, reset counts, ``istate[0]``
#: the global step count; the depth ``j`` of every spring, a per-step scratch flag, the seed key.
RefSprings = namedtuple("RefSprings", "f g rcount istate jdepth reset_flag key")


@njit(**KERNEL)
def reference_init(s, med):
    """All springs at their ambient force with thresholds from draw r = 0 (``s``: ``RefSprings``)."""
    f0, g0, g1 = med.f0, med.g0, med.g1
    for n in range(s.f.shape[0]):
        j = s.jdepth[n]
        s.rcount[n] = 0
        s.f[n] = f0 * j
        s.g[n] = threshold_draw(s.key, n, 0, g0 * j, (g1 - g0) * j)


@njit(**KERNEL)
def reference_force(f):
    """``F = sum_ij f_ij`` from scratch."""
    total = 0.0
    for n in range(f.shape[0]):
        total += f[n]
    return total


@njit(**KERNEL)
def reference_step(f, g, rcount, jdepth, reset_flag, key, f0, g0, g1, k0, K, dU, depth_sum):
    """One time step of the paper's algorithm.

    Returns ``(size, slip, depth)``: the number of springs reset, the total
    cylinder displacement ``D = sum(l)`` and the depth ``j`` of the spring that
    failed first (largest overshoot past its threshold in displacement units;
    ties to the lowest index).  ``depth`` is 0 when nothing failed.
    """
    n_springs = f.shape[0]
    for n in range(n_springs):  # 1. loading
        f[n] += k0 * jdepth[n] * dU
        reset_flag[n] = False
    size = 0
    slip = 0.0
    depth = 0
    unreset_depth_sum = depth_sum  # sum' of j over springs not reset (exact integer)
    first_sweep = True
    while True:  # 2. relaxation sweeps
        released = 0.0
        n_failed = 0
        best = -np.inf
        for n in range(n_springs):
            if reset_flag[n] or f[n] < g[n]:
                continue
            j = jdepth[n]
            if first_sweep:
                overshoot = (f[n] - g[n]) / (k0 * j)
                if overshoot > best:
                    best = overshoot
                    depth = j
            released += f[n] - f0 * j
            f[n] = f0 * j
            rcount[n] += 1
            g[n] = threshold_draw(key, n, rcount[n], g0 * j, (g1 - g0) * j)
            reset_flag[n] = True
            unreset_depth_sum -= j
            n_failed += 1
        if n_failed == 0:
            break
        first_sweep = False
        size += n_failed
        step_back = released / (K + k0 * unreset_depth_sum)
        slip += step_back
        for n in range(n_springs):
            if not reset_flag[n]:
                f[n] += k0 * jdepth[n] * step_back
    return size, slip, depth


@njit(**KERNEL)
def reference_run(s, med, K, dU, n_steps, rec):
    """Run up to ``n_steps`` steps of the paper's algorithm; stop early if the record buffers fill.

    Args:
        s: the scene's state (``RefSprings``), updated in place.
        med: the scene's medium record (``medium.MEDIUM_DTYPE``).
        K, dU, n_steps: the holder's stiffness, the compression per loading step, the steps to take.
        rec: what to record (``fast.Recording``): force samples go to
            ``force_out[step//force_every - force_origin - 1]`` at global steps that are multiples of
            ``force_every`` (none if 0).

    Returns ``(steps_done, records_written)``.
    """
    f, istate, stats = s.f, s.istate, rec.stats
    force_every = rec.force_every
    n_springs = f.shape[0]
    cap = rec.step.shape[0]
    n_rec = 0
    done = 0
    while done < n_steps:
        if rec.record and n_rec == cap:
            break
        size, slip, depth = reference_step(f, s.g, s.rcount, s.jdepth, s.reset_flag, s.key, med.f0, med.g0, med.g1,
                                           med.k0, K, dU, med.depth_sum)
        done += 1
        istate[0] += 1
        step = istate[0]
        force = reference_force(f)
        stats[STAT_STEPS] += 1.0
        stats[STAT_FORCE_SUM] += force
        if force > stats[STAT_FORCE_MAX]:
            stats[STAT_FORCE_MAX] = force
        if size > 0:
            add_avalanche(stats, size, slip, K, n_springs)
            add_slip_work(stats, slip, force, K)
            if rec.record:
                write_record(rec.step, rec.size, rec.slip, rec.depth, n_rec, step, size, slip, depth)
                n_rec += 1
        if force_every > 0 and step % force_every == 0:
            rec.force_out[step // force_every - rec.force_origin - 1] = force
    return done, n_rec
