"""The error raised for invalid arguments: both a ``TypeError`` and a ``ValueError``.

Gymnasium's own environments (and tools built on them, such as TorchRL's ``GymEnv``,
which retries without ``frameskip``) expect ``TypeError`` for an unknown keyword
argument; jam_env documents ``ValueError`` for every invalid argument.
``InvalidArgumentError`` is both, so either ``except`` clause catches it.

It is raised for every argument jam_env refuses: an unknown keyword, a wrong type, a value
out of range, a combination of settings whose derived scales overflow, or whose estimated
cost (time or memory) is too high; the message names the argument.  A saved state that
cannot be restored raises a plain ``ValueError`` naming the field.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])


class InvalidArgumentError(TypeError, ValueError):
    """An invalid argument: unknown keyword, wrong type, out of range or too costly (named in the message)."""


def unexpected_keyword(owner: str, names: Any) -> InvalidArgumentError:
    """The error for unknown keyword ``names``, worded as Python's own ``TypeError``."""
    names = sorted(names)
    if len(names) == 1:
        return InvalidArgumentError(f"{owner}() got an unexpected keyword argument {names[0]!r}")
    return InvalidArgumentError(f"{owner}() got unexpected keyword arguments {', '.join(map(repr, names))}")


def reject_unknown_kwargs(func: F) -> F:
    """Decorate a keyword-only function: unknown keywords raise ``InvalidArgumentError``."""
    allowed = {name for name, p in inspect.signature(func).parameters.items()
               if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
    owner = func.__qualname__

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        unknown = set(kwargs) - allowed
        if unknown:
            raise unexpected_keyword(owner, unknown)
        return func(*args, **kwargs)

    return wrapper  # type: ignore[return-value]
