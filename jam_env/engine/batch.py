"""Batched task state and the compiled decision kernels shared by ``env.py`` and ``vector.py``.

Every sub-environment's fast-engine state lives in one row of two packed arrays:

* ``fbuf[e] = [fstate (4) | R (N) | theta (N) | P (N) | heap keys (N or 0)]`` (float64,
  offsets ``float_row_layout``);
* ``ibuf[e] = [istate (3) | rcount (N) | failed (N) | links (N) | heap index (N or 0) | queue (2) | buckets (nb)]``
  (int64, offsets ``int_row_layout``), where the heap parts are used only for concentrated
  thresholds and the bucket parts otherwise (``engine/failure_queue.py``).

One decision (``env_decision``) maps the action to ``(K, v)``, picks the number
of sub-steps that resolves the loading, runs the event-driven engine
(``engine.fast.fast_run``) and turns its statistics into the observation and
the reward terms.  The single environment is a batch of one, so ``make`` and
``make_vec`` produce the same trajectories bit for bit.
"""

from __future__ import annotations

import math
from collections import namedtuple
from typing import Any

import numpy as np
from numba import njit, prange

from ..task.config import (
    C_BUCKETS,
    C_BURN_IN,
    C_CONTROL,
    C_DECISION_TIME,
    C_DEPTH_SUM,
    C_EXACT,
    C_F0,
    C_FORCE_SCALE,
    C_INV_W,
    C_K0,
    C_K_FIXED,
    C_K_MAX,
    C_K_MIN,
    C_MAX_DU,
    C_MAX_SUBSTEPS,
    C_N_BUCKETS,
    C_N_SPRINGS,
    C_PROGRESS_RELATIVE,
    C_REBASE_AT,
    C_SLIP_SCALE,
    C_STOP_STROKE,
    C_TERMINATE_SPANNING,
    C_THETA_LOW,
    C_THETA_SPAN,
    C_V_FIXED,
    C_V_MAX,
    C_V_MIN,
    C_V_REF,
    C_W_FORCE,
    C_W_PROGRESS,
    C_W_SIZE,
    C_W_SLIP,
    C_W_WORK,
    CONTROL_BOTH,
    CONTROL_STIFFNESS,
    CONTROL_VELOCITY,
)
from . import fast
from .failure_queue import Q_LEN
from .jit import INLINE_KERNEL, KERNEL
from .kernels_common import (
    STAT_FORCE_DROP_SUM,
    STAT_FORCE_MAX,
    STAT_FORCE_SUM,
    STAT_NAMES,
    STAT_SIZE_SQ_SUM,
    STAT_SLIP_SQ_SUM,
    STAT_SLIP_SUM,
    STAT_SLIP_WORK,
    STAT_SPANNING,
    STAT_STEPS,
    STATS_LEN,
    loading_compression,
)
from .params import check_memory

# Per-env outputs besides obs and reward: the decision's controls and sub-steps, what it
# moved (relative advance, drag work, the stop), followed by the engine's statistics (``STAT_*``).
# ``OUT_K`` and ``OUT_STOP_POSITION`` also carry the state of the stop into the next decision.
(OUT_K, OUT_V, OUT_SUBSTEPS, OUT_FORCE, OUT_MEAN_FORCE, OUT_RELATIVE_ADVANCE, OUT_WORK, OUT_STOP_DISPLACEMENT,
 OUT_STOP_POSITION) = range(9)
OUT_STATS = 9
OUT_LEN = OUT_STATS + STATS_LEN
#: Info keys of what a decision moved, and their ``out`` slots: the relative advance
#: (cells), the drag work ``integral F d(relative advance)`` (force x cells), the stop's
#: displacement caused by this decision's change of ``K`` and its position from home (cells).
MOTION_INFO = (("relative_advance", OUT_RELATIVE_ADVANCE), ("work", OUT_WORK),
               ("stop_displacement", OUT_STOP_DISPLACEMENT), ("stop_position", OUT_STOP_POSITION))
#: Every info key read from ``out``, with its slot, in the order the envs report them (the
#: reward terms, from ``terms``, follow the motion keys): the one table of both envs' infos.
OUT_INFO = (("force", OUT_FORCE), ("mean_force", OUT_MEAN_FORCE), ("K", OUT_K), ("v", OUT_V),
            ("substeps", OUT_SUBSTEPS), *MOTION_INFO,
            *((f"avalanche_{name}", OUT_STATS + i) for i, name in enumerate(STAT_NAMES)))
#: Reward-term slots, in the order of ``task.REWARD_TERMS``.
T_FORCE, T_SLIP, T_SIZE, T_PROGRESS, T_WORK = range(5)
N_TERMS = 5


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
def row_layouts(cfg, n):
    """``(float_row_layout, int_row_layout)`` of one env of the task ``cfg``."""
    heap = 0 if cfg[C_BUCKETS] != 0.0 else n
    return float_row_layout(n, heap), int_row_layout(n, heap, np.int64(cfg[C_N_BUCKETS]))


@njit(**INLINE_KERNEL)
def _rows(fbuf, ibuf, e, n, cfg):
    """Views of env ``e``'s parts: ``fstate, R, theta, P, heap keys, istate, rcount, failed, links,
    heap index, queue, buckets`` (each part ends where the next starts)."""
    fl, il = row_layouts(cfg, n)
    f, i = fbuf[e], ibuf[e]
    return (f[fl.fstate:fl.R], f[fl.R:fl.theta], f[fl.theta:fl.P], f[fl.P:fl.heap_keys], f[fl.heap_keys:fl.end],
            i[il.istate:il.rcount], i[il.rcount:il.failed], i[il.failed:il.link], i[il.link:il.heap_index],
            i[il.heap_index:il.queue], i[il.queue:il.buckets], i[il.buckets:il.end])


@njit(**KERNEL)
def controls_from_action(cfg, a0, a1):
    """``(K, v)`` for actions in [-1, 1] (clipped): K log-linear in K_range, v linear in v_range."""
    control = cfg[C_CONTROL]
    K = cfg[C_K_FIXED]
    v = cfg[C_V_FIXED]
    a0 = min(1.0, max(-1.0, a0))
    a1 = min(1.0, max(-1.0, a1))
    if control == CONTROL_STIFFNESS or control == CONTROL_BOTH:
        K = cfg[C_K_MIN] * (cfg[C_K_MAX] / cfg[C_K_MIN]) ** ((a0 + 1.0) / 2.0)
    if control == CONTROL_VELOCITY:
        v = cfg[C_V_MIN] + (cfg[C_V_MAX] - cfg[C_V_MIN]) * (a0 + 1.0) / 2.0
    elif control == CONTROL_BOTH:
        v = cfg[C_V_MIN] + (cfg[C_V_MAX] - cfg[C_V_MIN]) * (a1 + 1.0) / 2.0
    return K, v


@njit(**KERNEL)
def limit_stop_travel(cfg, K_wanted, K_old, stop_position, force):
    """``(K, stop_displacement)``: the ``K`` closest to ``K_wanted`` that keeps the stop in its stroke.

    A change of ``K`` keeps the force ``F`` (docs/model.md, "Action semantics"), so the
    cylinder stays where it is and the stop, at ``x_s = x_c - F/K``, moves by
    ``F*(1/K_old - 1/K)``.  With a finite ``stop_stroke`` ``S``, ``1/K`` is clipped so
    that ``|x_s| <= S`` (measured from the stop's position at reset).
    """
    stroke = cfg[C_STOP_STROKE]
    inv = 1.0 / K_wanted
    if stroke < np.inf and force > 0.0:
        lo = 1.0 / K_old + (stop_position - stroke) / force
        hi = 1.0 / K_old + (stop_position + stroke) / force
        inv = min(max(inv, lo), hi)
        K = 1.0 / inv
    else:
        K = K_wanted
    return K, force * (1.0 / K_old - inv)


@njit(**KERNEL)
def plan_decision(cfg, K, v):
    """``(n_substeps, dU)``: the fewest sub-steps with ``dU <= max_compression_per_step``."""
    k_t = cfg[C_K0] * cfg[C_DEPTH_SUM]
    exact = cfg[C_EXACT] != 0.0
    total = loading_compression(K, v, cfg[C_DECISION_TIME], k_t, exact)
    n = math.ceil(total / cfg[C_MAX_DU])
    n = max(1.0, min(cfg[C_MAX_SUBSTEPS], n))
    dt = cfg[C_DECISION_TIME] / n
    return np.int64(n), loading_compression(K, v, dt, k_t, exact)


@njit(**KERNEL)
def current_force(fs, ist, cfg):
    return fast.state_force(fs, ist, cfg[C_K0] * cfg[C_DEPTH_SUM])


@njit(**INLINE_KERNEL)
def relative_advance(n_sub, dU, stats):
    """The medium's advance relative to the cylinder over a decision (cells): loading plus slips."""
    return n_sub * dU + stats[STAT_SLIP_SUM]


@njit(**INLINE_KERNEL)
def drag_work(cfg, n_sub, dU, stats):
    """``integral F d(relative advance)`` over a decision (force x cells).

    Loading step ``i`` moves by ``dU`` while the force rises by ``k_t*dU`` to ``F_loaded_i``,
    and ``sum_i F_loaded_i = force_sum + force_drop_sum``; the slips add ``slip_work``
    (``kernels_common.add_slip_work``).
    """
    rise = cfg[C_K0] * cfg[C_DEPTH_SUM] * dU
    loading = dU * (stats[STAT_FORCE_SUM] + stats[STAT_FORCE_DROP_SUM]) - 0.5 * n_sub * dU * rise
    return loading + stats[STAT_SLIP_WORK]


@njit(**KERNEL)
def finish_decision(cfg, K, v, n_sub, dU, force_now, stats, hist, obs, terms, out):
    """Observation, reward terms and per-env outputs from one decision's statistics.

    Returns ``(reward, terminated)``.
    """
    scale = cfg[C_FORCE_SCALE]
    f0 = cfg[C_F0]
    steps = max(stats[STAT_STEPS], 1.0)
    mean_force = stats[STAT_FORCE_SUM] / steps
    n_springs = cfg[C_N_SPRINGS]
    advance = relative_advance(n_sub, dU, stats)
    work = drag_work(cfg, n_sub, dU, stats)
    # Lengths are counted in units of the medium's advance per decision at the scene's velocity.
    unit_length = cfg[C_V_REF] * cfg[C_DECISION_TIME]
    terms[T_FORCE] = -(mean_force - f0) / scale
    terms[T_SLIP] = -stats[STAT_SLIP_SQ_SUM] * cfg[C_SLIP_SCALE] ** 2
    terms[T_SIZE] = -stats[STAT_SIZE_SQ_SUM] / (n_springs * n_springs)
    if cfg[C_PROGRESS_RELATIVE] != 0.0:
        terms[T_PROGRESS] = advance / unit_length
    else:
        terms[T_PROGRESS] = v / cfg[C_V_REF]
    terms[T_WORK] = -(work - f0 * advance) / (scale * unit_length)
    reward = (cfg[C_W_FORCE] * terms[T_FORCE] + cfg[C_W_SLIP] * terms[T_SLIP] + cfg[C_W_SIZE] * terms[T_SIZE]
              + cfg[C_W_PROGRESS] * terms[T_PROGRESS] + cfg[C_W_WORK] * terms[T_WORK])
    push_history(hist, (force_now - f0) / scale)
    write_obs(cfg, hist, (mean_force - f0) / scale, K, v, out[OUT_STOP_POSITION], obs)
    out[OUT_K] = K
    out[OUT_V] = v
    out[OUT_SUBSTEPS] = n_sub
    out[OUT_FORCE] = force_now
    out[OUT_MEAN_FORCE] = mean_force
    out[OUT_RELATIVE_ADVANCE] = advance
    out[OUT_WORK] = work
    terminated = cfg[C_TERMINATE_SPANNING] != 0.0 and stats[STAT_SPANNING] > 0.0
    return reward, terminated


@njit(**INLINE_KERNEL)
def clear_stats(stats):
    stats[:] = 0.0
    stats[STAT_FORCE_MAX] = -np.inf


@njit(**INLINE_KERNEL)
def push_history(hist, value):
    for i in range(hist.shape[0] - 1):
        hist[i] = hist[i + 1]
    hist[hist.shape[0] - 1] = value


@njit(**KERNEL)
def write_obs(cfg, hist, mean_norm, K, v, stop_position, obs):
    """``obs = [force history (oldest first), mean force of the decision, K feature, v feature, stop feature]``.

    The stop feature is the stop's position over its half-stroke, in [-1, 1] (0 for an unlimited stroke).
    """
    top = (cfg[C_THETA_LOW] + cfg[C_THETA_SPAN]) * cfg[C_K0] * cfg[C_DEPTH_SUM] / cfg[C_FORCE_SCALE]
    length = hist.shape[0]
    for i in range(length):
        obs[i] = min(top, max(0.0, hist[i]))
    obs[length] = min(top, max(0.0, mean_norm))
    k_lo, k_hi = cfg[C_K_MIN], cfg[C_K_MAX]
    k_feat = 0.0 if k_hi == k_lo else 2.0 * math.log(K / k_lo) / math.log(k_hi / k_lo) - 1.0
    v_lo, v_hi = cfg[C_V_MIN], cfg[C_V_MAX]
    v_feat = 0.0 if v_hi == v_lo else 2.0 * (v - v_lo) / (v_hi - v_lo) - 1.0
    obs[length + 1] = min(1.0, max(-1.0, k_feat))
    obs[length + 2] = min(1.0, max(-1.0, v_feat))
    stroke = cfg[C_STOP_STROKE]
    stop_feat = stop_position / stroke if 0.0 < stroke < np.inf else 0.0
    obs[length + 3] = min(1.0, max(-1.0, stop_feat))


@njit(**KERNEL)
def run_engine(fbuf, ibuf, e, n, jdepth, key, cfg, K, dU, n_steps, stats, record, rec_step,
               rec_size, rec_slip, rec_depth, no_force):
    """``fast_run`` on row ``e``; returns ``(steps_done, records)``."""
    fs, R, theta, P, hk, ist, rcount, failed, link, hi, q, head = _rows(fbuf, ibuf, e, n, cfg)
    return fast.fast_run(R, theta, P, rcount, jdepth, failed, cfg[C_BUCKETS] != 0.0, head, link, hk, hi,
                         cfg[C_INV_W], q, fs, ist, key, cfg[C_K0], K, dU, cfg[C_THETA_LOW], cfg[C_THETA_SPAN],
                         np.int64(cfg[C_DEPTH_SUM]), cfg[C_F0], cfg[C_REBASE_AT], n_steps, 0, 0, no_force, record,
                         rec_step, rec_size, rec_slip, rec_depth, stats)


@njit(**KERNEL)
def env_decision(fbuf, ibuf, e, jdepth, key, cfg, a0, a1, hist, obs, terms, out, no_i, no_f):
    """One decision of env ``e`` without avalanche records; returns ``(reward, terminated)``."""
    n = jdepth.shape[0]
    K_wanted, v = controls_from_action(cfg, a0, a1)
    fs, ist = fbuf[e, 0:fast.FSTATE_LEN], ibuf[e, 0:fast.ISTATE_LEN]
    force_before = current_force(fs, ist, cfg)
    K, stop_move = limit_stop_travel(cfg, K_wanted, out[OUT_K], out[OUT_STOP_POSITION], force_before)
    out[OUT_STOP_DISPLACEMENT] = stop_move
    out[OUT_STOP_POSITION] += stop_move
    n_sub, dU = plan_decision(cfg, K, v)
    stats = out[OUT_STATS:OUT_STATS + STATS_LEN]  # accumulated in place: no allocation per step
    clear_stats(stats)
    run_engine(fbuf, ibuf, e, n, jdepth, key, cfg, K, dU, n_sub, stats, False, no_i, no_i, no_f, no_i, no_f)
    return finish_decision(cfg, K, v, n_sub, dU, current_force(fs, ist, cfg), stats, hist, obs, terms, out)


@njit(**KERNEL)
def env_reset(fbuf, ibuf, e, jdepth, key, cfg, phase, hist, obs, terms, out, no_i, no_f):
    """Fresh springs, burn-in to the stationary state, then fill the history.

    Burn-in loads the springs by ``(burn_in + phase)`` threshold widths
    ``(g1-f0)/k0`` at the finest allowed step, with the neutral action's ``K``;
    ``phase`` in [0, 1) puts the episode start at a random point of the
    sawtooth.  The history is then filled by ``history_length`` decisions at
    the neutral action, so the first observation is a real force history.
    """
    n = jdepth.shape[0]
    fs, R, theta, P, hk, ist, rcount, failed, link, hi, q, head = _rows(fbuf, ibuf, e, n, cfg)
    fast.fast_init(R, theta, P, rcount, fs, ist, key, cfg[C_THETA_LOW], cfg[C_THETA_SPAN], cfg[C_F0])
    K, v = controls_from_action(cfg, 0.0, 0.0)
    width = cfg[C_THETA_LOW] + cfg[C_THETA_SPAN]
    n_burn = np.int64(math.ceil((cfg[C_BURN_IN] + phase) * width / cfg[C_MAX_DU]))
    stats = out[OUT_STATS:OUT_STATS + STATS_LEN]
    clear_stats(stats)
    run_engine(fbuf, ibuf, e, n, jdepth, key, cfg, K, cfg[C_MAX_DU], n_burn, stats, False, no_i, no_i, no_f, no_i,
               no_f)
    force_now = current_force(fs, ist, cfg)
    for i in range(hist.shape[0]):
        hist[i] = (force_now - cfg[C_F0]) / cfg[C_FORCE_SCALE]
    out[OUT_K] = K  # the stop's home: where it sits at the neutral K after the burn-in
    out[OUT_STOP_POSITION] = 0.0
    for _ in range(hist.shape[0]):
        env_decision(fbuf, ibuf, e, jdepth, key, cfg, 0.0, 0.0, hist, obs, terms, out, no_i, no_f)


@njit(**KERNEL)
def step_or_reset(fbuf, ibuf, jdepth, keys, cfg, actions, mode, phases, hist, obs, rewards, terms, out,
                  terminated, e, no_i, no_f):
    """Env ``e``: ``mode[e]`` 0 leaves it, 1 steps it, 2 resets it (reward 0)."""
    if mode[e] == 0:
        return
    if mode[e] == 2:
        env_reset(fbuf, ibuf, e, jdepth, keys[e], cfg, phases[e], hist[e], obs[e], terms[e], out[e], no_i, no_f)
        rewards[e] = 0.0
        terminated[e] = False
    else:
        a1 = actions[e, 1] if actions.shape[1] > 1 else 0.0
        rewards[e], terminated[e] = env_decision(fbuf, ibuf, e, jdepth, keys[e], cfg, actions[e, 0], a1,
                                                 hist[e], obs[e], terms[e], out[e], no_i, no_f)


# The entry points below hand ``step_or_reset`` (and through it ``env_reset``, ``env_decision`` and
# ``run_engine``) the env index as a plain int64: prange's index is a uint64 and a constant 0 would be a
# ``Literal[int](0)``, and numba compiles the whole chain below once per argument type.  One type means
# the single env, the serial and the parallel kernel share every compiled callee (a third of the cold
# compile time each).


@njit(parallel=True, **KERNEL)
def batch_step(fbuf, ibuf, jdepth, keys, cfg, actions, mode, phases, hist, obs, rewards, terms, out, terminated):
    """All envs in one compiled call, spread over numba's threads."""
    for i in prange(fbuf.shape[0]):
        e = np.int64(i)
        step_or_reset(fbuf, ibuf, jdepth, keys, cfg, actions, mode, phases, hist, obs, rewards, terms, out,
                      terminated, e, ibuf[e, 0:0], fbuf[e, 0:0])


@njit(**KERNEL)
def batch_step_serial(fbuf, ibuf, jdepth, keys, cfg, actions, mode, phases, hist, obs, rewards, terms, out,
                      terminated):
    """All envs in one compiled call on the calling thread (no thread pool)."""
    for e in range(fbuf.shape[0]):
        step_or_reset(fbuf, ibuf, jdepth, keys, cfg, actions, mode, phases, hist, obs, rewards, terms, out,
                      terminated, e, ibuf[e, 0:0], fbuf[e, 0:0])


@njit(**KERNEL)
def single_step(fbuf, ibuf, jdepth, key, cfg, a0, a1, hist, obs, terms, out):
    """Serial step of env 0 (the single environment)."""
    return env_decision(fbuf, ibuf, np.int64(0), jdepth, key, cfg, a0, a1, hist[0], obs[0], terms[0], out[0],
                        ibuf[0, 0:0], fbuf[0, 0:0])


@njit(**KERNEL)
def single_reset(fbuf, ibuf, jdepth, key, cfg, phase, hist, obs, terms, out):
    env_reset(fbuf, ibuf, np.int64(0), jdepth, key, cfg, phase, hist[0], obs[0], terms[0], out[0], ibuf[0, 0:0],
              fbuf[0, 0:0])


BATCH_STATE_FORMAT = "jam_env.DragBatch"
BATCH_STATE_VERSION = 1
#: Arrays of a saved batch: the packed engine rows and the task's per-env buffers.
BATCH_ARRAYS = ("fbuf", "ibuf", "keys", "hist", "obs", "terms", "out", "rewards", "terminated")
#: Saved arrays that hold only finite numbers (``out`` may hold -inf: the force maximum of no step).
FINITE_ARRAYS = ("hist", "obs", "terms", "rewards")
#: Largest step counter a saved state may hold: far from int64 overflow for any run.
MAX_COUNTER = 1 << 62


def check_state_header(state: Any, fmt: str, version: int) -> None:
    """``ValueError`` unless ``state`` is a mapping of this ``format`` and ``version``."""
    if not isinstance(state, dict) or state.get("format") != fmt:
        raise ValueError(f"state['format'] must be {fmt!r}")
    if state.get("version") != version:
        raise ValueError(f"state['version'] must be {version}; got {state.get('version')!r}")


def read_env_state(state: Any, fmt: str, version: int) -> tuple[DragBatch, bool]:
    """The batch and ``has_reset`` of a saved env (``JamDragEnv`` or ``JamDragVectorEnv``)."""
    check_state_header(state, fmt, version)
    has_reset = state.get("has_reset")
    if not isinstance(has_reset, bool):
        raise ValueError("state['has_reset'] must be a bool")
    return DragBatch.from_state(state.get("batch"), validate_physics=has_reset), has_reset


class DragBatch:
    """Packed state of ``num_envs`` sub-environments of one ``TaskConfig``."""

    def __init__(self, config, num_envs: int) -> None:
        self.config = config
        self.cfg = config.config_vector()
        p = config.params
        n = p.n_springs
        # The row layouts are computed once here: the Python readers below use them at every call.
        self.float_layout, self.int_layout = row_layouts(self.cfg, n)
        f_len, i_len = self.float_layout.end, self.int_layout.end
        # Refuse sizes that cannot fit before allocating (float64 and int64 rows, plus the task buffers).
        check_memory(8 * (num_envs * (f_len + i_len + 2 * config.obs_dim + OUT_LEN + N_TERMS + 2) + n),
                     f"a batch of num_envs={num_envs} scenes with d={p.d}, H={p.H} ({n} springs each)")
        self.num_envs = num_envs
        self.n_springs = n
        self.jdepth = p.spring_depths()
        self.fbuf = np.zeros((num_envs, f_len))
        self.ibuf = np.zeros((num_envs, i_len), dtype=np.int64)
        self.keys = np.zeros(num_envs, dtype=np.uint64)
        self.hist = np.zeros((num_envs, config.history_length))
        self.obs = np.zeros((num_envs, config.obs_dim), dtype=np.float32)
        self.terms = np.zeros((num_envs, N_TERMS))
        self.out = np.zeros((num_envs, OUT_LEN))
        self.rewards = np.zeros(num_envs)
        self.terminated = np.zeros(num_envs, dtype=np.bool_)

    # ----------------------------------------------------------- saved state
    def get_state(self) -> dict[str, Any]:
        """A versioned plain mapping: the task's keyword arguments and copies of the arrays."""
        return {"format": BATCH_STATE_FORMAT, "version": BATCH_STATE_VERSION, "num_envs": self.num_envs,
                "config": self.config.to_kwargs(),
                "arrays": {name: getattr(self, name).copy() for name in BATCH_ARRAYS}}

    @classmethod
    def from_state(cls, state: Any, *, validate_physics: bool = True) -> DragBatch:
        """Rebuild from ``get_state()``; ``ValueError`` if the mapping is corrupt or incompatible."""
        from ..task.config import TaskConfig
        from .simulator import validate_fast_state

        check_state_header(state, BATCH_STATE_FORMAT, BATCH_STATE_VERSION)
        num_envs = state.get("num_envs")
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"state['num_envs'] must be a positive integer; got {num_envs!r}")
        config = state.get("config")
        if not isinstance(config, dict):
            raise ValueError("state['config'] must be a dict of task keyword arguments")
        try:
            batch = cls(TaskConfig.from_kwargs(**config), num_envs)
        except (TypeError, ValueError) as err:
            raise ValueError(f"state['config'] is not a valid task configuration: {err}") from None
        arrays = state.get("arrays")
        if not isinstance(arrays, dict) or set(arrays) != set(BATCH_ARRAYS):
            raise ValueError(f"state['arrays'] must hold exactly {sorted(BATCH_ARRAYS)}")
        for name in BATCH_ARRAYS:
            target = getattr(batch, name)
            value = arrays[name]
            if not isinstance(value, np.ndarray) or value.shape != target.shape or value.dtype != target.dtype:
                raise ValueError(f"state['arrays'][{name!r}] must be an array of shape {target.shape} and "
                                 f"dtype {target.dtype}")
            target[...] = value
        for name in FINITE_ARRAYS:
            if not np.all(np.isfinite(getattr(batch, name))):
                raise ValueError(f"state['arrays'][{name!r}] must be finite (no NaN or inf)")
        if np.any(np.isnan(batch.out)):
            raise ValueError("state['arrays']['out'] must not hold NaN")
        counters = batch.ibuf[:, [fast.I_STEP, fast.I_LOAD_STEPS]]
        if np.any(counters < 0) or np.any(counters > MAX_COUNTER):
            raise ValueError(f"state['arrays']['ibuf']: the step counters must lie in [0, {MAX_COUNTER}]")
        if validate_physics:
            p = batch.config.params
            for e in range(num_envs):
                s = batch.engine_state(e)
                try:
                    validate_fast_state(p, batch.keys[e], batch.jdepth, s["R"], s["theta"], s["P"], s["rcount"],
                                        s["fstate"], s["istate"])
                except ValueError as err:
                    raise ValueError(f"sub-environment {e}: {err}") from None
        return batch

    def copy_envs(self, source: DragBatch, rows: np.ndarray) -> None:
        """Sub-env ``i`` becomes a copy of ``source``'s sub-env ``rows[i]`` (same task settings)."""
        if source.config != self.config:
            raise ValueError("copy_envs: the source batch has other task settings")
        rows = np.asarray(rows)
        if rows.shape != (self.num_envs,) or rows.dtype.kind not in "iu" or rows.size and (
                rows.min() < 0 or rows.max() >= source.num_envs):
            raise ValueError(f"rows must be {self.num_envs} indices in [0, {source.num_envs})")
        for name in BATCH_ARRAYS:
            getattr(self, name)[...] = getattr(source, name)[rows]

    def engine_state(self, e: int) -> dict[str, np.ndarray]:
        """Views of env ``e``'s saved engine parts ``fstate, R, theta, P, istate, rcount``
        (the scratch queue left out), at the offsets the kernels use."""
        fl, il = self.float_layout, self.int_layout
        f_row, i_row = self.fbuf[e], self.ibuf[e]
        return {"fstate": f_row[fl.fstate:fl.R], "R": f_row[fl.R:fl.theta], "theta": f_row[fl.theta:fl.P],
                "P": f_row[fl.P:fl.heap_keys], "istate": i_row[il.istate:il.rcount],
                "rcount": i_row[il.rcount:il.failed]}

    def compression(self, e: int) -> np.ndarray:
        """Spring compressions of env ``e`` (cells), shape ``(H, d)``."""
        s = self.engine_state(e)
        p = self.config.params
        return (fast.state_compression(s["fstate"], s["istate"]) - s["R"]).reshape(p.H, p.d)

    def failure_compression(self, e: int) -> np.ndarray:
        p = self.config.params
        return self.engine_state(e)["theta"].reshape(p.H, p.d).copy()

    def force(self, e: int) -> float:
        s = self.engine_state(e)
        return float(current_force(s["fstate"], s["istate"], self.cfg))
