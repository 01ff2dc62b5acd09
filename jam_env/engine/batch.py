"""The batch: every array ``num_envs`` sub-environments of one task keep, in the layout the kernels read.

Per sub-environment ``e``: its packed engine rows ``fbuf[e]``, ``ibuf[e]`` (``rows.py``), its seed
key, its medium (``medium_values[e]``, the values of the task's varying medium fields, from which
the record ``media[e]`` and the sub-step bound ``max_du[e]`` are derived), its history channels
``hist[e]`` (``observation.py``), observation, reward terms, rewards, flags and ``out[e]``
(``decision.OUT_DTYPE``).  ``decision.py`` holds the kernels, ``state.py`` saving and restoring.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from . import fast
from .decision import OUT_DTYPE, OUT_LEN, batch_step, batch_step_serial, single_reset, single_step
from .medium import medium_record
from .memory import check_memory
from .observation import N_CHANNELS
from .reward import N_TERMS
from .rows import row_layouts

__all__ = ["DragBatch", "batch_step", "batch_step_serial", "single_reset", "single_step"]


class DragBatch:
    """Packed state of ``num_envs`` sub-environments of one ``TaskConfig``.

    Every sub-environment starts with the config's scene as its medium; ``set_medium`` changes one.
    """

    def __init__(self, config: Any, num_envs: int) -> None:
        self.config = config
        self.task = config.task_record()
        p = config.params
        n = p.n_springs
        scene = medium_record(p)
        # Every medium of a task has the same springs and queue kind, hence these layouts (computed once,
        # in plain Python: the readers below use them at every call).
        self.float_layout, self.int_layout = row_layouts.py_func(scene.view(np.recarray)[0])
        f_len, i_len = self.float_layout.end, self.int_layout.end
        per_env = f_len + i_len + N_CHANNELS * config.history_length + config.obs_dim + OUT_LEN + N_TERMS + 4
        # Refuse sizes that cannot fit before allocating.
        check_memory(8 * (num_envs * per_env + n),
                     f"a batch of num_envs={num_envs} scenes with d={p.d}, H={p.H} ({n} springs each)")
        self.num_envs = num_envs
        self.n_springs = n
        self.jdepth = p.spring_depths()
        self.fbuf = np.zeros((num_envs, f_len))
        self.ibuf = np.zeros((num_envs, i_len), dtype=np.int64)
        self.keys = np.zeros(num_envs, dtype=np.uint64)
        self.media = np.repeat(scene, num_envs)
        self.max_du = np.full(num_envs, config.max_compression_for(p))
        self.medium_values = np.tile(np.asarray(config.medium_values(p), dtype=np.float64), (num_envs, 1))
        #: What the infos report of each medium: its ``MEDIUM_FIELDS`` values, then ``k_t``.
        self.medium_info = np.tile(np.array([*config.medium_values(p), p.k_t]), (num_envs, 1))
        self.hist = np.zeros((num_envs, N_CHANNELS, config.history_length))
        self.obs = np.zeros((num_envs, config.obs_dim), dtype=np.float32)
        self.terms = np.zeros((num_envs, N_TERMS))
        self.out = np.zeros(num_envs, dtype=OUT_DTYPE)
        self.rewards = np.zeros(num_envs)
        self.terminated = np.zeros(num_envs, dtype=np.bool_)

    # ------------------------------------------------------------ kernels
    def kernel_args(self, actions: np.ndarray, mode: np.ndarray, phases: np.ndarray) -> tuple:
        """The arguments of ``batch_step``/``batch_step_serial`` for these actions, modes and phases."""
        return (self.fbuf, self.ibuf, self.keys, self.jdepth, self.media, self.max_du, self.task, actions, mode,
                phases, self.hist, self.obs, self.rewards, self.terms, self.out, self.terminated)

    def step_single(self, a0: float, a1: float) -> tuple[float, bool]:
        """One decision of sub-environment 0 (the single env); returns ``(reward, terminated)``."""
        return single_step(self.fbuf, self.ibuf, self.keys, self.jdepth, self.media, self.max_du, self.task, a0, a1,
                           self.hist, self.obs, self.terms, self.out)

    def reset_single(self, phase: float) -> None:
        """Reset sub-environment 0 (its key and medium set beforehand) at sawtooth phase ``phase``."""
        single_reset(self.fbuf, self.ibuf, self.keys, self.jdepth, self.media, self.max_du, self.task, phase,
                     self.hist, self.obs, self.terms, self.out)

    # ------------------------------------------------------------ media
    def set_medium(self, e: int, values: Any) -> None:
        """Sub-environment ``e``'s medium becomes the config's scene with these medium values
        (``config.medium_fields``); ``ValueError`` if they lie outside the config's prior."""
        params = self.config.medium_params(values)
        medium_record(params, out=self.media[e:e + 1])
        self.max_du[e] = self.config.max_compression_for(params)
        self.medium_values[e] = self.config.medium_values(params)
        self.medium_info[e] = (*self.medium_values[e], params.k_t)

    def medium(self, e: int):
        """Sub-environment ``e``'s scene (a ``DragParams``)."""
        return self.config.medium_params(self.medium_values[e])

    # ------------------------------------------------------------ readers
    def out_rows(self) -> np.ndarray:
        """``out`` as a ``(num_envs, OUT_LEN)`` float64 view: the ``OUT_FIELDS`` in order, then the statistics."""
        return self.out.view(np.float64).reshape(self.num_envs, OUT_LEN)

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
        return (fast.state_compression.py_func(s["fstate"], s["istate"]) - s["R"]).reshape(p.H, p.d)

    def failure_compression(self, e: int) -> np.ndarray:
        p = self.config.params
        return self.engine_state(e)["theta"].reshape(p.H, p.d).copy()

    def force(self, e: int) -> float:
        """The drag force of env ``e`` (force units)."""
        s = self.engine_state(e)
        return float(fast.state_force.py_func(s["fstate"], s["istate"], float(self.media["k_t"][e])))

    def copy_envs(self, source: DragBatch, rows: np.ndarray) -> None:
        """Sub-env ``i`` becomes a copy of ``source``'s sub-env ``rows[i]`` (same task settings)."""
        from .state import BATCH_ARRAYS

        if source.config != self.config:
            raise ValueError("copy_envs: the source batch has other task settings")
        rows = np.asarray(rows)
        if rows.shape != (self.num_envs,) or rows.dtype.kind not in "iu" or rows.size and (
                rows.min() < 0 or rows.max() >= source.num_envs):
            raise ValueError(f"rows must be {self.num_envs} indices in [0, {source.num_envs})")
        for name in (*BATCH_ARRAYS, "media", "max_du", "medium_info"):
            getattr(self, name)[...] = getattr(source, name)[rows]

    # ------------------------------------------------------------ saved state
    def get_state(self) -> dict[str, Any]:
        from .state import batch_state

        return batch_state(self)

    @classmethod
    def from_state(cls, state: Any, *, validate_physics: bool = True) -> DragBatch:
        from .state import batch_from_state

        return batch_from_state(cls, state, validate_physics=validate_physics)
