"""The import paths of jam_env 0.2, kept for one release with a ``DeprecationWarning``.

0.3 put the physics and the batched kernels in ``jam_env.engine``, the task (config,
envs, render, SB3 adapter) in ``jam_env.task`` and the paper's reproduction in
``jam_env.paper``.  ``MOVED`` maps every old module path to its new one; importing an old
path warns once and hands back the new module itself (same object, so ``isinstance``
checks and pickles keep working).  ``jam_env.task`` kept its name: it is now a package
that exports the task's public names (``TaskConfig``, ``CONTROLS``, ``REWARD_TERMS``, ``SCENES``); the
old module's helpers live in ``jam_env.task.config``.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings

#: Old module path -> new module path (removed in the release after 0.3).
MOVED: dict[str, str] = {
    "jam_env.physics": "jam_env.engine",
    **{f"jam_env.physics.{name}": f"jam_env.engine.{name}"
       for name in ("params", "fast", "reference", "failure_queue", "heap", "rng", "jit", "kernels_common",
                    "simulator")},
    "jam_env.batch": "jam_env.engine.batch",
    **{f"jam_env.{name}": f"jam_env.task.{name}" for name in ("env", "vector", "kernel_choice", "render", "sb3")},
    "jam_env.reproduce": "jam_env.paper.reproduce",
    "jam_env.analysis": "jam_env.paper.analysis",
    **{f"jam_env.analysis.{name}": f"jam_env.paper.analysis.{name}"
       for name in ("executors", "observables", "powerlaw_fit", "spectrum")},
}


class _MovedModuleLoader(importlib.abc.Loader):
    def __init__(self, new: str) -> None:
        self.new = new

    def create_module(self, spec):
        return importlib.import_module(self.new)

    def exec_module(self, module) -> None:
        pass  # the new module is already executed


class MovedModuleFinder(importlib.abc.MetaPathFinder):
    """Answers for the old paths in ``MOVED`` only; everything else goes to the other finders."""

    def find_spec(self, fullname, path=None, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        # stacklevel 2 from here is the importing frame: the warnings module skips importlib's own frames.
        warnings.warn(f"{fullname} is deprecated and will be removed in the next release; import {new} instead",
                      DeprecationWarning, stacklevel=2)
        return importlib.machinery.ModuleSpec(fullname, _MovedModuleLoader(new))


def install() -> None:
    """Put the finder first in ``sys.meta_path`` (once)."""
    if not any(isinstance(f, MovedModuleFinder) for f in sys.meta_path):
        sys.meta_path.insert(0, MovedModuleFinder())
