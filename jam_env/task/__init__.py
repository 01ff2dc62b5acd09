"""The control task: its settings (``config``), the env and its native vector version, rendering, the SB3 adapter.

``JamDragEnv`` (``env.py``) and ``JamDragVectorEnv`` (``vector.py``) share the validated
settings of ``TaskConfig`` (``config.py``), the argument checks and spaces of ``common.py`` and
the batched kernels of ``jam_env.engine``.  ``vector``, ``render`` and ``sb3`` are imported at
first use.
"""

from .config import CONTROLS, REWARD_TERMS, SCENES, TaskConfig

__all__ = ["CONTROLS", "REWARD_TERMS", "SCENES", "TaskConfig"]
