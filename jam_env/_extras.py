"""Optional dependencies: each feature that needs one names the extra that installs it.

``pip install .`` in a clone brings only what the environment needs (numpy, numba,
gymnasium).  The paper reproduction and the analysis (scipy, matplotlib,
powerlaw, tqdm) are the ``paper`` extra, on-screen rendering (matplotlib) is
``render``, the stable-baselines3 adapter and the agents are ``train``.
"""

from __future__ import annotations

import contextlib
import importlib.util
from collections.abc import Iterator

#: extra -> the modules it provides (kept in step with ``[project.optional-dependencies]``)
EXTRAS = {
    "paper": ("scipy", "matplotlib", "powerlaw", "tqdm"),
    "render": ("matplotlib",),
    "train": ("stable_baselines3", "torch", "yaml"),
}


class MissingExtraError(ImportError):
    """A feature's optional dependencies are not installed."""


def _missing(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is None
    except (ImportError, ValueError):
        return True


def has_extra(extra: str) -> bool:
    """Whether every module of ``extra`` can be imported (nothing is imported to find out)."""
    return not any(_missing(m) for m in EXTRAS[extra])


def require(extra: str, feature: str, modules: tuple[str, ...] | None = None) -> None:
    """Raise :class:`MissingExtraError` naming ``extra`` if any of its ``modules`` cannot be imported."""
    missing = [m for m in (modules or EXTRAS[extra]) if _missing(m)]
    if missing:
        raise MissingExtraError(f"{feature} needs the {extra!r} extra: {install_hint(extra)} "
                                f"(missing: {', '.join(missing)})", name=missing[0])


def install_hint(extra: str) -> str:
    """How to install ``extra``: jam_env is not on the public index, so from a clone (or its wheel)."""
    return f"pip install '.[{extra}]' in a clone of jam_env (docs/usage.md)"


@contextlib.contextmanager
def needs_extra(extra: str, feature: str, modules: tuple[str, ...] | None = None) -> Iterator[None]:
    """The imports in this block need ``extra``: an ``ImportError`` among them becomes a
    :class:`MissingExtraError` naming it where one of its modules is missing (``require``), and is
    raised as it is otherwise."""
    try:
        yield
    except ImportError:
        require(extra, feature, modules)
        raise
