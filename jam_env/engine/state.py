"""Saving and restoring a batch: a versioned plain mapping, checked field by field on the way back in.

A restore builds the batch from the saved task keyword arguments, copies every saved array
after checking its shape and dtype, then checks the invariants the kernels rely on, naming the
field (and the sub-environment) that breaks one: finite values, the holder inside its bounds,
controls inside their ranges, the medium inside the task's prior, and the engine state itself
(``simulator.validate_fast_state``).  A refused state raises ``ValueError`` and builds nothing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import fast
from .decision import OUT_FIELDS
from .kernels_common import STAT_FORCE_MAX, STAT_NAMES
from .observation import FORCE_CHANNELS, feature_bounds

BATCH_STATE_FORMAT = "jam_env.DragBatch"
BATCH_STATE_VERSION = 2
#: Arrays of a saved batch: the packed engine rows, the media and the task's per-env buffers
#: (``media`` and ``max_du`` are derived from ``medium_values`` and not saved).
BATCH_ARRAYS = ("fbuf", "ibuf", "keys", "medium_values", "hist", "obs", "terms", "out", "rewards", "terminated")
#: Saved arrays that hold only finite numbers (``out``'s force maximum may be -inf: no step taken).
FINITE_ARRAYS = ("medium_values", "hist", "obs", "terms", "rewards")
#: Largest step counter a saved state may hold: far from int64 overflow for any run.
MAX_COUNTER = 1 << 62
#: The keys of a saved batch.
BATCH_KEYS = ("format", "version", "num_envs", "config", "arrays")
#: Statistics that count (non-negative integers) and that sum slips (non-negative).
COUNT_STATS = ("avalanches", "resets", "size_max", "spanning", "steps", "size_sq_sum", "large")
SLIP_STATS = ("slip_sum", "slip_max", "slip_sq_sum", "spanning_slip_sum")
#: Relative rounding allowed on K and v against their ranges: ``K_min*(K_max/K_min)**1`` and the stroke
#: limit's ``1/(1/K)`` may land an ulp or two outside.
RANGE_ROUNDING = 8 * float(np.finfo(np.float64).eps)


def check_version(state: dict, version: int, where: str = "state") -> None:
    """``ValueError`` unless ``state['version']`` is exactly the int ``version`` (not a bool or a float)."""
    value = state.get("version")
    if type(value) is not int or value != version:
        raise ValueError(f"{where}['version'] must be the integer {version}; got {value!r}")


def check_state_header(state: Any, fmt: str, version: int, where: str = "state") -> None:
    """``ValueError`` unless ``state`` (``where``) is a mapping of this ``format`` and ``version``."""
    if not isinstance(state, dict):
        raise ValueError(f"{where} must be a dict from get_state(); got {type(state).__name__}")
    if state.get("format") != fmt:
        raise ValueError(f"{where}['format'] must be {fmt!r}; got {state.get('format')!r}")
    check_version(state, version, where)


def check_keys(state: dict, keys: tuple[str, ...], where: str = "state") -> None:
    """``ValueError`` unless the mapping ``state`` holds exactly ``keys``, naming the missing and unknown ones."""
    missing = [key for key in keys if key not in state]
    unknown = sorted(map(repr, set(state) - set(keys)))
    if missing or unknown:
        raise ValueError(f"{where} must hold exactly the keys {list(keys)}; missing {missing}, unknown "
                         f"[{', '.join(unknown)}]")


def check_field(state: dict, key: str, check: Any) -> Any:
    """``check(state[key])`` (an argument check of the constructors); its error as a ``ValueError``
    naming ``state[key]``."""
    try:
        return check(state[key])
    except (TypeError, ValueError) as err:
        raise ValueError(f"state[{key!r}]: {err}") from None


def read_env_state(state: Any, fmt: str, version: int, keys: tuple[str, ...]):
    """The batch and ``has_reset`` of a saved env (``JamDragEnv`` or ``JamDragVectorEnv``), whose mapping
    must hold exactly ``keys``."""
    from .batch import DragBatch

    check_state_header(state, fmt, version)
    check_keys(state, keys)
    has_reset = state["has_reset"]
    if not isinstance(has_reset, bool):
        raise ValueError(f"state['has_reset'] must be a bool; got {has_reset!r}")
    return DragBatch.from_state(state["batch"], validate_physics=has_reset), has_reset


def batch_state(batch) -> dict[str, Any]:
    """A versioned plain mapping: the task's keyword arguments and copies of the arrays."""
    return {"format": BATCH_STATE_FORMAT, "version": BATCH_STATE_VERSION, "num_envs": batch.num_envs,
            "config": batch.config.to_kwargs(),
            "arrays": {name: getattr(batch, name).copy() for name in BATCH_ARRAYS}}


def batch_from_state(cls, state: Any, *, validate_physics: bool = True):
    """Rebuild a ``DragBatch`` from ``batch_state``; ``ValueError`` naming the field if it is corrupt."""
    from ..task.config import TaskConfig
    from .simulator import validate_fast_state

    check_state_header(state, BATCH_STATE_FORMAT, BATCH_STATE_VERSION, "state['batch']")
    check_keys(state, BATCH_KEYS, "state['batch']")
    num_envs = state["num_envs"]
    if type(num_envs) is not int or num_envs < 1:
        raise ValueError(f"state['num_envs'] must be a positive integer; got {num_envs!r}")
    config = state["config"]
    if not isinstance(config, dict):
        raise ValueError("state['config'] must be a dict of task keyword arguments")
    try:
        task = TaskConfig.from_kwargs(**config)
    except (TypeError, ValueError) as err:
        raise ValueError(f"state['config'] is not a valid task configuration: {err}") from None
    check_keys(config, tuple(task.to_kwargs()), "state['config']")
    try:
        batch = cls(task, num_envs)
    except ValueError as err:
        raise ValueError(f"state['num_envs']: {err}") from None
    arrays = state["arrays"]
    if not isinstance(arrays, dict) or set(arrays) != set(BATCH_ARRAYS):
        raise ValueError(f"state['arrays'] must hold exactly {sorted(BATCH_ARRAYS)}")
    for name in BATCH_ARRAYS:
        target = getattr(batch, name)
        value = arrays[name]
        if not isinstance(value, np.ndarray) or value.shape != target.shape or value.dtype != target.dtype:
            raise ValueError(f"state['arrays'][{name!r}] must be an array of shape {target.shape} and "
                             f"dtype {target.dtype}")
    for name in FINITE_ARRAYS:
        if not np.all(np.isfinite(arrays[name])):
            raise ValueError(f"state['arrays'][{name!r}] must be finite (no NaN or inf)")
    check_features(batch.config, arrays["obs"], arrays["hist"])
    if validate_physics:  # before the first reset the holder has no state yet
        check_out(batch.config, arrays["out"], arrays["terminated"])
    counters = arrays["ibuf"][:, [batch.int_layout.istate + fast.I_STEP, batch.int_layout.istate + fast.I_LOAD_STEPS]]
    if np.any(counters < 0) or np.any(counters > MAX_COUNTER):
        raise ValueError(f"state['arrays']['ibuf']: the step counters must lie in [0, {MAX_COUNTER}]")
    for e in range(num_envs):
        try:
            batch.set_medium(e, arrays["medium_values"][e])
        except ValueError as err:
            raise ValueError(f"state['arrays']['medium_values'], sub-environment {e}: {err}") from None
    for name in BATCH_ARRAYS:
        getattr(batch, name)[...] = arrays[name]
    if validate_physics:
        for e in range(num_envs):
            s = batch.engine_state(e)
            try:
                validate_fast_state(batch.medium(e), batch.keys[e], batch.jdepth, s["R"], s["theta"], s["P"],
                                    s["rcount"], s["fstate"], s["istate"])
            except ValueError as err:
                raise ValueError(f"sub-environment {e}: {err}") from None
    return batch


def check_features(config, obs: np.ndarray, hist: np.ndarray) -> None:
    """``ValueError`` unless every observation lies in the observation space (the kernels clip every
    feature to its bounds) and the history's unit channels (``K``, ``v``) in [-1, 1]."""
    low, high = (np.asarray(b, dtype=np.float32) for b in feature_bounds(config.history_length,
                                                                         config.max_normalised_force))
    outside = np.flatnonzero(np.any((obs < low) | (obs > high), axis=1))
    if len(outside):
        raise ValueError(f"state['arrays']['obs'], sub-environment {outside[0]}: the observation must lie in the "
                         f"observation space")
    unit = hist[:, [not force for force in FORCE_CHANNELS], :]
    if np.any(np.abs(unit) > 1.0):
        raise ValueError("state['arrays']['hist']: the K and v channels must lie in [-1, 1]")


def in_range(value: float, lo: float, hi: float) -> bool:
    """``lo <= value <= hi`` up to ``RANGE_ROUNDING`` (relative to the larger bound)."""
    slack = RANGE_ROUNDING * max(abs(lo), abs(hi))
    return lo - slack <= value <= hi + slack


def check_out(config, out: np.ndarray, terminated: np.ndarray) -> None:
    """``ValueError`` unless every sub-environment's ``out`` record could have come from a decision.

    The holder's state carried into the next decision must be usable: ``K`` and ``v`` inside the
    ranges the actions reach (up to rounding), the stop inside its stroke, the cylinder inside its
    workspace (or the episode terminated), every field finite, the sub-step count a positive
    integer, the relative advance, the counts and the slips of the statistics non-negative.
    """
    from ..task.config import control_bounds

    K_lo, K_hi, v_lo, v_hi = control_bounds(config)
    fields = [name for name, _ in OUT_FIELDS]
    for e in range(out.shape[0]):
        row = out[e]
        where = f"state['arrays']['out'], sub-environment {e}"
        for name in fields:
            if not np.isfinite(row[name]):
                raise ValueError(f"{where}: {name} must be finite; got {float(row[name])!r}")
        stats = row["stats"]
        finite = np.isfinite(stats)
        finite[STAT_FORCE_MAX] = not np.isnan(stats[STAT_FORCE_MAX])
        if not finite.all():
            bad = [STAT_NAMES[i] for i in np.flatnonzero(~finite)]
            raise ValueError(f"{where}: the statistics {bad} must be finite")
        named = dict(zip(STAT_NAMES, stats.tolist()))
        bad = [name for name in COUNT_STATS if not (named[name] >= 0 and named[name] == int(named[name]))]
        bad += [name for name in SLIP_STATS if not named[name] >= 0]
        if bad:
            raise ValueError(f"{where}: the statistics {bad} must be non-negative (counts: integers)")
        if not in_range(row["K"], K_lo, K_hi):
            raise ValueError(f"{where}: K must lie in [{K_lo:g}, {K_hi:g}] (K_range); got {float(row['K'])!r}")
        if not in_range(row["v"], v_lo, v_hi):
            raise ValueError(f"{where}: v must lie in [{v_lo:g}, {v_hi:g}] (v_range); got {float(row['v'])!r}")
        if config.stop_stroke is not None and not abs(row["stop_position"]) <= config.stop_stroke:
            raise ValueError(f"{where}: stop_position must lie within the stroke [-{config.stop_stroke:g}, "
                             f"{config.stop_stroke:g}]; got {float(row['stop_position'])!r}")
        if config.workspace is not None and not terminated[e] and not abs(row["cylinder_position"]) <= config.workspace:
            raise ValueError(f"{where}: cylinder_position must lie within the workspace [-{config.workspace:g}, "
                             f"{config.workspace:g}] unless the episode terminated; got "
                             f"{float(row['cylinder_position'])!r}")
        n_sub = row["substeps"]
        if not (n_sub == int(n_sub) and 1 <= n_sub <= config.max_substeps):
            raise ValueError(f"{where}: substeps must be an integer in [1, {config.max_substeps}]; got "
                             f"{float(n_sub)!r}")
        if not row["relative_advance"] >= 0.0:
            raise ValueError(f"{where}: relative_advance must be non-negative; got "
                             f"{float(row['relative_advance'])!r}")
